"""Shared test setup: keep ROS 2 discovery on this machine for every test process."""
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
