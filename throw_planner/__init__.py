"""The method, free of ROS: arm model, flight, motion, landing sensitivity, planner."""
