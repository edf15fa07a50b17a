"""Node health on /diagnostics and the run on /wpmec/run: the two diagnostic_msgs codecs.

``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``, the ROS convention that rqt's robot
monitor and Foxglove show): every wpmec node publishes one ``DiagnosticStatus`` about itself
once a second, when a run ends and at exit. ``name`` is the node's name, ``hardware_id``
``'wpmec'``, ``message`` ``running`` / ``run ended`` / ``exited``, ``level`` OK, or WARN when
it dropped a message or missed a deadline. ``values`` (``KeyValue``, every value a decimal
string) hold its counters, one key each:

* ``published:<topic>``: messages it sent on the topic;
* ``dropped:<topic>:<reason>``: messages it did not act on, by topic and reason (a reason may
  itself contain ':', as in ``header.frame_id:frame``; the topic never does);
* ``deadline_misses``, ``fallbacks``, ``restarts``, ``latency_s.mean``, ``latency_s.max``,
  ``latency_s.count`` and node-specific ones (``recorded``, ``relayed:<topic>`` ...);
* ``run_id``: the run it follows (when it follows one), ``ended_run``: the run whose end it
  has handled (the simulator waits for this before it writes the summary and exits),
  ``matched_run``: the run for which its start-up matches were complete (decision nodes). These
  three are run ids and come back as strings (``ID_KEYS``), whatever digits they hold.

``/wpmec/run`` (``diagnostic_msgs/msg/DiagnosticStatus``, transient_local, keep_last(1)): the
simulator's world. ``name`` ``'wpmec run'``, ``hardware_id`` the run id (16 hex digits),
``message`` ``running`` or ``ended``; ``values`` ``run_id``, ``state``, ``seed``, ``slots`` (the
run's length, 0 = unlimited), ``resumed`` (1 when the simulator continued a checkpoint) and,
once ended, ``last_slot``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Mapping

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ['RunInfo', 'run_to_msg', 'run_from_msg', 'health_to_status', 'health_from_status',
           'health_array', 'LatencyStat', 'HARDWARE_ID', 'RUN_NAME']

HARDWARE_ID = 'wpmec'
RUN_NAME = 'wpmec run'
RUNNING, ENDED = 'running', 'ended'


@dataclass(frozen=True)
class RunInfo:
    """One world of the simulator: its id and whether it is still running."""
    run_id: str                 # 16 hex digits
    state: str = RUNNING        # 'running' | 'ended'
    seed: int = 0
    slots: int = 0
    resumed: bool = False
    last_slot: int = -1

    @property
    def ended(self) -> bool:
        return self.state == ENDED


def run_to_msg(run: RunInfo) -> DiagnosticStatus:
    values = {'run_id': run.run_id, 'state': run.state, 'seed': run.seed, 'slots': run.slots,
              'resumed': int(run.resumed)}
    if run.ended:
        values['last_slot'] = run.last_slot
    return DiagnosticStatus(level=DiagnosticStatus.OK, name=RUN_NAME, message=run.state,
                            hardware_id=run.run_id,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def run_from_msg(msg: DiagnosticStatus) -> RunInfo | None:
    """The run a /wpmec/run message announces; None when it is not one (another sender's)."""
    if msg.name != RUN_NAME:
        return None
    v = {kv.key: kv.value for kv in msg.values}
    try:
        return RunInfo(run_id=v['run_id'], state=v.get('state', RUNNING),
                       seed=int(v.get('seed', 0)), slots=int(v.get('slots', 0)),
                       resumed=v.get('resumed') == '1', last_slot=int(v.get('last_slot', -1)))
    except (KeyError, ValueError):
        return None


def _flat(counters: Mapping[str, Any]) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for key, value in counters.items():
        if key in ('published', 'relayed') and isinstance(value, Mapping):
            out += [(f'{key}:{t}', str(n)) for t, n in value.items()]
        elif key == 'dropped' and isinstance(value, Mapping):
            out += [(f'dropped:{t}:{r}', str(n)) for t, reasons in value.items()
                    for r, n in reasons.items()]
        elif isinstance(value, Mapping):
            out += [(f'{key}.{k}', _num(v)) for k, v in value.items()]
        else:
            out.append((key, _num(value)))
    return out


def _num(v: Any) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return repr(v)
    return str(v)


def health_to_status(node: str, counters: Mapping[str, Any], message: str) -> DiagnosticStatus:
    """A node's counters (``{'published': {topic: n}, 'dropped': {topic: {reason: n}},
    'deadline_misses': n, 'latency_s': {'mean': s, ...}, ...}``) as its DiagnosticStatus."""
    values = [KeyValue(key=k, value=v) for k, v in _flat(counters)]
    dropped = any(n for reasons in counters.get('dropped', {}).values() for n in reasons.values())
    warn = dropped or bool(counters.get('deadline_misses'))
    return DiagnosticStatus(level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
                            name=node, message=message, hardware_id=HARDWARE_ID, values=values)


#: keys whose values are run ids: kept as text (an id of decimal digits, or digits around one
#: 'e', would otherwise come back as a number)
ID_KEYS = frozenset({'run_id', 'ended_run', 'matched_run'})


def _parse(text: str) -> Any:
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def health_from_status(status: DiagnosticStatus) -> dict[str, Any]:
    """The counters of a node's status (the inverse of ``health_to_status``), with
    ``message``."""
    out: dict[str, Any] = {'message': status.message, 'published': {}, 'dropped': {}}
    for kv in status.values:
        key = kv.key
        value = kv.value if key in ID_KEYS else _parse(kv.value)
        head, sep, rest = key.partition(':')
        if sep and head in ('published', 'relayed'):
            out.setdefault(head, {})[rest] = value
        elif sep and head == 'dropped':
            topic, _, reason = rest.partition(':')
            out.setdefault('dropped', {}).setdefault(topic, {})[reason] = value
        elif '.' in key and not sep:
            group, _, sub = key.partition('.')
            out.setdefault(group, {})[sub] = value
        else:
            out[key] = value
    return out


def health_array(status: DiagnosticStatus, stamp: Time | None = None) -> DiagnosticArray:
    msg = DiagnosticArray(status=[status])
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


class LatencyStat:
    """Count, mean and maximum of a node's handling times (seconds)."""

    def __init__(self):
        self.count, self.total, self.max = 0, 0.0, 0.0

    def add(self, seconds: float) -> None:
        self.count += 1
        self.total += seconds
        self.max = max(self.max, seconds)

    def time(self):
        """``with stat.time(): ...`` adds the block's wall time."""
        return _Timed(self)

    def as_dict(self) -> dict[str, float]:
        return {'count': self.count, 'mean': self.total / self.count if self.count else 0.0,
                'max': self.max}


class _Timed:
    def __init__(self, stat: LatencyStat):
        self.stat = stat

    def __enter__(self):
        self.t0 = time.perf_counter()

    def __exit__(self, *exc):
        self.stat.add(time.perf_counter() - self.t0)
