"""ROS-free bag tools: read and write rosbag2 bags, split them into gait
segments and compute the energy report.  Imports no rclpy and no *_msgs."""
from .reader import BagError, BagReader, RawMessage, TopicSummary  # noqa: F401
from .writer import STORAGES, BagWriter, make_qos, recording_qos, subscription_matches  # noqa: F401
