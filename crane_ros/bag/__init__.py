"""rosbag2-compatible MCAP bags: writing, reading, metadata, reindexing (no rclpy).

See ``../shared/DESIGN.md`` section 6 for the contract.
"""

from crane_ros.bag.metadata import BagFormatError, QosSpec
from crane_ros.bag.reader import (
    BagData, bag_info, BagInfo, load_bag, RawMessage, read_messages, read_raw, TopicData)
from crane_ros.bag.writer import BagExistsError, BagWriter

__all__ = [
    'BagFormatError', 'QosSpec', 'BagWriter', 'BagExistsError', 'BagData', 'BagInfo',
    'TopicData', 'RawMessage', 'bag_info', 'load_bag', 'read_raw', 'read_messages',
]
