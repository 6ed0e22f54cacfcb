"""Identification of the plant (hysteresis and arm) from recorded bags; no ROS."""
