"""Analysis of recorded runs, no ROS: metrics from bags, regression replay, figures, report."""
