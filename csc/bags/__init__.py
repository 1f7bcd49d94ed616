"""Bag readers: the only package that imports rosbags (and PyAV for the USyd videos).

`find_drives` finds bags under folders; `open_drive` opens one with the adapter of its
layout (ROS1, ROS2 sqlite3, ROS2 MCAP, USyd bag + videos); `Drive.records()` yields
time-stamped numpy records of every configured topic in one pass.
"""

from csc.bags.discover import ADAPTERS, detect_layout, find_drives, open_drive
from csc.bags.drive import CameraSource, Drive, ReadStats, TopicInfo, TopicPlan

__all__ = [
    "ADAPTERS",
    "CameraSource",
    "Drive",
    "ReadStats",
    "TopicInfo",
    "TopicPlan",
    "detect_layout",
    "find_drives",
    "open_drive",
]
