# syntax=docker/dockerfile:1
# wpmec on the official ROS 2 Jazzy image: the four ament_python packages built with colcon,
# run with `ros2 run` / `ros2 launch` as on any full ROS 2 install.
#
# Build from the repository root (the build context; docker/Dockerfile.dockerignore keeps .venv,
# runs/ and the like out of it):
#   docker compose -f docker/compose.yaml build          # or:
#   docker build -f docker/Dockerfile -t wpmec:jazzy .
#
# NOT BUILT on the project's development machines: they have no container engine (`docker` there
# is only a client). tests/unit/test_docker_files.py checks this file and compose.yaml statically.
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONUNBUFFERED=1

# 1. Debian/ROS dependencies: whatever rosdep resolves from the package.xml files (rclpy, the
#    message packages, launch_ros, python3-numpy, python3-yaml, python3-matplotlib, python3-tqdm).
COPY ros_ws/src/wpmec_msgs_py/package.xml /ws/src/wpmec_msgs_py/package.xml
COPY ros_ws/src/wpmec_sim/package.xml /ws/src/wpmec_sim/package.xml
COPY ros_ws/src/wpmec_scheduler/package.xml /ws/src/wpmec_scheduler/package.xml
COPY ros_ws/src/wpmec_bringup/package.xml /ws/src/wpmec_bringup/package.xml
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3-pip python3-venv \
 && rosdep update --rosdistro "$ROS_DISTRO" \
 && rosdep install --from-paths /ws/src --ignore-src -y --rosdistro "$ROS_DISTRO" \
 && rm -rf /var/lib/apt/lists/*

# 2. pip-only dependencies (no rosdep key; named in the package.xml comments) in a venv that also
#    sees the system packages, as ROS 2 documents for pip dependencies. numpy stays the Debian
#    one: Jazzy's message packages are compiled against it (a pip numpy 2 can break them).
ARG TORCH_VERSION=2.13.0
ENV VIRTUAL_ENV=/opt/venv
ENV PATH=/opt/venv/bin:$PATH
COPY docker/requirements-pip.txt /tmp/requirements-pip.txt
RUN python3 -m venv --system-site-packages /opt/venv \
 && touch /opt/venv/COLCON_IGNORE \
 && python3 -c "import numpy; print('numpy==' + numpy.__version__)" > /tmp/constraints.txt \
 && pip install -c /tmp/constraints.txt --index-url https://download.pytorch.org/whl/cpu \
        "torch==${TORCH_VERSION}" \
 && pip install -c /tmp/constraints.txt -r /tmp/requirements-pip.txt

# 3. The workspace, built by the venv's python so that the installed executables' shebangs
#    (install/<pkg>/lib/<pkg>/<exe>) use it; colcon itself comes from the base image.
COPY ros_ws/src /ws/src
WORKDIR /ws
RUN source "/opt/ros/$ROS_DISTRO/setup.bash" \
 && python3 -m colcon build --base-paths src --build-base build --install-base install \
 && rm -rf build log \
 && source install/setup.bash \
 && python3 -c "import wpmec_sim.simulator_node, wpmec_scheduler.device_scheduler_node, \
wpmec_scheduler.policy_node, wpmec_bringup.introspect; print('wpmec: imports ok')"

COPY docker/entrypoint.sh /entrypoint.sh
RUN chmod 755 /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "wpmec_bringup", "wpmec.launch.py"]
