"""Adaptive command-filter controller: ROS-free core and the ROS 2 controller node."""
