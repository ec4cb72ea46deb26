"""The throw's motion: the ball's flight (`ballistics`, eqs 7-10, 13, 37-46), the quintic
path (`quintic`, eqs 11-12), the joint trajectory and its torques (`trajectory`, eqs 11-16;
compiled: `kernel`), the joint limits and the floor along it (`limits`), and the braking
after the release (`follow_through`)."""
