#!/bin/bash
# The image's entrypoint: the ROS 2 Jazzy environment, then the wpmec workspace, then the command.
set -e
source "/opt/ros/${ROS_DISTRO:-jazzy}/setup.bash"
source /ws/install/setup.bash
exec "$@"
