"""WPMEC simulator: the physics core (ROS-free), the batched headless environment, the simulator and recorder nodes, and rosbag2/MCAP tools."""
