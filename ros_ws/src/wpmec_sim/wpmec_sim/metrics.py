"""Per-slot metrics and run summaries (model.md section 5, "Reported metrics").

One per-slot dict per environment and slot, with the same keys whether it comes from the headless
environment or from the simulator node; ``summarize`` turns a run's slots into the paper's
averages: mean efficiency (Mbit/J), mean bits per slot, mean energy per slot.
"""
from __future__ import annotations

import math
from array import array
from collections.abc import Iterable

import numpy as np
from wpmec_msgs_py.schema import METRICS_LABELS  # numpy-only: the one list of metric names

from .physics import SHORTFALL_TOLERANCE_J, SlotRecord

# The metrics that come from the physics record; the others are the loop's (rounds, misses...).
RECORD_KEYS = tuple(k for k in METRICS_LABELS if k in SlotRecord.__dataclass_fields__
                    and k != "slot")
LOOP_KEYS = tuple(k for k in METRICS_LABELS if k not in RECORD_KEYS and k != "slot")
# Metrics that depend on wall time, not on the simulated world: left out of comparisons.
WALL_TIME_KEYS = ("decision_latency_s",)


def slot_metrics(record: SlotRecord, slot_length: float, env: int = 0, **extra) -> dict:
    """Every metric label of one slot of environment ``env`` as a float (loop metrics from
    ``extra``, 0 when not given; sim_time = slot * T unless given)."""
    extra.setdefault("sim_time", record.slot * slot_length)
    unknown = set(extra) - set(LOOP_KEYS)
    if unknown:
        raise KeyError(f"not a metric label: {sorted(unknown)}")
    out = {"slot": float(record.slot)}
    for k in RECORD_KEYS:
        out[k] = float(getattr(record, k)[env])
    for k in LOOP_KEYS:
        out[k] = float(extra.get(k, 0.0))
    return out


_MEAN_KEYS = ("efficiency", "bits", "bits_local", "bits_offloaded", "energy", "energy_devices",
              "energy_uavs", "uav_violations", "device_shortfalls", "device_shortfalls_rounding", "tau",
              "audit_error")
# reported only when some slot has them (the loop's keys: the headless env has no misses)
_OPTIONAL_KEYS = ("n_starved", "infeasible", "missed", "rounds", "theorem3_differs")


def summarize(slots: Iterable[dict]) -> dict:
    """The run's averages; efficiency is the mean of per-slot eta (the paper's definition).
    ``slots`` is iterated once (a generator over a long run's journal need not be a list)."""
    cols = {k: array("d") for k in _MEAN_KEYS + _OPTIONAL_KEYS}
    present: set[str] = set()
    lat = array("d")
    n = 0
    for s in slots:
        n += 1
        for k, c in cols.items():
            v = s.get(k, 0.0)
            c.append(math.nan if v is None else v)
        present.update(k for k in _OPTIONAL_KEYS if k in s)
        if "decision_latency_s" in s:
            lat.append(s["decision_latency_s"])
    if not n:
        return {"slots": 0}

    def col(k):
        return np.frombuffer(cols[k], dtype=float)
    eff = col("efficiency")
    out = {
        "slots": n,
        "efficiency_mbit_per_j": float(eff.mean() / 1e6),
        "efficiency_std_mbit_per_j": float(eff.std() / 1e6),
        "bits_per_slot": float(col("bits").mean()),
        "bits_local_per_slot": float(col("bits_local").mean()),
        "bits_offloaded_per_slot": float(col("bits_offloaded").mean()),
        "energy_per_slot_j": float(col("energy").mean()),
        "energy_devices_per_slot_j": float(col("energy_devices").mean()),
        "energy_uavs_per_slot_j": float(col("energy_uavs").mean()),
        "uav_violations": int(col("uav_violations").sum()),
        "device_shortfalls": int(col("device_shortfalls").sum()),
        # deficits within physics.SHORTFALL_TOLERANCE_J: rounding, apart from the shortfalls
        "device_shortfalls_rounding": int(col("device_shortfalls_rounding").sum()),
        "mean_tau": float(col("tau").mean()),
        "max_audit_error": float(col("audit_error").max()),
    }
    for key in _OPTIONAL_KEYS:
        if key in present:
            v = col(key)
            out[f"{key}_total" if key != "rounds" else "mean_rounds"] = (
                float(v.mean()) if key == "rounds" else int(v.sum()))
    if lat:
        out["mean_decision_latency_ms"] = float(np.mean(lat) * 1e3)
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None)
            for k, v in out.items()}


def format_summary(summary: dict, title: str = "") -> str:
    """A short human-readable block for the terminal."""
    lines = [title] if title else []
    lines += [
        f"  slots                      {summary['slots']}",
        f"  average efficiency         {summary['efficiency_mbit_per_j']:.3f} Mbit/J "
        f"(std over slots {summary['efficiency_std_mbit_per_j']:.3f})",
        f"  average bits per slot      {summary['bits_per_slot'] / 1e6:.2f} Mbit "
        f"(local {summary['bits_local_per_slot'] / 1e6:.2f}, offloaded "
        f"{summary['bits_offloaded_per_slot'] / 1e6:.2f})",
        f"  average energy per slot    {summary['energy_per_slot_j']:.3f} J "
        f"(devices {summary['energy_devices_per_slot_j']:.3f}, UAVs "
        f"{summary['energy_uavs_per_slot_j']:.3f})",
        f"  UAV energy violations      {summary['uav_violations']}",
        f"  device phase shortfalls    {summary['device_shortfalls']} (deficit > "
        f"{SHORTFALL_TOLERANCE_J:g} J; rounding-level, not counted: "
        f"{summary.get('device_shortfalls_rounding', 0)})",
    ]
    for key, label in (("n_starved_total", "starved device-slots"),
                       ("infeasible_total", "infeasible schedules"),
                       ("missed_total", "deadline misses"),
                       ("mean_rounds", "mean alternation rounds")):
        if key in summary:
            value = summary[key]
            lines.append(f"  {label:<27}{value:.2f}" if isinstance(value, float)
                         else f"  {label:<27}{value}")
    if "mean_decision_latency_ms" in summary:
        lines.append(f"  mean decision latency      {summary['mean_decision_latency_ms']:.3f} ms")
    return "\n".join(lines)
