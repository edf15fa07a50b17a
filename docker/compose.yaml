# The wpmec node graph as containers: one service per node of wpmec_bringup.graph.NODES, plus
# the recorder, all from the image of docker/Dockerfile, on one ROS_DOMAIN_ID.
#
#   docker compose -f docker/compose.yaml up --build        # from the repository root
#   WPMEC_ALGORITHM=random WPMEC_RUN=try2 docker compose -f docker/compose.yaml up
#
# Results go to ../runs/<WPMEC_RUN>/ on the host: summary.json and checkpoint.npz (simulator) and
# the bag bag/ (recorder). The simulator exits after its slots (sim.slots in
# config/simulator.yaml, default 300); then `docker compose down` (SIGINT: the recorder closes
# its bag).
#
# Restarts: a container that dies (a crash, `docker kill`) is restarted (on-failure, 5 times),
# as `wpmec run` restarts a node: a decision node rejoins, the simulator resumes from its
# checkpoint on the volume (the same world, from the last completed slot), the recorder
# continues its bag. So a WPMEC_RUN is one run: `up` again with the same name resumes it (or, if
# it finished, ends at once, and the recorder refuses the finished bag); a new run needs a new
# WPMEC_RUN.
#
# The split: every service is one host, as on separate machines: its own container, so its own
# network namespace, IP address and /dev/shm (no network_mode, ipc or pid sharing), all on the
# one bridge network below. It is the split tests/integration/test_netns.py runs with Linux
# network namespaces (scripts/netns.sh: the simulator, the device scheduler and the policy on one
# host each, joined by a bridge; the recorder is a fourth host here), with the same DDS settings:
#   ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET  discovery (SPDP multicast 239.255.0.1) leaves localhost;
#                                         the project's default, LOCALHOST, would stay in each
#                                         container and find nobody.
#   FASTDDS_BUILTIN_TRANSPORTS=UDPv4      no shared-memory transport: Fast DDS uses shared memory
#                                         with participants it takes to be on its host (2.14: the
#                                         same host name and IPv4 addresses, as with
#                                         `network_mode: host`), and containers do not share
#                                         /dev/shm. With UDP only, everything goes over the network.
# (The opposite choice, `network_mode: host` plus `ipc: host` on every service, puts the whole
# graph on the host's network and shared memory: one host, not this split.)
# tests/unit/test_docker_files.py checks all of this statically.
#
# NOT RUN on the project's development machines: they have no container engine.
name: wpmec

x-node: &node
  image: wpmec:jazzy
  init: true
  stop_signal: SIGINT
  stop_grace_period: 20s
  restart: on-failure:5
  networks: [wpmec]
  environment: &ros-environment
    ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-42}
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
    RMW_IMPLEMENTATION: rmw_fastrtps_cpp
    FASTDDS_BUILTIN_TRANSPORTS: UDPv4
    PYTHONUNBUFFERED: "1"

services:
  simulator:
    <<: *node
    build:
      context: ..
      dockerfile: docker/Dockerfile
    depends_on: [device_scheduler, policy, recorder]
    volumes:
      - ../runs:/data/runs
    command:
      - ros2
      - run
      - wpmec_sim
      - simulator
      - --ros-args
      - --params-file
      - /ws/install/wpmec_sim/share/wpmec_sim/config/simulator.yaml
      # with the recorder of this file, as `wpmec run` records (graph.node_parameters)
      - -p
      - sim.expect_nodes:=3
      - -p
      - sim.expect_recorders:=1
      - -p
      - sim.summary_path:=/data/runs/${WPMEC_RUN:-compose}/summary.json
      - -p
      - sim.checkpoint:=/data/runs/${WPMEC_RUN:-compose}/checkpoint.npz

  device_scheduler:
    <<: *node
    command:
      - ros2
      - run
      - wpmec_scheduler
      - device_scheduler
      - --ros-args
      - --params-file
      - /ws/install/wpmec_scheduler/share/wpmec_scheduler/config/device_scheduler.yaml
      - -p
      - scheduler.device_side:=${WPMEC_DEVICE_SIDE:-mural}

  policy:
    <<: *node
    volumes:
      - ../models:/models:ro
    command:
      - ros2
      - run
      - wpmec_scheduler
      - policy
      - --ros-args
      - --params-file
      - /ws/install/wpmec_scheduler/share/wpmec_scheduler/config/policy.yaml
      - -p
      - policy.algorithm:=${WPMEC_ALGORITHM:-greedy}
      # learned algorithms load this model (greedy and random ignore it)
      - -p
      - policy.model_dir:=/models/${WPMEC_MODEL:-mural-default}

  recorder:
    <<: *node
    volumes:
      - ../runs:/data/runs
    # one bag per run, so that a restarted recorder continues it
    working_dir: /data/runs/${WPMEC_RUN:-compose}
    command:
      - ros2
      - run
      - wpmec_sim
      - recorder
      - --ros-args
      - --params-file
      - /ws/install/wpmec_sim/share/wpmec_sim/config/recorder.yaml
      - -p
      - bag_dir:=/data/runs/${WPMEC_RUN:-compose}/bag
      - -p
      - algorithm:=${WPMEC_ALGORITHM:-greedy}
      - -p
      - device_side:=${WPMEC_DEVICE_SIDE:-mural}

networks:
  wpmec:
    driver: bridge
