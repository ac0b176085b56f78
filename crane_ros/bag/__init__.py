"""rosbag2-compatible MCAP bags: writing, reading, metadata, reindexing (no rclpy).

See ``docs/contract.md`` section 15 for the contract. For your own analysis scripts:
:func:`load_bag` gives a run as arrays joined on the state stamps
(:class:`~crane_ros.bag.dataset.RunArrays`, pandas frames optional); the per-topic form is
:func:`read_bag` (:class:`~crane_ros.bag.arrays.BagData`). It imports only
:mod:`crane_ros.contract`, :mod:`crane_ros.parameters` and :mod:`crane_ros.plant`.
"""

from crane_ros.bag.arrays import BagData, TopicData
from crane_ros.bag.dataset import load_bag, RunArrays
from crane_ros.bag.metadata import BagFormatError, QosSpec
from crane_ros.bag.reader import bag_info, BagInfo, RawMessage, read_bag, read_messages, read_raw
from crane_ros.bag.writer import BagExistsError, BagWriter

__all__ = [
    'BagData',
    'BagExistsError',
    'BagFormatError',
    'BagInfo',
    'BagWriter',
    'QosSpec',
    'RawMessage',
    'RunArrays',
    'TopicData',
    'bag_info',
    'load_bag',
    'read_bag',
    'read_messages',
    'read_raw',
]
