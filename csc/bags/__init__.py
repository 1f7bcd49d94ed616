"""Bag readers: the only package that imports rosbags and mcap (and PyAV for the videos).

`find_drives` finds bags under folders; `open_drive` opens one with the adapter of its
layout (ROS1 `.bag`, ROS1-profile MCAP, ROS2 sqlite3, ROS2 MCAP, USyd bag + videos);
`Drive.records()` yields time-stamped numpy records of every configured topic in one pass.
"""

from csc.bags.discover import ADAPTERS, detect_layout, find_drives, open_drive
from csc.bags.drive import CameraSource, Drive, ReadStats, TopicPlan
from csc.bags.source import TopicInfo, normalise_type

__all__ = [
    "ADAPTERS",
    "CameraSource",
    "Drive",
    "ReadStats",
    "TopicInfo",
    "TopicPlan",
    "detect_layout",
    "find_drives",
    "normalise_type",
    "open_drive",
]
