"""colcon build of the four packages, and the node graph run from install/ as `ros2 run` runs it.

The workspace is copied without build products (a clean tree) and built against this venv into a
temporary directory. The installed executables (install/<pkg>/lib/<pkg>/<exe>, what `ros2 run
<pkg> <exe>` executes) are then started by path, with the environment `source install/setup.bash`
gives, and must import the INSTALLED copies of the packages (checked with PYTHONVERBOSE): the
venv has them installed editable too, and an executable started without sourcing setup.bash
silently runs those instead.
"""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from wpmec_bringup.graph import NODES, RECORDER, graph_environment
from wpmec_sim.config import make_config, to_dict
from wpmec_sim.metrics import WALL_TIME_KEYS

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "ros_ws" / "src"
VENV_BIN = Path(sys.executable).parent
GRAPH_ONLY = set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}
RECORDER_SOURCE = SRC / RECORDER.package / (RECORDER.module.replace(".", "/") + ".py")
#: module files a process imported, as PYTHONVERBOSE=1 reports them: "# code object from
#: <file.py or 'file.pyc'>" and "# <file.pyc> matches <file.py>"
IMPORTED = re.compile(r"^# (?:code object from '?|\S+ matches )(\S+?/(?:wpmec_msgs_py|wpmec_sim|"
                      r"wpmec_scheduler|wpmec_bringup)/\S+?\.pyc?)'?$", re.M)


def exe(spec, install: Path) -> Path:
    return install / spec.package / "lib" / spec.package / spec.executable


def sourced_environment(install: Path, env: dict) -> dict:
    """The environment after `source install/setup.bash` (what a ROS user's shell has)."""
    out = subprocess.run(["bash", "-c", f"source '{install}/setup.bash' && env -0"], env=env,
                         capture_output=True, check=True, timeout=60)
    return dict(item.split("=", 1) for item in out.stdout.decode().split("\0") if "=" in item)


