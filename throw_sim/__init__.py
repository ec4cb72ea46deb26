"""The plant, free of ROS: the arm under its plan's torques and servo, the flight,
Monte-Carlo."""
