"""Start-up of the `wpmec` command: wall time of `wpmec --help` and of `wpmec bag info --help`
in fresh processes (target: `wpmec --help` under 0.5 s), median of 10 runs each.

    .venv/bin/python tests/benchmarks/bench_cli.py
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

WPMEC = Path(sys.executable).with_name("wpmec")


def wall(argv: list[str], runs: int = 10) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run([str(WPMEC), *argv], stdout=subprocess.DEVNULL, check=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


if __name__ == "__main__":
    print(f"load average {os.getloadavg()[0]:.2f}")
    for argv in (["--help"], ["bag", "--help"], ["run", "--help"], ["train", "--help"]):
        t = wall(argv)
        target = "  (target < 0.5 s)" if argv == ["--help"] else ""
        print(f"wpmec {' '.join(argv):<14} {t:.3f} s median of 10{target}")
