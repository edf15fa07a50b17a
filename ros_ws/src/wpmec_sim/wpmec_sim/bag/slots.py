"""The slots a recorded wpmec run covers, counted from whichever slot-stamped topics it holds.

A full run's bag has /wpmec/metrics (each message carries its slot index); a what-if bag holds
only the decisions, a states-only recording only /wpmec/state: those carry the slot in
``header.stamp = slot * T``. Counting from the metrics alone said "slots 0" for the last two.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.schema import METRICS_INDEX
from wpmec_msgs_py.tables import nearest_slot

from .reader import Bag

__all__ = ['RecordedSlots', 'recorded_slots', 'slot_stamped_topics', 'message_slot']


def slot_stamped_topics() -> dict[str, str]:
    """topic -> type of the contract topics whose every message belongs to one slot."""
    return {name: T.topic(name).type_name
            for name in (T.METRICS, T.STATE, T.DEVICE_DECISION, T.UAV_DECISION)}


def _cdr_stamp_ns(data: bytes, offset: int) -> int | None:
    """sec (int32) / nanosec (uint32) at ``offset`` of a CDR message (after its 4-byte
    encapsulation header), honouring the endianness flag."""
    if len(data) < offset + 8:
        return None
    sec, nsec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, offset)
    return sec * 1_000_000_000 + nsec


# Where a type keeps the stamp that says which slot a message belongs to (slot * T).
_STAMP_AT = {
    'sensor_msgs/msg/PointCloud2': 4,      # header.stamp
    'nav_msgs/msg/Path': 4,                # header.stamp
    'rosgraph_msgs/msg/Clock': 4,          # clock
    'visualization_msgs/msg/MarkerArray': 8,  # markers[0].header.stamp (after the length)
}


def message_slot(type_name: str, data: bytes, T: float) -> int | None:
    """The slot a recorded wpmec message belongs to, from its stamp (slot * T) or, for the
    metrics, its ``slot`` entry; None when the type carries none or the payload is damaged."""
    try:
        if type_name == 'std_msgs/msg/Float64MultiArray':
            from rclpy.serialization import deserialize_message   # rclpy: only for metrics
            from std_msgs.msg import Float64MultiArray
            values = deserialize_message(data, Float64MultiArray).data
            i = METRICS_INDEX['slot']
            return int(values[i]) if len(values) > i else None
        off = _STAMP_AT.get(type_name)
        if off is None:
            return None
        if off == 8 and struct.unpack_from('<I' if data[1] & 1 else '>I', data, 4)[0] == 0:
            return None  # an empty MarkerArray
        ns = _cdr_stamp_ns(data, off)
    except Exception:  # noqa: BLE001 - a damaged payload has no slot
        return None
    if ns is None or ns < 0:
        return None
    return nearest_slot(ns, T)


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
    types = {t.name: t.type for t in bag.topics}
    wanted = {name: typ for name, typ in slot_stamped_topics().items()
              if types.get(name) == typ}
    seen: dict[str, set[int]] = {name: set() for name in wanted}
    bad = 0
    if wanted:
        for m in bag.messages(topics=list(wanted)):
            slot = message_slot(m.type_name, m.data, T)
            if slot is None:
                bad += 1
            else:
                seen[m.topic].add(slot)
    return RecordedSlots({t: tuple(sorted(v)) for t, v in seen.items() if v}, bad)
