"""docker/ros2, the `ros2 run` of the pip image: it finds an executable as ros2run does (the
package's prefix on AMENT_PREFIX_PATH, then lib/<pkg>/<exe>), runs it in its own place (exec),
and turns every other verb away with exit 2."""
import importlib.machinery
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

SHIM = Path(__file__).resolve().parents[2] / "docker" / "ros2"


def load_shim():
    loader = importlib.machinery.SourceFileLoader("ros2_shim", str(SHIM))
    spec = importlib.util.spec_from_loader("ros2_shim", loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


shim = load_shim()


def make_package(prefix: Path, package: str, executables: dict[str, str]) -> None:
    """A colcon/ament install prefix with ``package`` and its executables (name -> script)."""
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / package
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text("")
    for name, body in executables.items():
        exe = prefix / "lib" / package / name
        exe.parent.mkdir(parents=True, exist_ok=True)
        exe.write_text(body)
        exe.chmod(0o755)


def run(args, env):
    return subprocess.run([sys.executable, str(SHIM), *args], env=env, capture_output=True,
                          text=True, timeout=30)


@pytest.fixture
def workspace(tmp_path):
    a, b = tmp_path / "install_a", tmp_path / "install_b"
    script = "#!/bin/sh\necho \"$0 $*\"\nexit 7\n"
    make_package(a, "pkg_a", {"talker": script})
    (a / "lib" / "pkg_a" / "not_executable").write_text("")
    make_package(b, "pkg_a", {"listener": script})    # shadowed: the first prefix wins
    make_package(b, "pkg_b", {"node": script})
    env = {**os.environ, "AMENT_PREFIX_PATH": os.pathsep.join([str(a), str(b)])}
    return a, b, env


def test_finds_the_executable_of_the_first_prefix_with_the_package(workspace):
    a, b, env = workspace
    prefixes = shim.ament_prefixes(env)
    assert shim.executable_path("pkg_a", "talker", prefixes) == str(a / "lib/pkg_a/talker")
    assert shim.executable_path("pkg_b", "node", prefixes) == str(b / "lib/pkg_b/node")
    with pytest.raises(shim.RunError, match="No executable found"):
        shim.executable_path("pkg_a", "listener", prefixes)   # pkg_a is install_a's
    with pytest.raises(shim.RunError, match="No executable found"):
        shim.executable_path("pkg_a", "not_executable", prefixes)
    with pytest.raises(shim.RunError, match="Package 'nope' not found"):
        shim.executable_path("nope", "talker", prefixes)


def test_two_executables_of_one_name_are_an_error(workspace):
    a, _, env = workspace
    sub = a / "lib" / "pkg_a" / "sub"
    sub.mkdir()
    (sub / "talker").write_text("#!/bin/sh\n")
    (sub / "talker").chmod(0o755)
    with pytest.raises(shim.RunError, match="Multiple executables found"):
        shim.executable_path("pkg_a", "talker", shim.ament_prefixes(env))


def test_run_execs_the_executable_with_its_arguments_and_exit_code(workspace):
    a, _, env = workspace
    out = run(["run", "pkg_a", "talker", "--ros-args", "-p", "x:=1"], env)
    assert out.returncode == 7, out.stderr          # the executable's own exit code
    assert out.stdout.strip() == f"{a / 'lib/pkg_a/talker'} --ros-args -p x:=1"
    pre = run(["run", "--prefix", "env WPMEC_SHIM=1", "pkg_b", "node", "a b"], env)
    assert pre.returncode == 7 and pre.stdout.strip().endswith("node a b")


def test_run_replaces_itself_with_the_executable(workspace):
    """exec, not a child process: signals (docker stop, kill -9) reach the node itself."""
    a, _, env = workspace
    make_package(a, "pkg_a", {"parent": "#!/bin/sh\necho $PPID\n"})
    out = run(["run", "pkg_a", "parent"], env)
    assert out.returncode == 0 and int(out.stdout) == os.getpid()


def test_run_errors_say_what_is_missing(workspace):
    _, _, env = workspace
    missing = run(["run", "nope", "talker"], env)
    assert missing.returncode == 1 and "Package 'nope' not found" in missing.stderr
    noexe = run(["run", "pkg_a", "nope"], env)
    assert noexe.returncode == 1 and "No executable found" in noexe.stderr
    unsourced = run(["run", "pkg_a", "talker"], {**env, "AMENT_PREFIX_PATH": ""})
    assert unsourced.returncode == 1 and "AMENT_PREFIX_PATH is empty" in unsourced.stderr
    usage = run(["run"], env)
    assert usage.returncode == 2 and "package_name" in usage.stderr   # argparse's usage error


@pytest.mark.parametrize("verb", ["launch", "topic", "node", "bag", "pkg"])
def test_other_verbs_need_a_full_ros2_install(workspace, verb):
    _, _, env = workspace
    out = run([verb, "list"], env)
    assert out.returncode == 2
    assert f"`ros2 {verb}` needs a full ROS 2 install" in out.stderr
    assert "docker/Dockerfile.ros" in out.stderr and out.stdout == ""


def test_help(workspace):
    _, _, env = workspace
    out = run(["--help"], env)
    assert out.returncode == 0 and "only `ros2 run`" in out.stdout
    assert run([], env).returncode == 2
