"""The ROS 2 side: the recorder node, recorded runs, bag replay, the run monitor, domain locks."""
