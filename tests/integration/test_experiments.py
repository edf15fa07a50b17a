"""`wpmec experiments --quick` runs every algorithm and writes its CSV, plots and table."""
import csv
import subprocess
import sys

from wpmec_scheduler.algorithms import algorithm_names


def test_experiments_quick_writes_csv_plots_and_table(tmp_path):
    out = tmp_path / "exp"
    res = subprocess.run([sys.executable, "-m", "wpmec_bringup.cli", "experiments", "--quick",
                          "--out", str(out), "--timing-slots", "5"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert {r["algorithm"] for r in rows} == set(algorithm_names())
    assert {r["sweep"] for r in rows} == {"devices", "aps", "uavs"}
    for r in rows:
        if r.get("missing"):   # TEAM has no model for U = 5 (reported, not invented)
            assert r["algorithm"] == "team" and "no such model directory" in r["missing"]
            continue
        assert float(r["efficiency_mbit_per_j"]) > 0 and float(r["energy_per_slot_j"]) > 0
    for name in ("sweep_devices.png", "sweep_aps.png", "sweep_uavs.png", "execution_time.png"):
        assert (out / name).stat().st_size > 10_000
    table = (out / "results.md").read_text()
    assert "average efficiency (Mbit/J) vs world.num_devices" in table
    assert "**Targets of the learned UAV side (MURAL) at every point**" in table
    # A second run reuses the cache: every run is found, none recomputed (files untouched).
    cached = {f: f.stat().st_mtime_ns for f in (out / "cache").glob("*.json")}
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- results:begin -->\nstale\n<!-- results:end -->\nrest\n")
    # one cached run per distinct (algorithm, scenario, seed, training seed): 4 distinct
    # scenarios (the default point is shared by the three sweeps) x 2 seeds x each algorithm's
    # models there (every training seed of a learned one; a missing model is not cached)
    default = {("devices", "40"), ("aps", "4"), ("uavs", "4")}
    runs = {(r["algorithm"], "default" if (r["sweep"], r["value"]) in default
             else (r["sweep"], r["value"]), r["seed"], r["training_seed"])
            for r in rows if not r.get("missing")}
    assert len(cached) == len(runs) >= 4 * 2 * len(algorithm_names()) - 2 * 1
    assert {r["algorithm"] for r in rows if not r.get("missing")} == set(algorithm_names())
    res2 = subprocess.run([sys.executable, "-m", "wpmec_bringup.cli", "experiments", "--quick",
                           "--out", str(out), "--timing-slots", "5", "--readme", str(readme)],
                          capture_output=True, text=True, timeout=600)
    assert res2.returncode == 0
    assert {f: f.stat().st_mtime_ns for f in (out / "cache").glob("*.json")} == cached
    assert list(csv.DictReader((out / "runs.csv").open())) == rows
    text = readme.read_text()   # the README's Results block is what the run produced
    assert "stale" not in text and text.startswith("intro\n") and text.endswith("rest\n")
    assert "exp/sweep_devices.png" in text and "exp/results.md" in text
    assert "| algorithm | efficiency (Mbit/J) |" in text and "| lookahead |" in text
    assert "Targets of the learned UAV side met at" in text
    # --sweeps: one sweep alone, from the same cache (nothing recomputed)
    res3 = subprocess.run([sys.executable, "-m", "wpmec_bringup.cli", "experiments", "--quick",
                           "--out", str(out), "--timing-slots", "5", "--sweeps", "uavs"],
                          capture_output=True, text=True, timeout=600)
    assert res3.returncode == 0, res3.stderr[-3000:]
    assert {f: f.stat().st_mtime_ns for f in (out / "cache").glob("*.json")} == cached
    only = list(csv.DictReader((out / "runs.csv").open()))
    assert only == [r for r in rows if r["sweep"] == "uavs"]


def test_experiments_refuses_unknown_algorithm(tmp_path):
    res = subprocess.run([sys.executable, "-m", "wpmec_bringup.cli", "experiments", "--quick",
                          "--algorithms", "nope", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "unknown algorithm 'nope'" in res.stderr
