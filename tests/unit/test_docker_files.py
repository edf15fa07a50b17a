"""docker/Dockerfile, docker/Dockerfile.ros and docker/compose.yaml, checked without a container
engine (tests/containers/, run by `make test-containers`, builds and runs them): compose has one
service per graph node with its installed executable, params file and parameters; one
ROS_DOMAIN_ID and the DDS network settings; every service a separate host on one bridge network,
the split that tests/integration/test_netns.py runs; nothing Debian's docker-compose 1.29
rejects; every path a Dockerfile COPYs exists; no `# syntax=` line; the pip pins are the
project's."""
import re
import shlex
from pathlib import Path

import pytest
import yaml

from wpmec_bringup.graph import NODES, RECORDER, RunOptions, node_parameters
from wpmec_sim.config import make_config

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
SPECS = {s.name: s for s in (*NODES, RECORDER)}


@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def dockerfile_instructions(name="Dockerfile"):
    """(instruction, arguments) of docker/<name>, continuation lines joined."""
    text = re.sub(r"\\\n", " ", (DOCKER / name).read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def ros_args(command):
    """(package, executable, params file, {name: value} of -p overrides) of a `ros2 run` command."""
    assert command[:2] == ["ros2", "run"], command
    package, executable = command[2], command[3]
    rest = command[4:]
    assert rest[:1] == ["--ros-args"], command
    params_file, overrides = None, {}
    i = 1
    while i < len(rest):
        if rest[i] == "--params-file":
            params_file, i = rest[i + 1], i + 2
        elif rest[i] == "-p":
            name, value = rest[i + 1].split(":=", 1)
            overrides[name], i = value, i + 2
        else:
            raise AssertionError(f"unexpected argument {rest[i]!r} in {command}")
    return package, executable, params_file, overrides


def test_one_service_per_node_running_its_installed_executable(compose):
    services = compose["services"]
    assert set(services) == set(SPECS)
    cfg = make_config()
    recorded = node_parameters(cfg, RunOptions(record=True))
    for name, svc in services.items():
        spec = SPECS[name]
        package, executable, params_file, overrides = ros_args(svc["command"])
        assert (package, executable) == (spec.package, spec.executable)
        # the installed copy of the package's config/<node>.yaml (colcon install layout)
        assert params_file == f"/ws/install/{package}/share/{package}/config/{name}.yaml"
        assert (ROOT / "ros_ws/src" / package / "config" / f"{name}.yaml").is_file()
        unknown = set(overrides) - set(recorded[name])
        assert not unknown, f"{name}: {unknown} are not parameters of graph.node_parameters()"


def test_simulator_waits_for_the_recorder_as_wpmec_run_does(compose):
    """Every simulator parameter that recording changes is overridden to its recording value."""
    cfg = make_config()
    plain = node_parameters(cfg, RunOptions())["simulator"]
    recorded = node_parameters(cfg, RunOptions(record=True))["simulator"]
    changed = {k: v for k, v in recorded.items() if plain[k] != v and k != "sim.summary_path"}
    _, _, _, overrides = ros_args(compose["services"]["simulator"]["command"])
    assert changed and {k: yaml.safe_load(overrides.get(k, "null")) for k in changed} == changed


def test_ros_environment_and_network(compose):
    services = compose["services"]
    envs = [svc["environment"] for svc in services.values()]
    assert len({e["ROS_DOMAIN_ID"] for e in envs}) == 1  # one domain for the whole graph
    for e in envs:
        assert e["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
        assert e["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
        assert e["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"  # no shared memory across containers
    nets = {tuple(svc["networks"]) for svc in services.values()}
    assert len(nets) == 1
    (net,) = nets.pop()
    assert compose["networks"][net]["driver"] == "bridge"
    # the policy needs torch (learned algorithms); the others run from the image without it
    images = {name: svc["image"] for name, svc in services.items()}
    assert images.pop("policy") == "${WPMEC_IMAGE:-wpmec}:torch"
    assert set(images.values()) == {"${WPMEC_IMAGE:-wpmec}:slim"}
    assert not [svc for svc in services.values() if "build" in svc]  # `make image` builds them
    for svc in services.values():
        assert svc["stop_signal"] == "SIGINT"  # nodes (and the recorder) shut down cleanly


def test_every_node_is_its_own_host_as_in_the_netns_split(compose):
    """The split of tests/integration/test_netns.py (scripts/netns.sh: one network namespace per
    node, a bridge between them, SUBNET discovery, UDPv4 only): each node is a service, and no
    service shares the network, IPC or PID namespace or /dev/shm of the host or of another."""
    services = compose["services"]
    assert {s.name for s in NODES} <= set(services)
    for name, svc in services.items():
        shared = {"network_mode", "ipc", "pid", "uts"} & set(svc)
        assert not shared, f"{name} shares namespaces: {shared}"
        targets = [v.split(":")[1] if isinstance(v, str) else v.get("target")
                   for v in svc.get("volumes", [])]
        assert "/dev/shm" not in targets, name
        assert len(svc["networks"]) == 1
        env = svc["environment"]
        assert (env["ROS_AUTOMATIC_DISCOVERY_RANGE"], env["FASTDDS_BUILTIN_TRANSPORTS"]) \
            == ("SUBNET", "UDPv4")
    (net,) = {n for svc in services.values() for n in svc["networks"]}
    assert compose["networks"][net] == {"driver": "bridge"}  # not internal-only, no host network
    netns = (ROOT / "scripts/netns.sh").read_text()
    assert "FASTDDS_BUILTIN_TRANSPORTS=UDPv4" in netns and "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET" in netns


def test_compose_1_29_accepts_it(compose):
    """Debian bookworm's docker-compose 1.29 rejects a top-level `name:` ('name' does not match
    any of the regexes: '^x-'); the project name comes from -p. Its other top-level keys."""
    assert set(compose) <= {"version", "services", "networks", "volumes"} | {
        k for k in compose if k.startswith("x-")}
    assert "name" not in compose


def test_one_network_per_project(compose):
    """A network named by the file only (compose prefixes it with the project name): every -p
    gets its own; an `external` or fixed `name:` network would put every run on one."""
    for net in compose["networks"].values():
        assert not {"name", "external"} & set(net)


def test_node_is_not_pid_1_so_a_kill_9_inside_is_a_crash(compose):
    """Under docker-init the node is an ordinary process: `docker exec <c> kill -9 <pid>` ends
    it (PID 1 would ignore a SIGKILL from inside), the container exits non-zero, and
    restart: on-failure starts it again."""
    for name, svc in compose["services"].items():
        assert svc["init"] is True, name


def test_volumes(compose):
    s = compose["services"]
    assert "${WPMEC_MODELS:-../models}:/models:ro" in s["policy"]["volumes"]
    _, _, _, overrides = ros_args(s["policy"]["command"])
    assert overrides["policy.model_dir"].startswith("/models/")
    runs = "${WPMEC_RUNS:-../runs}:/data/runs"
    assert runs in s["recorder"]["volumes"] and runs in s["simulator"]["volumes"]
    # the bag, the summary and the checkpoint land on the host, in the run's directory, where a
    # restarted container finds them again
    _, _, _, rec = ros_args(s["recorder"]["command"])
    _, _, _, sim = ros_args(s["simulator"]["command"])
    run_dir = "/data/runs/${WPMEC_RUN:-compose}"
    assert rec["bag_dir"] == f"{run_dir}/bag"
    assert sim["sim.summary_path"] == f"{run_dir}/summary.json"
    assert sim["sim.checkpoint"] == f"{run_dir}/checkpoint.npz"


def test_restarts(compose):
    """A dead container comes back (bounded), as wpmec run restarts a dead node."""
    for name, svc in compose["services"].items():
        assert svc["restart"].startswith("on-failure:"), name
        assert 1 <= int(svc["restart"].split(":")[1]) <= 10


def check_copies(ins, context_root=ROOT):
    copies = [args for word, args in ins if word == "COPY"]
    assert copies
    for args in copies:
        if "--from=" in args:
            continue
        parts = [p for p in shlex.split(args) if not p.startswith("--")]
        for src in parts[:-1]:
            if src == "docker/wheelhouse":   # filled by make image (docker/wheelhouse.sh)
                continue
            assert (context_root / src).exists(), f"COPY {src}: no such path in the build context"


@pytest.mark.parametrize("name", ["Dockerfile", "Dockerfile.ros"])
def test_no_syntax_line(name):
    """BuildKit fetches a frontend image for `# syntax=`; no registry is reachable here."""
    first = (DOCKER / name).read_text().lstrip().splitlines()[0]
    assert not re.match(r"#\s*syntax\s*=", first, re.I), first
    assert "# syntax=" not in (DOCKER / name).read_text().replace(" `# syntax=`", "")


def stages(ins):
    """{stage name: [(instruction, arguments), ...]} of a multi-stage Dockerfile."""
    out, current = {}, None
    for word, args in ins:
        if word == "FROM":
            current = args.split()[-1] if " AS " in args.upper() else args
            out[current] = []
        elif current is not None:
            out[current].append((word, args))
    return out


def test_pip_dockerfile_stages():
    """A local base (no registry), a build stage with the wheelhouse and colcon, and two
    runtime stages that take only the venv, the install space (and torch) from it."""
    ins = dockerfile_instructions()
    assert ins[0] == ("ARG", "BASE_IMAGE=wpmec-base:bookworm")
    assert ("FROM", "${BASE_IMAGE} AS python") in ins
    st = stages(ins)
    assert list(st) == ["python", "build", "slim", "torch"]
    assert ("FROM", "python AS build") in ins and ("FROM", "python AS slim") in ins
    assert ("FROM", "slim AS torch") in ins
    check_copies(ins)
    build_runs = " ".join(a for w, a in st["build"] if w == "RUN")
    assert "--no-index --find-links /wheels" in build_runs
    assert "-m colcon --log-base /tmp/colcon-log build" in build_runs
    assert "--install-base install" in build_runs and ("WORKDIR", "/ws") in st["build"]
    for runtime in ("slim", "torch"):
        copies = [a for w, a in st[runtime] if w == "COPY"]
        from_build = {a.split()[1] for a in copies if a.startswith("--from=build")}
        assert from_build <= {"/opt/venv", "/ws/install", "/opt/torch"}, from_build
        assert not [a for a in copies if "wheelhouse" in a or "ros_ws" in a], copies
    assert "/opt/torch" not in " ".join(a for _, a in st["slim"])
    assert ("ENTRYPOINT", '["/entrypoint.sh"]') in st["slim"]
    assert "COPY docker/ros2 /usr/local/bin/ros2" in " ".join(
        f"{w} {a}" for w, a in st["slim"])


def test_pip_image_installs_the_nodes_dependencies_as_pinned():
    """The slim image's pins: the ROS 2 wheels, numpy and PyYAML from requirements.txt (each
    there exactly once) and docker/requirements-pip.txt, the pip-only dependencies that the
    package.xml files declare (test_pip_requirements_are_the_projects_pins)."""
    text = re.sub(r"\\\n", " ", (DOCKER / "Dockerfile").read_text())
    names = re.search(r"grep -E '\^\(([^']*)\)==' +/tmp/requirements.txt > /tmp/requirements-ros",
                      text).group(1).replace("\\[", "[").replace("\\]", "]").split("|")
    assert f'test "$(wc -l < /tmp/requirements-ros.txt)" = {len(names)}' in text
    lines = [ln.split("==")[0] for ln in (ROOT / "requirements.txt").read_text().splitlines()
             if "==" in ln and not ln.startswith("#")]
    for name in names:
        assert lines.count(name) == 1, name
    assert "ros-jazzy-rclpy[fastrtps]" in names and "torch" not in names
    assert "-r /tmp/requirements-ros.txt -r /tmp/requirements-pip.txt" in text
    assert "COPY requirements.txt docker/requirements-pip.txt /tmp/" in text


def test_ros_dockerfile_base_copies_and_build():
    ins = dockerfile_instructions("Dockerfile.ros")
    assert ins[0] == ("FROM", "ros:jazzy-ros-base")
    check_copies(ins)
    runs = " ".join(args for word, args in ins if word == "RUN")
    assert "rosdep install --from-paths /ws/src" in runs
    assert "python3 -m colcon build" in runs and "--install-base install" in runs
    assert ("WORKDIR", "/ws") in ins  # -> /ws/install, the prefix compose.yaml names
    entry = (DOCKER / "entrypoint.sh").read_text()
    assert "source /ws/install/setup.bash" in entry and "/opt/ros/" in entry
    assert ("ENTRYPOINT", '["/entrypoint.sh"]') in ins
    ignore = (DOCKER / "Dockerfile.ros.dockerignore").read_text().split()
    assert "*" in ignore and "!ros_ws/src/" in ignore and "!docker/" in ignore
    assert "docker/wheelhouse" in ignore


def package_files_module():
    import importlib.util
    spec = importlib.util.spec_from_file_location("package_files",
                                                  ROOT / "tests/unit/test_package_files.py")
    package_files = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(package_files)
    return package_files


def test_pip_requirements_are_the_projects_pins():
    def pins(path):
        return dict(ln.split("==", 1) for ln in (l.split("#")[0].strip()
                                                  for l in path.read_text().splitlines())
                    if "==" in ln)
    project = pins(ROOT / "requirements.txt")
    docker = pins(DOCKER / "requirements-pip.txt")
    assert {k: project[k] for k in docker} == docker
    torch = re.search(r"ARG TORCH_VERSION=(\S+)", (DOCKER / "Dockerfile.ros").read_text()).group(1)
    assert torch == project["torch"]
    # every pip-only dependency the package.xml files name is installed
    package_files = package_files_module()
    pip_only = set().union(*(package_files.declared(p)[1] for p in package_files.PACKAGES))
    assert pip_only <= set(docker) | {"torch"}


def test_container_dds_profile_is_the_projects_plus_udp_only(compose):
    """docker/fastdds-containers.xml: the project's participant lease times (one fact, checked
    equal here), UDPv4 as the only transport, a short heartbeat for reliable writers; compose
    points every service at it where both Dockerfiles install it."""
    import xml.etree.ElementTree as ET
    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}

    def lease(path):
        root = ET.parse(path).getroot()
        dc = root.find(".//d:participant/d:rtps/d:builtin/d:discovery_config", ns)
        return {k: (dc.find(f"d:{k}/d:sec", ns).text, dc.find(f"d:{k}/d:nanosec", ns).text)
                for k in ("leaseDuration", "leaseAnnouncement")}
    mine = DOCKER / "fastdds-containers.xml"
    project = ROOT / "ros_ws/src/wpmec_msgs_py/wpmec_msgs_py/fastdds.xml"
    assert lease(mine) == lease(project)
    root = ET.parse(mine).getroot()
    assert root.find(".//d:participant/d:rtps/d:useBuiltinTransports", ns).text == "false"
    assert [t.text for t in root.findall(".//d:transport_descriptor/d:type", ns)] == ["UDPv4"]
    hb = root.find(".//d:data_writer/d:times/d:heartbeatPeriod", ns)
    assert (int(hb.find("d:sec", ns).text), int(hb.find("d:nanosec", ns).text)) == (0, 100_000_000)
    for svc in compose["services"].values():
        env = svc["environment"]
        assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == env["FASTDDS_DEFAULT_PROFILES_FILE"] \
            == "/ws/fastdds-containers.xml"
    for name in ("Dockerfile", "Dockerfile.ros"):
        assert ("COPY", "docker/fastdds-containers.xml /ws/fastdds-containers.xml") in \
            dockerfile_instructions(name)
