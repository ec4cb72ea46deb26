"""throw_cell's ROS 2 layer and tools: the nodes, their shared plumbing, the clients,
bring-up, the command line, the demo and its report.

The method (`throw_planner`) and the plant (`throw_sim`) below it know nothing of ROS.
"""
