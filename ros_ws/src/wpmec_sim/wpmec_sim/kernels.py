"""Which SIMD kernels numpy and torch compute with: ``native`` (what the CPU offers) or ``avx2``.

torch and numpy pick their kernels by the CPU's SIMD level, and AVX-512 kernels round some
floats otherwise than AVX2 ones (numpy's float64 loops in the slot model, torch's in the
networks), so a training run or a headless rollout on an AVX-512 machine leaves an AVX2
machine's path from the first such operation on. ``avx2`` makes an x86-64 machine with AVX-512
compute with the AVX2 kernels: on the AMD EPYC AVX-512 VM of 2026-12-24, `mural-default`'s
seed 0, trained on the AVX2 VM, retrained from its card to the same weights digest and the same
evaluation floats. (On an AVX2 machine ``avx2`` changes nothing.)

The libraries read these settings once, numpy when it is imported: a process that needs other
kernels than its environment gives starts over with the environment set (``reexec``), before
it computes anything. The ``wpmec`` commands that train or evaluate take ``--cpu-kernels``.
"""
from __future__ import annotations

import os
import sys

KERNELS = ("native", "avx2")

#: the environment of each kind: torch's dispatch level, MKL's and oneDNN's instruction sets,
#: OpenBLAS's core type, and numpy's dispatch targets above X86_V3 (AVX2) switched off
LIBRARY_ENV = {
    "native": {},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2",
             "ONEDNN_MAX_CPU_ISA": "AVX2", "OPENBLAS_CORETYPE": "Haswell",
             "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"},
}


def check(kind: str) -> str:
    if kind not in KERNELS:
        raise ValueError(f"cpu kernels: {kind!r} is not one of {', '.join(KERNELS)}")
    return kind


def unavailable(kind: str, cpuinfo: str | None = None) -> str | None:
    """Why this machine cannot compute with ``kind`` (None: it can). ``avx2`` needs an x86-64
    CPU with AVX2 and FMA (/proc/cpuinfo's flags)."""
    if check(kind) == "native":
        return None
    if cpuinfo is None:
        try:
            with open("/proc/cpuinfo", encoding="utf-8") as f:
                cpuinfo = f.read()
        except OSError:
            return "no /proc/cpuinfo to read the CPU's flags from"
    flags = next((set(line.split(":", 1)[1].split()) for line in cpuinfo.splitlines()
                  if line.startswith("flags")), set())
    missing = sorted({"avx2", "fma"} - flags)
    return f"the CPU lacks {', '.join(missing)}" if missing else None


def active(environ=os.environ) -> str:
    """The kind this process's environment sets: ``avx2`` when every one of its settings is
    there, else ``native``."""
    avx2 = LIBRARY_ENV["avx2"]
    return "avx2" if all(environ.get(k) == v for k, v in avx2.items()) else "native"


def environment(kind: str, environ=os.environ) -> dict[str, str]:
    """``environ`` with the settings of ``kind`` added."""
    return {**environ, **LIBRARY_ENV[check(kind)]}


def needs_restart(kind: str) -> bool:
    """Whether this process must start over to compute with ``kind`` (``native`` leaves the
    environment as it is)."""
    return check(kind) != "native" and active() != kind


def reexec(kind: str, argv: list[str], module: str) -> None:
    """Start this process over as ``python -m module argv`` with the kernels of ``kind``."""
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, "-m", module, *argv], environment(kind))
