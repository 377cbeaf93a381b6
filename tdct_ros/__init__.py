"""ROS 2 (rclpy) adapters of the tdct suite: one node per file, a ``main()`` per node."""
