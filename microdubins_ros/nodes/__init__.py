"""ROS 2 nodes of the stack (simulator, planner) and their ROS-free cores."""
