"""The method, free of ROS, in four layers (each imports only those below it):

- `search`: the robust throw: the fixed-flight sweep, the free flight, plan tables;
- `sensitivity`: the landing's sensitivities along a motion and the uncertainty budget;
- `motion`: the ball's flight, the quintic path, the joint trajectory, its limits and the
  follow-through;
- `model`: the arm, from the paper's parameters or a robot description.

A numpy module and its compiled (numba) twin sit side by side: `motion.kernel`,
`sensitivity.kernel`, and the helpers they share in `model.compiled`.
"""
