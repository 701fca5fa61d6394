"""ROS-free bag file layer: rosbag2-compatible MCAP bags (definitions, QoS, metadata, I/O)."""
from microdubins_ros.bag.errors import BagError

__all__ = ["BagError"]
