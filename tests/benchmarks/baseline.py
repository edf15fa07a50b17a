"""The slot core as it was at a given commit, importable next to today's, for benchmark ratios.

``load(name, commit)`` reads the source of ``wpmec_sim.physics``, ``wpmec_sim.env`` or
``wpmec_scheduler.device_scheduling`` at ``commit`` with ``git show`` and executes it as a
module of its own (``wpmec_sim._baseline_physics`` ...), so that one process can time the old
and the new code on the same inputs. The old env runs on the old physics. Only benchmarks use
this; it needs a git checkout that contains the commit.
"""
from __future__ import annotations

import importlib.util
import subprocess
import time
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# The last commit before the slot core's per-call overhead was cut (issue 17).
BASELINE_COMMIT = "77b9ad5"
PATHS = {
    "wpmec_sim.physics": "ros_ws/src/wpmec_sim/wpmec_sim/physics.py",
    "wpmec_sim.env": "ros_ws/src/wpmec_sim/wpmec_sim/env.py",
    "wpmec_scheduler.device_scheduling":
        "ros_ws/src/wpmec_scheduler/wpmec_scheduler/device_scheduling.py",
}


def load(name: str, commit: str = BASELINE_COMMIT):
    """Module ``name`` (a key of PATHS) as of ``commit``."""
    package, short = name.rsplit(".", 1)
    mod_name = f"{package}._baseline_{short}_{commit}"
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    source = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:{PATHS[name]}"],
                            check=True, capture_output=True, text=True).stdout
    # The old env and device scheduler use the old physics.
    if name != "wpmec_sim.physics":
        physics = load("wpmec_sim.physics", commit).__name__
        source = source.replace("from .physics import", f"from {physics} import")
        source = source.replace("from wpmec_sim.physics import", f"from {physics} import")
    spec = importlib.util.spec_from_loader(mod_name, loader=None)
    module = importlib.util.module_from_spec(spec)
    module.__package__ = package
    sys.modules[mod_name] = module
    exec(compile(source, f"{commit}:{PATHS[name]}", "exec"), module.__dict__)
    return module


def load_or_say_why(module: str):
    """``load(module)``, or None after printing why there is no comparison (no git, or a
    checkout without the baseline commit, e.g. a shallow clone)."""
    try:
        return load(module)
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f"no comparison with the baseline commit {BASELINE_COMMIT}: {exc}")
        return None


def best_seconds(call, rounds: int, inner: int) -> float:
    """Best time of one call in seconds: the minimum over ``rounds`` runs of ``inner`` calls
    (the run least disturbed by other jobs)."""
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(inner):
            call()
        best = min(best, time.perf_counter() - t0)
    return best / inner
