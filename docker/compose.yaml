# The wpmec node graph as containers: one service per node of wpmec_bringup.graph.NODES, plus
# the recorder, from the images of docker/Dockerfile (`make image`): wpmec:slim, and wpmec:torch
# for the policy. Runs with compose v2 (`docker compose`) and with Debian bookworm's
# docker-compose 1.29 alike (so no top-level `name:`, which 1.29 rejects: give the project name
# with -p). docs/containers.md has the measured numbers; `make test-containers` runs all of this.
#
#   export WPMEC_RUN=try1 ROS_DOMAIN_ID=42
#   docker-compose -p wpmec-try1 -f docker/compose.yaml up -d     # or: docker compose ...
#   docker wait wpmec-try1_simulator_1       # v2: wpmec-try1-simulator-1; exits 0 after its slots,
#                                            # the other nodes end with the run (exit 0)
#   docker-compose -p wpmec-try1 -f docker/compose.yaml ps        # every service: Exit 0
#   docker-compose -p wpmec-try1 -f docker/compose.yaml stop      # mid-run: SIGINT, each exits 0,
#                                                                 # the recorder closes its bag
#   docker-compose -p wpmec-try1 -f docker/compose.yaml down      # containers and network gone
#
# Results go to ${WPMEC_RUNS:-../runs}/<WPMEC_RUN>/ on the host: summary.json and checkpoint.npz
# (simulator), the bag bag/ (recorder). A WPMEC_RUN is one run: a new run needs a new WPMEC_RUN
# (`up` on a finished one: the simulator ends at once, the recorder refuses the closed bag).
# Each project (-p) gets its own bridge network, and with its own ROS_DOMAIN_ID its nodes never
# see another run's (a decision node left from an earlier run would otherwise count as ready).
#
# Restarts: a node process that dies (a crash; shown with `docker exec <container> kill -9
# <pid of the node>`) ends its container with a non-zero code, and `restart: on-failure:5`
# starts it again, as `wpmec run` restarts a node: a decision node rejoins, the simulator resumes
# from its checkpoint on the volume (the same world, from the last completed slot), the recorder
# continues its bag. `docker kill` and `docker stop` are manual stops for Docker: no restart
# policy restarts them (restart with `docker start <container>`).
#
# The split: every service is one host, as on separate machines: its own container, so its own
# network namespace, IP address and /dev/shm (no network_mode, ipc or pid sharing), all on the
# one bridge network below. It is the split tests/integration/test_netns.py runs with Linux
# network namespaces (scripts/netns.sh), with the same DDS settings:
#   ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET  discovery (SPDP multicast 239.255.0.1) leaves localhost;
#                                         the project's default, LOCALHOST, would stay in each
#                                         container and find nobody.
#   FASTDDS_BUILTIN_TRANSPORTS=UDPv4      no shared-memory transport: Fast DDS uses shared memory
#                                         with participants it takes to be on its host, and
#                                         containers do not share /dev/shm. With UDP only,
#                                         everything goes over the bridge.
# init: the node runs under docker-init (tini), not as PID 1: a PID 1 ignores SIGKILL sent from
# inside its container, so the crash above could not happen.
# tests/unit/test_docker_files.py checks this file statically, tests/containers/ runs it.

x-node: &node
  image: ${WPMEC_IMAGE:-wpmec}:slim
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
    # UDP only, and lost samples repaired within 0.1 s (docker/fastdds-containers.xml says why)
    FASTRTPS_DEFAULT_PROFILES_FILE: /ws/fastdds-containers.xml
    FASTDDS_DEFAULT_PROFILES_FILE: /ws/fastdds-containers.xml
    PYTHONUNBUFFERED: "1"

services:
  simulator:
    <<: *node
    depends_on: [device_scheduler, policy, recorder]
    volumes:
      - ${WPMEC_RUNS:-../runs}:/data/runs
    command:
      - ros2
      - run
      - wpmec_sim
      - simulator
      - --ros-args
      - --params-file
      - /ws/install/wpmec_sim/share/wpmec_sim/config/simulator.yaml
      - -p
      - sim.slots:=${WPMEC_SLOTS:-300}
      - -p
      - sim.rate:=${WPMEC_RATE:-0.0}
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
    image: ${WPMEC_IMAGE:-wpmec}:torch    # learned algorithms need torch
    volumes:
      - ${WPMEC_MODELS:-../models}:/models:ro
    command:
      - ros2
      - run
      - wpmec_scheduler
      - policy
      - --ros-args
      - --params-file
      - /ws/install/wpmec_scheduler/share/wpmec_scheduler/config/policy.yaml
      - -p
      - policy.algorithm:=${WPMEC_ALGORITHM:-mural}
      # learned algorithms load this model (greedy and random ignore it)
      - -p
      - policy.model_dir:=/models/${WPMEC_MODEL:-mural-default}

  recorder:
    <<: *node
    volumes:
      - ${WPMEC_RUNS:-../runs}:/data/runs
    command:
      - ros2
      - run
      - wpmec_sim
      - recorder
      - --ros-args
      - --params-file
      - /ws/install/wpmec_sim/share/wpmec_sim/config/recorder.yaml
      # one bag per run, so that a restarted recorder continues it
      - -p
      - bag_dir:=/data/runs/${WPMEC_RUN:-compose}/bag
      - -p
      - algorithm:=${WPMEC_ALGORITHM:-mural}
      - -p
      - device_side:=${WPMEC_DEVICE_SIDE:-mural}

networks:
  wpmec:
    driver: bridge