@pytest.fixture(scope="module")
def colcon(tmp_path_factory):
    base = tmp_path_factory.mktemp("colcon")
    src = base / "src"
    shutil.copytree(SRC, src, ignore=shutil.ignore_patterns(
        "*.egg-info", "__pycache__", "build", "install", "log"))
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH")}
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"  # as with the venv activated
    build = subprocess.run(
        [str(VENV_BIN / "colcon"), "--log-base", str(base / "log"), "build",
         "--base-paths", str(src), "--build-base", str(base / "build"),
         "--install-base", str(base / "install")],
        cwd=base, env=env, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    install = base / "install"
    return {"install": install, "env": env, "sourced": sourced_environment(install, env)}


def imported_files(log: Path) -> set[str]:
    return set(IMPORTED.findall(log.read_text(errors="replace")))


def use_environment(monkeypatch, env: dict) -> None:
    """Make os.environ (which Graph hands to its processes) exactly ``env``."""
    for k in list(os.environ):
        if k not in env:
            monkeypatch.delenv(k)
    for k, v in env.items():
        monkeypatch.setenv(k, v)


def test_colcon_install_layout(colcon):
    install = colcon["install"]
    pyver = f"python{sys.version_info.major}.{sys.version_info.minor}"
    for spec in (*NODES, RECORDER):
        path = exe(spec, install)
        assert path.is_file() and os.access(path, os.X_OK), path
        shebang = path.read_text().splitlines()[0]
        # the venv's interpreter: a ros2 run of it gets rclpy, torch, mcap from the venv
        assert Path(shebang[2:]).parent == VENV_BIN, shebang
        assert Path(shebang[2:]).name.startswith("python")
    for pkg in ("wpmec_msgs_py", "wpmec_sim", "wpmec_scheduler", "wpmec_bringup"):
        share = install / pkg / "share"
        assert (share / "ament_index" / "resource_index" / "packages" / pkg).is_file()
        assert (share / pkg / "package.xml").read_text() == (SRC / pkg / "package.xml").read_text()
        for cfg in (SRC / pkg / "config").glob("*.yaml"):
            assert (share / pkg / "config" / cfg.name).read_text() == cfg.read_text()
        assert (install / pkg / "lib" / pyver / "site-packages" / pkg / "__init__.py").is_file()
    assert (install / "wpmec_bringup" / "share" / "wpmec_bringup" / "launch" /
            "wpmec.launch.py").is_file()
    sourced = colcon["sourced"]
    assert str(install / "wpmec_sim") in sourced["AMENT_PREFIX_PATH"].split(os.pathsep)
    assert str(install / "wpmec_sim" / "lib" / pyver / "site-packages") in \
        sourced["PYTHONPATH"].split(os.pathsep)


def test_installed_graph_matches_the_python_m_graph(colcon, start_graph, tmp_path, monkeypatch):
    """Graph(executables=install/...) gives, slot for slot, what `wpmec run` (python -m) gives,
    and every node imports the installed copies."""
    cfg = make_config(overrides=["world.num_devices=15", "world.seed=11"])
    install = colcon["install"]
    runs = {}
    for how in ("installed", "python_m"):
        with monkeypatch.context() as mp:
            if how == "installed":
                use_environment(mp, {**colcon["sourced"], "PYTHONVERBOSE": "1",
                                     "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"],
                                     "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
                exes = {s.name: str(exe(s, install)) for s in NODES}
            else:
                exes = None
            graph = start_graph(cfg, executables=exes, slots=25, visualization=False)
            code = graph.wait("simulator", 120)
            assert code == 0, graph.log_tail("simulator")
            graph.stop()
            assert not graph.failed(), {n: graph.log_tail(n) for n in graph.failed()}
            runs[how] = json.loads((tmp_path / "summary.json").read_text())
            if how == "installed":
                for spec in NODES:
                    files = imported_files(graph.logs[spec.name])
                    assert files, f"{spec.name}: no import lines in its PYTHONVERBOSE log"
                    outside = sorted(f for f in files if not f.startswith(str(install)))
                    assert not outside, f"{spec.name} imported non-installed copies: {outside}"
    a, b = runs["installed"], runs["python_m"]
    assert a["summary"]["missed_total"] == b["summary"]["missed_total"] == 0
    assert len(a["per_slot"]) == len(b["per_slot"]) == 25
    for x, y in zip(a["per_slot"], b["per_slot"]):
        for k in x:
            if k not in GRAPH_ONLY:
                assert x[k] == y[k], (x["slot"], k, x[k], y[k])


def test_ros2_run_with_the_installed_params_files(colcon, tmp_path):
    """What the README tells a ROS user: each node by path, with its installed config file."""
    install, env = colcon["install"], graph_environment(int(os.environ.get("ROS_DOMAIN_ID") or 0))
    env.update({k: colcon["sourced"][k] for k in ("PYTHONPATH", "AMENT_PREFIX_PATH", "PATH")})
    summary = tmp_path / "ros2run-summary.json"
    procs = {}
    try:
        for spec in NODES:
            params = install / spec.package / "share" / spec.package / "config" / f"{spec.name}.yaml"
            extra = ["-p", "sim.slots:=6", "-p", f"sim.summary_path:={summary}"] \
                if spec.name == "simulator" else []
            log = (tmp_path / f"ros2run-{spec.name}.log").open("w")
            procs[spec.name] = subprocess.Popen(
                [str(exe(spec, install)), "--ros-args", "--params-file", str(params), *extra],
                env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        assert procs["simulator"].wait(timeout=120) == 0, \
            (tmp_path / "ros2run-simulator.log").read_text()[-2000:]
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    doc = json.loads(summary.read_text())
    assert doc["config"] == to_dict(make_config())  # the defaults the files carry
    assert len(doc["per_slot"]) == 6 and doc["summary"]["missed_total"] == 0


def test_unsourced_executable_runs_the_venv_copy(colcon, tmp_path):
    """Without `source install/setup.bash` the installed script still starts (its shebang is the
    venv's python), but imports what the venv has: here the editable source tree. Source it."""
    install = colcon["install"]
    env = graph_environment(int(os.environ.get("ROS_DOMAIN_ID") or 0))
    env.update(PYTHONVERBOSE="1")
    for k in ("PYTHONPATH", "AMENT_PREFIX_PATH"):
        env.pop(k, None)
    log = tmp_path / "unsourced.log"
    with log.open("w") as f:
        code = subprocess.run(
            [str(exe(NODES[0], install)), "--ros-args", "-p", "sim.expect_nodes:=0",
             "-p", "sim.slots:=1", "-p", "sim.decision_timeout:=0.1"],
            env=env, stdout=f, stderr=subprocess.STDOUT, timeout=120).returncode
    assert code == 0, log.read_text()[-2000:]
    files = imported_files(log)
    assert files and not any(f.startswith(str(install)) for f in files)


@pytest.mark.skipif(not RECORDER_SOURCE.is_file(),
                    reason=f"{RECORDER_SOURCE.relative_to(ROOT)} does not exist yet (being "
                    "written); its installed executable is checked once it does")
def test_installed_recorder_records_the_graph(colcon, start_graph, tmp_path, monkeypatch):
    install = colcon["install"]
    use_environment(monkeypatch, {**colcon["sourced"],
                                  "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"],
                                  "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    bag = tmp_path / "bag"
    graph = start_graph(make_config(overrides=["world.num_devices=10"]), slots=10,
                        visualization=False, record=True, bag_dir=str(bag),
                        executables={s.name: str(exe(s, install)) for s in (*NODES, RECORDER)})
    assert graph.wait("simulator", 120) == 0, graph.log_tail("simulator")
    graph.kill("recorder", signal.SIGINT)
    assert graph.procs["recorder"].returncode == 0, graph.log_tail("recorder")
    assert (bag / "metadata.yaml").is_file(), graph.log_tail("recorder")
