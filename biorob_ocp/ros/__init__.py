"""ROS 2: plans and runs as bags (MCAP) and joint-trajectory-controller goals; logs read back from bags."""
