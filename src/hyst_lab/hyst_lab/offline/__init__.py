"""The offline closed loop, no ROS: run parameters, reference and kernel loops, metrics."""
