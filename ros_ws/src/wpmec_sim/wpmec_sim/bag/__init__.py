"""rosbag2 bags (ROS 2 Jazzy layout, MCAP storage) without ROS nodes or rosbag2_py.

* :class:`BagWriter` writes ``<bag>/metadata.yaml`` + ``<bag>/<bag>_0.mcap`` as ``ros2 bag record``
  (Jazzy, metadata version 9, MCAP storage) does; chunks reach the OS as they complete.
* :func:`open_bag` reads such a bag (or a lone .mcap), checking it; errors are :class:`BagError`.
* :func:`recover_bag` rebuilds a valid bag from a truncated/killed/damaged one.
* :func:`recorded_slots` counts a run's slots from whichever slot-stamped topics it holds;
  :func:`flown_distance_max_m` compares two UAV decisions by where they fly (``bag compare``).
* :func:`message_definition` / :func:`type_hash` give the ``ros2msg`` schema and RIHS01 hash.
"""
from .metadata import (BagError, default_qos_profile, normalize_qos, qos_from_endpoints,
                       serialize_qos_profiles)
from .reader import Bag, BagMessage, TopicInfo, open_bag
from .recover import RecoverReport, recover_bag
from .slots import RecordedSlots, message_slot, recorded_slots
from .compare import flown_distance_max_m, flown_xy
from .schema import MessageDefinition, message_definition, schema_text, type_hash
from .writer import BagWriter

__all__ = ['BagError', 'BagWriter', 'Bag', 'BagMessage', 'TopicInfo', 'open_bag',
           'recover_bag', 'RecoverReport', 'MessageDefinition', 'message_definition',
           'schema_text', 'type_hash', 'default_qos_profile', 'normalize_qos',
           'qos_from_endpoints', 'serialize_qos_profiles', 'RecordedSlots', 'recorded_slots', 'message_slot',
           'flown_xy', 'flown_distance_max_m']
