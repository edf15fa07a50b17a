"""The ROS package metadata says what the code does: dependencies, executables, params files, launch.

* every ``import`` of a package's modules (and its launch files) is declared in its package.xml:
  as an ``exec_depend`` rosdep key, or by name in the ``pip-only`` comment;
* setup.py installs one console script per node of ``graph.NODES`` (+ the recorder);
* ``config/*.yaml`` are exactly what ``graph.node_parameters()`` gives each node by default, so
  ``ros2 run ... --params-file share/<pkg>/config/<node>.yaml`` runs what ``wpmec run`` runs.
  Regenerate them with ``.venv/bin/python tests/unit/test_package_files.py --write-params``;
* ``launch/wpmec.launch.py`` starts ``graph.NODES`` with ``node_parameters()`` (checked with stub
  ``launch``/``launch_ros`` modules: neither is installable here).
"""
from __future__ import annotations

import ast
import importlib.util
import sys
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "ros_ws" / "src"
PACKAGES = ("wpmec_msgs_py", "wpmec_sim", "wpmec_scheduler", "wpmec_bringup")
LAUNCH_FILE = SRC / "wpmec_bringup" / "launch" / "wpmec.launch.py"

#: top-level Python module -> rosdep key (modules named like their ROS package map to themselves)
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "pytest": "python3-pytest",
}
#: top-level Python module -> pip distribution (no rosdep key on Jazzy)
PIP_NAMES = {
    "torch": "torch",
    "mcap": "mcap",
    "mcap_ros2": "mcap-ros2-support",
    "zstandard": "zstandard",
    "lz4": "lz4",
    "rosbags": "rosbags",
    "gymnasium": "gymnasium",
    "pettingzoo": "pettingzoo",
}


# ---------------------------------------------------------------------------------------------
# package.xml


