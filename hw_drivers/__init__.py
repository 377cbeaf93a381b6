"""Device drivers for the tdct rig, each speaking its device's real wire protocol. No ROS."""
