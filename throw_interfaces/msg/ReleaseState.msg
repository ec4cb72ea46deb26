# State of the ball at release (paper eqs 9, 10, 13), in the arm's base frame.

geometry_msgs/Point position     # x_r, y_r [m]; z = 0 (the arm is planar)
geometry_msgs/Vector3 velocity   # release velocity [m/s]; z = 0
float64 time                     # t_r, time of release after the start of the throw [s]
float64 orientation              # phi_r, end-effector angle from the vertical [rad] (eq 13)
