#!/bin/bash
# The images' entrypoint: the ROS 2 environment (a full install: docker/Dockerfile.ros; the pip
# image of docker/Dockerfile has none, its ROS 2 is the venv's wheels), then the wpmec workspace,
# then the command.
set -e
if [ -f "/opt/ros/${ROS_DISTRO:-jazzy}/setup.bash" ]; then
    source "/opt/ros/${ROS_DISTRO:-jazzy}/setup.bash"
fi
source /ws/install/setup.bash
# The graph's Fast DDS profile (wpmec_msgs_py/fastdds.xml: fast rejoin after a restart), unless
# one is given; `wpmec run` and the tests set the same (wpmec_msgs_py.middleware).
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ]; then
    FASTRTPS_DEFAULT_PROFILES_FILE="$(python3 -m wpmec_msgs_py.middleware)"
    export FASTRTPS_DEFAULT_PROFILES_FILE FASTDDS_DEFAULT_PROFILES_FILE="$FASTRTPS_DEFAULT_PROFILES_FILE"
fi
exec "$@"