def read_package_xml(pkg: str) -> tuple[ET.Element, list[str]]:
    """The parsed package.xml and the text of its comments."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.parse(SRC / pkg / "package.xml", parser).getroot()
    comments = [el.text or "" for el in root.iter() if el.tag is ET.Comment]
    return root, comments


def declared(pkg: str) -> tuple[set[str], set[str]]:
    """(exec_depend keys, pip-only names) of a package."""
    root, comments = read_package_xml(pkg)
    keys = {el.text.strip() for el in root.findall("exec_depend")}
    keys |= {el.text.strip() for el in root.findall("depend")}
    pip: set[str] = set()
    for c in comments:
        if c.strip().lower().startswith("pip-only"):
            pip |= {name.strip() for name in c.split(":", 1)[1].split(",") if name.strip()}
    return keys, pip


def imported_modules(files: list[Path]) -> dict[str, set[str]]:
    """Top-level module -> files that import it (absolute imports, anywhere in the file)."""
    found: dict[str, set[str]] = {}
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for n in names:
                found.setdefault(n.split(".")[0], set()).add(str(f.relative_to(SRC)))
    return found


def package_sources(pkg: str) -> list[Path]:
    files = sorted((SRC / pkg / pkg).rglob("*.py"))
    files += sorted((SRC / pkg / "launch").glob("*.launch.py"))
    return files


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_declares_every_import(pkg):
    keys, pip = declared(pkg)
    missing = []
    for module, where in sorted(imported_modules(package_sources(pkg)).items()):
        if module in sys.stdlib_module_names or module == pkg or module == "__future__":
            continue
        if module in PIP_NAMES:
            if PIP_NAMES[module] not in pip:
                missing.append(f"{module} (pip {PIP_NAMES[module]!r}, add it to the pip-only "
                               f"comment) imported by {sorted(where)}")
            continue
        key = ROSDEP_KEYS.get(module, module)
        if key not in keys:
            missing.append(f"{module} (<exec_depend>{key}</exec_depend>) imported by "
                           f"{sorted(where)}")
    assert not missing, f"{pkg}/package.xml does not declare:\n  " + "\n  ".join(missing)


def test_msgs_package_declares_the_registry_types():
    """The topic registry imports its message classes by name (importlib), not by statement."""
    from wpmec_msgs_py.topics import TOPICS
    keys, _ = declared("wpmec_msgs_py")
    assert {t.type_name.split("/")[0] for t in TOPICS.values()} <= keys


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_is_consistent(pkg):
    root, _ = read_package_xml(pkg)
    assert root.get("format") == "3"
    assert root.findtext("name") == pkg
    assert root.find("export/build_type").text == "ament_python"
    setup = (SRC / pkg / "setup.py").read_text()
    assert f"version='{root.findtext('version')}'" in setup
    # the architecture's direction: msgs <- sim <- scheduler
    keys, _ = declared(pkg)
    allowed = set(PACKAGES[:PACKAGES.index(pkg)])
    assert {k for k in keys if k.startswith("wpmec_")} <= allowed


def console_scripts(pkg: str) -> dict[str, str]:
    tree = ast.parse((SRC / pkg / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "entry_points":
            entry_points = ast.literal_eval(node.value)
            return dict(s.replace(" ", "").split("=", 1)
                        for s in entry_points.get("console_scripts", []))
    return {}


def test_every_node_has_an_installed_executable():
    from wpmec_bringup.graph import NODES, RECORDER
    for spec in (*NODES, RECORDER):
        scripts = console_scripts(spec.package)
        assert scripts.get(spec.executable) == f"{spec.module}:main", (spec, scripts)
        assert spec.module.split(".")[0] == spec.package
    for spec in NODES:
        path = SRC / spec.package / (spec.module.replace(".", "/") + ".py")
        assert path.is_file(), path


@pytest.mark.parametrize("pkg", PACKAGES)
def test_setup_cfg_installs_scripts_where_ros2_run_looks(pkg):
    text = (SRC / pkg / "setup.cfg").read_text()
    assert f"script_dir=$base/lib/{pkg}" in text
    assert f"install_scripts=$base/lib/{pkg}" in text
    assert (SRC / pkg / "resource" / pkg).is_file()


# ---------------------------------------------------------------------------------------------
# config/*.yaml: the default params files, generated from graph.node_parameters()

PARAMS_HEADER = """\
# Parameters of the {node} node: what `wpmec run` gives it by default ({origin}).
# Generated from wpmec_bringup.graph.node_parameters(); do not edit by hand. Regenerate with
#   .venv/bin/python tests/unit/test_package_files.py --write-params
# Use (after `colcon build` and `source install/setup.bash`):
#   ros2 run {package} {executable} --ros-args --params-file \\
#     $(ros2 pkg prefix {package})/share/{package}/config/{node}.yaml
# Override one value with `-p key:=value` after it, e.g. -p {example}
"""
EXAMPLES = {"simulator": "sim.rate:=1.0", "device_scheduler": "scheduler.device_side:=mural",
            "policy": "policy.algorithm:=random", "recorder": "bag_dir:=runs/mine/bag"}


def expected_params_files() -> dict[Path, str]:
    """Path of each default params file -> its content."""
    import io

    import yaml
    from wpmec_bringup.graph import NODES, RECORDER, RunOptions, node_parameters
    from wpmec_sim.config import make_config
    from wpmec_sim.ros_params import node_params_yaml, nest

    cfg = make_config()
    plain = node_parameters(cfg, RunOptions())
    recorded = node_parameters(cfg, RunOptions(record=True))

    class NoAliases(yaml.SafeDumper):  # as ros_params.write_params_file: rcl refuses aliases
        def ignore_aliases(self, data):
            return True

    out = {}
    for spec, params, origin in [*((s, plain[s.name], "no recording") for s in NODES),
                                 (RECORDER, recorded[RECORDER.name], "`wpmec run --record`")]:
        text = io.StringIO()
        text.write(PARAMS_HEADER.format(node=spec.name, package=spec.package,
                                        executable=spec.executable, origin=origin,
                                        example=EXAMPLES[spec.name]))
        yaml.dump(node_params_yaml(spec.name, nest(params)), text, Dumper=NoAliases,
                  sort_keys=False)
        out[SRC / spec.package / "config" / f"{spec.name}.yaml"] = text.getvalue()
    return out


def test_params_files_match_the_generator():
    stale = [str(p.relative_to(ROOT)) for p, text in expected_params_files().items()
             if not p.is_file() or p.read_text() != text]
    assert not stale, ("default params files differ from graph.node_parameters(): "
                       f"{stale}; regenerate with `.venv/bin/python "
                       "tests/unit/test_package_files.py --write-params`")


def test_params_files_load_into_the_node_dataclasses():
    """What rcl would read from each file rebuilds a valid configuration."""
    import yaml
    from wpmec_sim.config import WpmecConfig, from_dict, make_config, to_dict, validate
    for path in expected_params_files():
        doc = yaml.safe_load(path.read_text())
        (node, body), = doc.items()
        params = body["ros__parameters"]
        assert node == path.stem
        if node == "recorder":
            continue
        scenario = {k: v for k, v in params.items() if k in {f for f in to_dict(make_config())}}
        cfg = from_dict(WpmecConfig, scenario)
        validate(cfg)
        assert cfg == make_config()


# ---------------------------------------------------------------------------------------------
# launch/wpmec.launch.py, without launch/launch_ros


def load_launch_module():
    spec = importlib.util.spec_from_file_location("wpmec_launch", LAUNCH_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # must not import launch at module level
    return mod


def test_launch_file_imports_launch_only_inside_functions():
    tree = ast.parse(LAUNCH_FILE.read_text())
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    names = {a.name.split(".")[0] for n in top for a in n.names} | {
        n.module.split(".")[0] for n in top if isinstance(n, ast.ImportFrom) and n.module}
    assert not names & {"launch", "launch_ros"}, names
    assert "generate_launch_description" in {f.name for f in tree.body
                                             if isinstance(f, ast.FunctionDef)}


@pytest.mark.parametrize("record", [False, True])
def test_launch_nodes_are_graph_nodes_with_node_parameters(tmp_path, record):
    from wpmec_bringup.graph import RunOptions, node_parameters, nodes_for
    from wpmec_sim.config import make_config
    mod = load_launch_module()
    args = dict(mod.DEFAULTS, run_dir=str(tmp_path), record=str(record).lower(),
                algorithm="random", slots="25", rate="2.0", seed="7")
    launched = mod.graph_nodes(args)
    cfg = make_config(overrides=["world.seed=7"])
    opt = RunOptions(algorithm="random", slots=25, rate=2.0, record=record,
                     summary_path=str(tmp_path / "summary.json"),
                     bag_dir=str(tmp_path / "bag") if record else "")
    want = node_parameters(cfg, opt)
    assert [(n["package"], n["executable"], n["name"]) for n in launched] == [
        (s.package, s.executable, s.name) for s in nodes_for(opt)]
    for n in launched:
        assert n["parameters"] == want[n["name"]], n["name"]


def _stub_launch_modules(monkeypatch):
    """Minimal launch / launch_ros stand-ins that record what the launch file builds."""
    made = []

    def recorder(kind):
        class Action:
            def __init__(self, *args, **kwargs):
                self.kind, self.args, self.kwargs = kind, args, kwargs
                made.append(self)
        Action.__name__ = kind
        return Action

    mods = {name: types.ModuleType(name) for name in (
        "launch", "launch.actions", "launch.substitutions", "launch.events",
        "launch.event_handlers", "launch_ros", "launch_ros.actions")}
    mods["launch"].LaunchDescription = recorder("LaunchDescription")
    for kind in ("DeclareLaunchArgument", "OpaqueFunction", "Shutdown", "EmitEvent",
                 "RegisterEventHandler", "LogInfo"):
        setattr(mods["launch.actions"], kind, recorder(kind))
    mods["launch.substitutions"].LaunchConfiguration = recorder("LaunchConfiguration")
    mods["launch_ros.actions"].Node = recorder("Node")
    for name, m in mods.items():
        monkeypatch.setitem(sys.modules, name, m)
    return made


def test_launch_defaults_are_wpmec_run_defaults():
    from wpmec_bringup.cli import build_parser
    mod = load_launch_module()
    run = build_parser().parse_args(["run"])
    cfg, opt, _ = mod.run_options(dict(mod.DEFAULTS, run_dir="runs/x"))
    assert (opt.algorithm, opt.slots, opt.rate, opt.decision_timeout, opt.visualization,
            opt.record, opt.model_dir) == (run.algorithm, run.slots, run.rate, run.deadline,
                                           not run.no_viz, not getattr(run, "no_record", True),
                                           run.model or "")
    from wpmec_sim.config import make_config
    assert cfg == make_config()


def test_generate_launch_description_with_stub_launch(monkeypatch, tmp_path):
    from wpmec_bringup.graph import RunOptions, nodes_for
    made = _stub_launch_modules(monkeypatch)
    mod = load_launch_module()
    ld = mod.generate_launch_description()
    declared_args = {a.args[0] if a.args else a.kwargs["name"]
                     for a in made if a.kind == "DeclareLaunchArgument"}
    assert declared_args == set(mod.DEFAULTS)
    (opaque,) = [a for a in made if a.kind == "OpaqueFunction"]
    assert ld.kind == "LaunchDescription"

    class Context:
        launch_configurations = dict(mod.DEFAULTS, run_dir=str(tmp_path))
    nodes = opaque.kwargs["function"](Context())
    assert [(n.kwargs["package"], n.kwargs["executable"], n.kwargs["name"]) for n in nodes] == [
        (s.package, s.executable, s.name) for s in nodes_for(RunOptions(record=True))]
    params_file = tmp_path / "params.yaml"
    for n in nodes:
        assert n.kwargs["parameters"] == [str(params_file)]
    assert params_file.is_file()
    sim = nodes[0]
    assert sim.kwargs["name"] == "simulator" and "on_exit" in sim.kwargs


if __name__ == "__main__":
    if sys.argv[1:] != ["--write-params"]:
        sys.exit("usage: test_package_files.py --write-params")
    for path, text in expected_params_files().items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f"wrote {path.relative_to(ROOT)}")
