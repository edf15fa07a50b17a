"""--cpu-kernels avx2: a machine with AVX-512 trains the AVX2 machines' weights (wpmec_sim.kernels).
"""
import json
import shlex
import subprocess
import sys

import pytest
from test_training_reproducible import CFG, FIXTURE, TINY

from wpmec_scheduler.learning.card import cpu_numerics, train_command
from wpmec_sim import kernels

# the fixture's tiny configuration as `wpmec train` options (this process runs native kernels)
TINY_OPTIONS = shlex.split(train_command(CFG, TINY))[2:] + ["--no-eval", "--quiet"]


def test_the_kinds_and_their_environment():
    assert kernels.active({}) == "native"
    env = kernels.environment("avx2", {"PATH": "/bin"})
    assert env["PATH"] == "/bin" and kernels.active(env) == "avx2"
    assert kernels.active({**env, "ATEN_CPU_CAPABILITY": "avx512"}) == "native"  # all or none
    assert kernels.environment("native", {"PATH": "/bin"}) == {"PATH": "/bin"}
    with pytest.raises(ValueError, match="'sse' is not one of native, avx2"):
        kernels.check("sse")


def test_avx2_needs_a_cpu_with_it():
    assert kernels.unavailable("native", "") is None
    assert kernels.unavailable("avx2", "flags\t: fpu sse2 avx avx2 fma\n") is None
    assert kernels.unavailable("avx2", "flags\t: fpu sse2 avx\n") == "the CPU lacks avx2, fma"
    assert kernels.unavailable("avx2", "Features\t: fp asimd\n") == "the CPU lacks avx2, fma"


def test_native_does_not_start_over(monkeypatch):
    assert not kernels.needs_restart("native")
    for name, value in kernels.LIBRARY_ENV["avx2"].items():
        monkeypatch.setenv(name, value)
    assert not kernels.needs_restart("avx2")     # already there
    monkeypatch.delenv("ATEN_CPU_CAPABILITY")
    assert kernels.needs_restart("avx2")


def test_main_called_from_python_does_not_replace_its_caller(capsys, monkeypatch):
    from wpmec_bringup.cli import main
    monkeypatch.setattr(kernels.os, "execve", lambda *a: pytest.fail("the caller was replaced"))
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)   # (not already avx2 here)
    monkeypatch.setattr(kernels, "unavailable", lambda kind: None)   # (any CPU)
    with pytest.raises(SystemExit) as exc:
        main(["train", "--cpu-kernels", "avx2", "--out", "unused"])
    assert exc.value.code == 2
    assert "--cpu-kernels avx2: the kernels are set when a process starts" in \
        capsys.readouterr().err


def test_train_with_avx2_kernels_gives_the_avx2_digest_and_says_so(tmp_path):
    here = cpu_numerics()["model"]
    expected = [m["digests"]["mural"] for m in json.loads(FIXTURE.read_text())["machines"]
                if m["cpu"]["model"] == here and m["cpu"]["torch_capability"] == "AVX2"]
    if not expected or kernels.unavailable("avx2"):
        pytest.skip(f"the fixture holds no AVX2 digest written on this CPU model ({here})")
    out = tmp_path / "model"
    p = subprocess.run([sys.executable, "-m", "wpmec_bringup.cli", "train", "--cpu-kernels",
                        "avx2", *TINY_OPTIONS, "--out", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    card = json.loads((out / "card.json").read_text())
    assert card["versions"]["cpu_kernels"] == "avx2"
    assert card["versions"]["cpu"]["torch_capability"] == "AVX2"
    assert card["versions"]["cpu"]["numpy_simd"] == "AVX2"
    assert card["command"].startswith("wpmec train --cpu-kernels avx2 ")
    assert card["weights_digest"] in expected
