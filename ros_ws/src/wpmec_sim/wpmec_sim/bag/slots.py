"""The slots a recorded wpmec run covers, counted from whichever slot-stamped topics it holds.

A full run's bag has /wpmec/metrics (each message carries its slot index); a what-if bag holds
only the decisions, a states-only recording only /wpmec/state: those carry the slot in
``header.stamp = slot * T``. Counting from the metrics alone said "slots 0" for the last two.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from .reader import Bag

__all__ = ['RecordedSlots', 'recorded_slots', 'slot_stamped_topics']


def slot_stamped_topics() -> dict[str, str]:
    """topic -> type of the contract topics whose every message belongs to one slot."""
    from wpmec_msgs_py import topics as T
    return {name: T.topic(name).type_name
            for name in (T.METRICS, T.STATE, T.DEVICE_DECISION, T.UAV_DECISION)}


def _stamp_slot(data: bytes, period_ns: int) -> int | None:
    """The slot of a PointCloud2 from its header.stamp (CDR: after the 4-byte encapsulation
    header, honouring its endianness flag): round(stamp / T)."""
    if len(data) < 12:
        return None
    sec, nsec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    ns = sec * 1_000_000_000 + nsec
    if ns < 0:
        return None
    return (2 * ns + period_ns) // (2 * period_ns)


def _metrics_slot(data: bytes) -> int | None:
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    from wpmec_msgs_py.schema import METRICS_INDEX
    values = deserialize_message(data, Float64MultiArray).data
    i = METRICS_INDEX['slot']
    return int(values[i]) if len(values) > i else None


@dataclass(frozen=True)
class RecordedSlots:
    """The distinct slots seen on each slot-stamped topic of a bag."""

    by_topic: dict[str, tuple[int, ...]]    # topic -> sorted distinct slots; present topics only
    unreadable: int = 0                     # messages whose slot could not be read

    @property
    def slots(self) -> list[int]:
        return sorted(set().union(*self.by_topic.values())) if self.by_topic else []

    @property
    def count(self) -> int:
        return len(self.slots)

    def info(self) -> dict:
        """The ``slots``/``first_slot``/``last_slot`` entries of ``wpmec bag info``, with the
        topics they were counted from."""
        s = self.slots
        return {'slots': len(s), 'first_slot': s[0] if s else None,
                'last_slot': s[-1] if s else None,
                'slot_topics': {t: len(v) for t, v in self.by_topic.items()}}


def recorded_slots(bag: Bag, T: float) -> RecordedSlots:
    """Every slot that some slot-stamped topic of ``bag`` has a message for; ``T``: the slot
    length (s) of the run (its scenario's), by which stamps are slot numbers."""
    from wpmec_msgs_py.tables import period_ns
    period = period_ns(T)
    types = {t.name: t.type for t in bag.topics}
    wanted = {name: typ for name, typ in slot_stamped_topics().items()
              if types.get(name) == typ}
    seen: dict[str, set[int]] = {name: set() for name in wanted}
    bad = 0
    if wanted:
        for m in bag.messages(topics=list(wanted)):
            try:
                slot = _metrics_slot(m.data) if m.type_name == 'std_msgs/msg/Float64MultiArray' \
                    else _stamp_slot(m.data, period)
            except Exception:  # noqa: BLE001 - a damaged payload has no slot
                slot = None
            if slot is None:
                bad += 1
            else:
                seen[m.topic].add(slot)
    return RecordedSlots({t: tuple(sorted(v)) for t, v in seen.items() if v}, bad)
