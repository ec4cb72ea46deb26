"""The plant, free of ROS: the arm under open-loop torques, the flight, Monte-Carlo."""
