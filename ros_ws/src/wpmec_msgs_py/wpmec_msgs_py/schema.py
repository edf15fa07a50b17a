"""The schemas of the contract's tables and of the metrics vector, defined once.

numpy only: no rclpy and no message classes, so that the physics core can build its
per-slot metrics dict (keyed by ``METRICS_LABELS``) or its tables without ROS installed.
``contract.py`` encodes these schemas as messages; ``topics.py`` documents them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    'FieldSpec',
    'schema_dtype',
    'STATE_FIELDS',
    'STATE_DTYPE',
    'DEVICE_FIELDS',
    'DEVICE_DTYPE',
    'UAV_FIELDS',
    'UAV_DTYPE',
    'DEVICE_DECISION_FIELDS',
    'DEVICE_DECISION_DTYPE',
    'UAV_DECISION_FIELDS',
    'UAV_DECISION_DTYPE',
    'KIND_DEVICE',
    'KIND_UAV',
    'METRICS_FIELDS',
    'METRICS_LABELS',
    'METRICS_INDEX',
    'METRICS_COUNTS',
]


@dataclass(frozen=True)
class FieldSpec:
    """One column of a table: its name, numpy dtype (little endian) and meaning."""

    name: str
    dtype: str
    doc: str

    @property
    def np_dtype(self) -> np.dtype:
        return np.dtype(self.dtype)


def schema_dtype(fields: tuple[FieldSpec, ...]) -> np.dtype:
    """The packed numpy structured dtype of a schema, in schema order."""
    return np.dtype([(f.name, f.dtype) for f in fields])


def _pick(fields: tuple[FieldSpec, ...], names: tuple[str, ...]) -> tuple[FieldSpec, ...]:
    by_name = {f.name: f for f in fields}
    return tuple(by_name[n] for n in names)


KIND_DEVICE = 0
KIND_UAV = 1

#: /wpmec/state: one row per device, then one row per UAV.
STATE_FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec('kind', '<u1', '0 = device, 1 = UAV'),
    FieldSpec('id', '<u4', 'index within its kind: 0..M-1 or 0..U-1'),
    FieldSpec('x', '<f8', 'm, frame map'),
    FieldSpec('y', '<f8', 'm, frame map'),
    FieldSpec('z', '<f8', 'm, frame map'),
    FieldSpec('energy', '<f8', 'battery at the start of the slot, J'),
    FieldSpec('ap_gain', '<f8', 'devices: aggregate AP channel gain hhat_m; UAVs: 0'),
    FieldSpec('beta', '<u1', 'UAVs: last beta (1 serving, 0 charging); devices: 0'),
)
STATE_DTYPE = schema_dtype(STATE_FIELDS)

#: StateMsg.devices: the device rows of /wpmec/state without kind and beta.
DEVICE_FIELDS = _pick(STATE_FIELDS, ('id', 'x', 'y', 'z', 'energy', 'ap_gain'))
DEVICE_DTYPE = schema_dtype(DEVICE_FIELDS)

#: StateMsg.uavs: the UAV rows of /wpmec/state without kind and ap_gain.
UAV_FIELDS = _pick(STATE_FIELDS, ('id', 'x', 'y', 'z', 'energy', 'beta'))
UAV_DTYPE = schema_dtype(UAV_FIELDS)

_ROUND = FieldSpec('round', '<u4', 'alternation round i >= 1 (same in every row)')
# Who ends a slot's alternation: the policy (converged, or round I_max). The device scheduler
# cannot know that a round converges, so its flag marks only the round that must be the last.
_DEVICE_FINAL = FieldSpec('final', '<u1', '1 only at round I_max (scheduling.max_rounds), the '
                          'last possible round, else 0. The simulator applies the device '
                          'decision of the round whose UAV decision has final = 1, so a slot '
                          'that the policy ends before I_max applies one with final = 0 (same '
                          'in every row)')
_UAV_FINAL = FieldSpec('final', '<u1', '1 on the round the simulator applies (the policy found '
                       'the alternation converged, or round I_max), else 0 (same in every row)')

#: /wpmec/decision/devices: one row per device.
DEVICE_DECISION_FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec('id', '<u4', 'device index 0..M-1'),
    FieldSpec('alpha', '<u1', '1 = type-1 (offloads in phase 1), 0 = type-2'),
    FieldSpec('tau', '<f8', 'phase-1 share of the slot, in [0, 1] (same in every row)'),
    _ROUND,
    _DEVICE_FINAL,
    FieldSpec('local', '<u1', '1 = devices also compute locally, 0 = offloading only (the OO '
                              'baseline) (same in every row)'),
    FieldSpec('starved', '<u4', 'devices no tau could satisfy this slot, a count (same in every row)'),
    FieldSpec('infeasible', '<u1', '1 if the devices had no common feasible tau (same in every row)'),
)
DEVICE_DECISION_DTYPE = schema_dtype(DEVICE_DECISION_FIELDS)

#: /wpmec/decision/uavs: one row per UAV.
UAV_DECISION_FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec('id', '<u4', 'UAV index 0..U-1'),
    FieldSpec('beta', '<u1', '1 = type-1 (serves and computes), 0 = type-2 (charges)'),
    FieldSpec('x', '<f8', 'waypoint q_u, m, frame map'),
    FieldSpec('y', '<f8', 'waypoint q_u, m, frame map'),
    FieldSpec('z', '<f8', 'waypoint q_u, m, frame map'),
    _ROUND,
    _UAV_FINAL,
)
UAV_DECISION_DTYPE = schema_dtype(UAV_DECISION_FIELDS)

#: /wpmec/metrics: entry i of Float64MultiArray.data is METRICS_FIELDS[i]; layout.dim[0].label
#: carries the labels, joined by commas. (label, meaning and unit).
METRICS_FIELDS: tuple[tuple[str, str], ...] = (
    ('slot', 'slot index t'),
    ('sim_time', 'simulation time slot * T, s'),
    ('bits_local', 'bits computed locally by the devices this slot'),
    ('bits_offloaded', 'bits offloaded to the UAVs this slot'),
    ('bits', 'computation bits sum_m L_m this slot'),
    ('energy_devices', 'energy consumed by the devices this slot, J'),
    ('energy_uavs', 'energy consumed by the UAVs this slot, J'),
    ('energy', 'total energy consumed this slot, J'),
    ('efficiency', 'computation efficiency eta_t, bit/J'),
    ('harvested_devices', 'energy harvested by the devices this slot, J'),
    ('harvested_uavs', 'energy harvested by the UAVs this slot, J'),
    ('wasted_devices', 'harvested energy that did not fit the device batteries this slot, J'),
    ('uav_violations', 'UAVs asked to serve that could not pay for it: forced to charge, (10c) violated (count)'),
    ('device_shortfalls', 'devices that ran a phase at a reduced fraction this slot, short of '
                          'energy by more than physics.SHORTFALL_TOLERANCE_J = 1e-9 J (count)'),
    ('n_starved', 'devices no tau could satisfy this slot (count)'),
    ('infeasible', '1 if the devices had no common feasible tau this slot, else 0'),
    ('tau', 'the applied tau, in [0, 1]'),
    ('deadline_misses', 'decision deadlines missed so far (cumulative count)'),
    ('missed', 'decision deadlines missed this slot (count)'),
    ('decision_latency_s', 'wall time from state to final decision, s'),
    ('rounds', 'alternation rounds used this slot (count)'),
    ('wasted_uavs', 'harvested energy that did not fit the UAV batteries this slot, J'),
    ('uav_unpaid', 'flight energy a charging UAV could not pay even with its harvest, J'),
    ('n_type1_devices', 'devices with alpha = 1 this slot (count)'),
    ('n_type2_devices', 'devices with alpha = 0 this slot (count)'),
    ('n_type1_uavs', 'UAVs serving this slot, after forced charging (count)'),
    ('n_type2_uavs', 'UAVs charging this slot (count)'),
    ('audit_error', 'relative error of the slot energy books (should be < 1e-9)'),
    # appended (indices above unchanged): rounding kept apart from real shortfalls
    ('device_shortfalls_rounding', 'devices short of energy in a phase by at most 1e-9 J only, '
                                   'rounding of the scheduler\'s energy bound, not an empty '
                                   'battery (count)'),
)
METRICS_LABELS: tuple[str, ...] = tuple(label for label, _ in METRICS_FIELDS)
METRICS_INDEX: dict[str, int] = {label: i for i, label in enumerate(METRICS_LABELS)}
#: Metrics that count things: non-negative integers.
METRICS_COUNTS: frozenset[str] = frozenset(
    ('slot', 'uav_violations', 'device_shortfalls', 'device_shortfalls_rounding', 'n_starved', 'infeasible',
     'deadline_misses', 'missed', 'rounds', 'n_type1_devices', 'n_type2_devices',
     'n_type1_uavs', 'n_type2_uavs'))
