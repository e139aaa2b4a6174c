"""ROS 1 and ROS 2 bags: write a ``ScanLog`` that real ROS tools can replay, and read one back.

Both directions go through ``rosbags`` (pure Python; no ROS installation needed). What a bag holds:

* ``sensor_msgs/msg/LaserScan`` on ``topics.scan``: ``header.stamp`` is the time of the first
  beam, ``ranges`` float32 with 0.0 for an invalid reading (the LDS-01 driver's convention),
  ``angle_min + b * angle_increment`` the direction of beam ``b`` in ``header.frame_id``;
* ``nav_msgs/msg/Odometry`` on ``topics.odom`` (``odom_frame`` -> ``base_frame``);
* the ground-truth pose on ``topics.ground_truth`` as ``nav_msgs/msg/Odometry`` in
  ``world_frame`` (``geometry_msgs/msg/PoseStamped`` is read too);
* ``/tf`` (``odom_frame`` -> ``base_frame`` at odometry rate) and ``/tf_static``
  (``base_frame`` -> laser frame), so gmapping or slam_toolbox can replay the bag as recorded.

Precision of a round trip (``write_bag`` then ``read_bag``): ranges and intensities are float32 in
the message and come back bit for bit; odometry and ground-truth positions are float64 and come
back exactly (up to interpolation at the very last stamp, ~1 ulp); yaw goes through a unit
quaternion and comes back to ~1e-15 rad (we test 1e-12), wrapped to [-pi, pi). Stamps are stored
in integer nanoseconds: epoch-scale stamps (~1e9 s, whose float64 spacing is ~240 ns) come back
bit for bit, small stamps to within 0.5 ns. ``angle_min``, ``angle_increment``, ``range_min``,
``range_max``, ``time_increment`` and ``scan_time`` are float32 fields of LaserScan: beam angles
come back to ~1e-7 rad (float32 rounding accumulated over the scan), the scalars as the shortest
decimal of their float32 value (0.12 stays 0.12).

The code is split by job: ``bag_common`` (names, topics, typestores, stamps, the checked reader),
``rosbag_read`` (``read_bag``), ``rosbag_write`` (``write_bag``, ``OdomStream``) and
``rosbags_compat`` (the only use of ``rosbags`` internals). This module re-exports their public
names, so ``from slam_ann.io.rosbag import read_bag, write_bag, BagTopics`` keeps working.
"""

from __future__ import annotations

from slam_ann.io.bag_common import (
    CUSTOM_DATA_PREFIX,
    FORMATS,
    MCAP_MAGIC,
    NONFINITE,
    NS,
    ODOM_TYPE,
    POSE_COV_TYPE,
    POSE_STAMPED_TYPE,
    POSE_TYPES,
    ROS2_BAG_VERSION,
    ROSBAGS_REQUIREMENT,
    SCAN_TYPE,
    SQLITE_MAGIC,
    STORAGES,
    TF_MSG_DEF,
    TF_MSG_MD5,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TF_TYPE,
    BagMessage,
    BagTopics,
    bag_format,
    bag_topics,
    check_scan_topic,
    iter_messages,
    ns_to_stamp,
    open_reader,
    quaternion_to_yaw,
    rename_storage_files,
    require_rosbags,
    stamp_to_ns,
    topic_listing,
    typestore_for,
    yaw_to_quaternion,
)
from slam_ann.io.rosbag_read import read_bag
from slam_ann.io.rosbag_write import ANGLE_SPACING_TOL, OdomStream, write_bag
from slam_ann.io.rosbags_compat import reader_custom_data

# Old private name, still imported by tests/unit/runtime/test_runtime_bag_rewrite.py.
_custom_data = reader_custom_data

__all__ = [
    "ANGLE_SPACING_TOL",
    "CUSTOM_DATA_PREFIX",
    "FORMATS",
    "MCAP_MAGIC",
    "NONFINITE",
    "NS",
    "ODOM_TYPE",
    "POSE_COV_TYPE",
    "POSE_STAMPED_TYPE",
    "POSE_TYPES",
    "ROS2_BAG_VERSION",
    "ROSBAGS_REQUIREMENT",
    "SCAN_TYPE",
    "SQLITE_MAGIC",
    "STORAGES",
    "TF_MSG_DEF",
    "TF_MSG_MD5",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
    "TF_TYPE",
    "BagMessage",
    "BagTopics",
    "OdomStream",
    "bag_format",
    "bag_topics",
    "check_scan_topic",
    "iter_messages",
    "ns_to_stamp",
    "open_reader",
    "quaternion_to_yaw",
    "read_bag",
    "reader_custom_data",
    "rename_storage_files",
    "require_rosbags",
    "stamp_to_ns",
    "topic_listing",
    "typestore_for",
    "write_bag",
    "yaw_to_quaternion",
]
