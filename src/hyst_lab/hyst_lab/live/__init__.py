"""Live view of a run: a Foxglove WebSocket server fed with the run's messages; no ROS."""
