"""rosbag2-compatible MCAP bags: writing, reading, metadata, reindexing (no rclpy).

See ``../shared/DESIGN.md`` section 6 for the contract.
"""

from crane_ros.bag.metadata import BagFormatError, QosSpec
from crane_ros.bag.reader import (
    bag_info,
    BagData,
    BagInfo,
    load_bag,
    RawMessage,
    read_messages,
    read_raw,
    TopicData,
)
from crane_ros.bag.writer import BagExistsError, BagWriter

__all__ = [
    'BagData',
    'BagExistsError',
    'BagFormatError',
    'BagInfo',
    'BagWriter',
    'QosSpec',
    'RawMessage',
    'TopicData',
    'bag_info',
    'load_bag',
    'read_messages',
    'read_raw',
]
