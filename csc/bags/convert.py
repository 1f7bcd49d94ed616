"""Deserialised ROS messages (rosbags objects, ROS1 or ROS2 field names) → records."""

from __future__ import annotations

from typing import Any

import numpy as np

from csc.bags.image import CompressedPayload, RawPayload
from csc.bags.pointcloud import cloud_to_array
from csc.bags.records import (
    CameraInfoRecord,
    GpsRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    TransformRecord,
)

_NAN3 = np.full(3, np.nan)
_NAN4 = np.full(4, np.nan)


def stamp_s(time: Any) -> float:
    """builtin_interfaces/Time (or ROS1 time) → float seconds."""
    return float(time.sec) + float(time.nanosec) * 1e-9


def _vec3(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _quat(q: Any) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def odometry(msg: Any, t_s: float, topic: str) -> OdometryRecord:
    """nav_msgs/Odometry (one array of 13 floats, sliced: this runs at 50 Hz)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    values = np.array(
        [p.x, p.y, p.z, q.x, q.y, q.z, q.w, v.x, v.y, v.z, w.x, w.y, w.z], dtype=np.float64
    )
    return OdometryRecord(
        t_s=t_s,
        stamp_s=stamp_s(msg.header.stamp),
        topic=topic,
        frame_id=msg.header.frame_id,
        child_frame_id=msg.child_frame_id,
        position_m=values[0:3],
        orientation_xyzw=values[3:7],
        linear_mps=values[7:10],
        angular_radps=values[10:13],
    )


def twist_stamped(msg: Any, t_s: float, topic: str) -> OdometryRecord:
    """geometry_msgs/TwistStamped: velocity only, pose NaN."""
    return OdometryRecord(
        t_s=t_s,
        stamp_s=stamp_s(msg.header.stamp),
        topic=topic,
        frame_id=msg.header.frame_id,
        child_frame_id=msg.header.frame_id,
        position_m=_NAN3,
        orientation_xyzw=_NAN4,
        linear_mps=_vec3(msg.twist.linear),
        angular_radps=_vec3(msg.twist.angular),
    )


def nav_sat_fix(msg: Any, t_s: float, topic: str) -> GpsRecord:
    """sensor_msgs/NavSatFix."""
    return GpsRecord(
        t_s=t_s,
        stamp_s=stamp_s(msg.header.stamp),
        topic=topic,
        frame_id=msg.header.frame_id,
        lat_deg=float(msg.latitude),
        lon_deg=float(msg.longitude),
        alt_m=float(msg.altitude),
        status=int(msg.status.status),
        position_covariance=np.asarray(msg.position_covariance, dtype=np.float64),
    )


def tf_message(msg: Any, t_s: float, topic: str) -> list[TransformRecord]:
    """tf2_msgs/TFMessage → one record per transform."""
    return [
        TransformRecord(
            t_s=t_s,
            stamp_s=stamp_s(tf.header.stamp),
            topic=topic,
            parent=tf.header.frame_id.lstrip("/"),
            child=tf.child_frame_id.lstrip("/"),
            translation_m=_vec3(tf.transform.translation),
            rotation_xyzw=_quat(tf.transform.rotation),
        )
        for tf in msg.transforms
    ]


def camera_info(msg: Any, t_s: float, topic: str, camera: str) -> CameraInfoRecord:
    """sensor_msgs/CameraInfo (ROS1 names D, K, R, P; ROS2 names d, k, r, p)."""

    def arr(name: str, shape: tuple[int, ...] | None) -> np.ndarray:
        value = getattr(msg, name, None)
        if value is None:
            value = getattr(msg, name.upper())
        out = np.asarray(value, dtype=np.float64)
        return out.reshape(shape) if shape else out

    return CameraInfoRecord(
        t_s=t_s,
        stamp_s=stamp_s(msg.header.stamp),
        topic=topic,
        camera=camera,
        frame_id=msg.header.frame_id,
        width=int(msg.width),
        height=int(msg.height),
        distortion_model=msg.distortion_model,
        d=arr("d", None),
        k=arr("k", (3, 3)),
        r=arr("r", (3, 3)),
        p=arr("p", (3, 4)),
    )


def compressed_image(
    msg: Any, t_s: float, topic: str, camera: str, frame_index: int
) -> ImageRecord:
    """sensor_msgs/CompressedImage (JPEG/PNG bytes kept, decoded on demand)."""
    return ImageRecord(
        t_s=t_s,
        stamp_s=stamp_s(msg.header.stamp),
        topic=topic,
        camera=camera,
        frame_id=msg.header.frame_id,
        frame_index=frame_index,
        payload=CompressedPayload(format=msg.format, data=np.asarray(msg.data, dtype=np.uint8)),
    )


def raw_image(msg: Any, t_s: float, topic: str, camera: str, frame_index: int) -> ImageRecord:
    """sensor_msgs/Image (buffer kept, converted on demand)."""
    return ImageRecord(
        t_s=t_s,
        stamp_s=stamp_s(msg.header.stamp),
        topic=topic,
        camera=camera,
        frame_id=msg.header.frame_id,
        frame_index=frame_index,
        payload=RawPayload(
            encoding=msg.encoding,
            height=int(msg.height),
            width=int(msg.width),
            step=int(msg.step),
            big_endian=bool(msg.is_bigendian),
            data=np.asarray(msg.data, dtype=np.uint8),
        ),
    )


def point_cloud2(msg: Any, t_s: float, topic: str) -> PointCloudRecord:
    """sensor_msgs/PointCloud2 → structured array over the message buffer."""
    fields = tuple((f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields)
    points = cloud_to_array(
        np.asarray(msg.data, dtype=np.uint8),
        fields=fields,
        width=int(msg.width),
        height=int(msg.height),
        point_step=int(msg.point_step),
        row_step=int(msg.row_step),
        big_endian=bool(msg.is_bigendian),
    )
    return PointCloudRecord(
        t_s=t_s,
        stamp_s=stamp_s(msg.header.stamp),
        topic=topic,
        frame_id=msg.header.frame_id,
        points=points,
    )
