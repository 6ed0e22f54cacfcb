"""Simulated plants with backlash-like hysteresis: ROS-free core and the ROS 2 plant node."""
