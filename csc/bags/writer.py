"""Write bags from records with rosbags' writers, and H.264 videos with PyAV.

Used by `csc synth`, the tests (every reader is round-tripped through this writer) and
`make bench`. One `BagWriter` writes ROS1 `.bag`, ROS2 MCAP or ROS2 sqlite3.
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any, Self

import av
import numpy as np
import numpy.typing as npt
from av.video.stream import VideoStream
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from csc.bags.image import CompressedPayload, RawPayload
from csc.bags.records import (
    CameraInfoRecord,
    GpsRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    Record,
    TransformRecord,
)

STORAGES = ("ros1", "mcap", "sqlite3")

# The USyd car's gmsl_frame_msg/FrameInfo, as its bags define it.
FRAME_INFO_MSGDEF = """\
std_msgs/Header header
time ros_timestamp
uint64 camera_timestamp
uint32 frame_counter
uint32 global_counter
"""
FRAME_INFO_TYPE = "gmsl_frame_msg/msg/FrameInfo"
TF_MESSAGE_MSGDEF = "geometry_msgs/TransformStamped[] transforms\n"
TF_MESSAGE_TYPE = "tf2_msgs/msg/TFMessage"

_NUMPY_TO_POINTFIELD = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}


def bag_path(stem: Path, storage: str) -> Path:
    """The path a bag of `storage` gets: `<stem>.bag`, or a ROS2 folder `<stem>`."""
    return stem.with_suffix(".bag") if storage == "ros1" else stem


class BagWriter:
    """Writes records to a new bag; `path` must not exist."""

    def __init__(
        self, path: Path, *, storage: str = "ros1", lz4: bool = False, chunk_bytes: int = 0
    ) -> None:
        """`chunk_bytes`: a ROS1 bag's chunk size (0: rosbags' default, 1 MiB)."""
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {STORAGES}, not {storage!r}")
        self.path, self.storage = path, storage
        path.parent.mkdir(parents=True, exist_ok=True)
        self.ros1 = storage == "ros1"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.LATEST)
        self.store.register(get_types_from_msg(FRAME_INFO_MSGDEF, FRAME_INFO_TYPE))
        if TF_MESSAGE_TYPE not in self.store.types:  # the Noetic store lacks tf2_msgs
            self.store.register(get_types_from_msg(TF_MESSAGE_MSGDEF, TF_MESSAGE_TYPE))
        self.t = self.store.types
        self._writer: Any
        if self.ros1:
            self._writer = Writer1(path)
            if lz4:
                self._writer.set_compression(Writer1.CompressionFormat.LZ4)
            if chunk_bytes:
                self._writer.chunk_threshold = chunk_bytes
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer2(path, version=9, storage_plugin=plugin)
        self._serialize = self.store.serialize_ros1 if self.ros1 else self.store.serialize_cdr
        self._conns: dict[str, Any] = {}
        self._seq = 0

    def __enter__(self) -> Self:
        self._writer.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self._writer.close()

    # -- building blocks ----------------------------------------------------------------
    def _time(self, t_s: float) -> Any:
        ns = round(t_s * 1e9)
        return self.t["builtin_interfaces/msg/Time"](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
        )

    def _header(self, stamp_s: float, frame_id: str) -> Any:
        header = self.t["std_msgs/msg/Header"]
        if self.ros1:
            self._seq += 1
            return header(seq=self._seq, stamp=self._time(stamp_s), frame_id=frame_id)
        return header(stamp=self._time(stamp_s), frame_id=frame_id)

    def _vec3(self, v: npt.ArrayLike) -> Any:
        x, y, z = (float(a) for a in np.asarray(v))
        return self.t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def _quat(self, q: npt.ArrayLike) -> Any:
        x, y, z, w = (float(a) for a in np.asarray(q))
        return self.t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)

    def write_msg(self, topic: str, msgtype: str, t_s: float, msg: Any) -> None:
        """Serialise and write one message at bag time `t_s`."""
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.store)
            self._conns[topic] = conn
        self._writer.write(conn, round(t_s * 1e9), self._serialize(msg, msgtype))

    # -- records -----------------------------------------------------------------------
    def write(self, record: Record) -> None:
        """Write a record as the message type it was read from."""
        if isinstance(record, OdometryRecord):
            self._odometry(record)
        elif isinstance(record, GpsRecord):
            self._gps(record)
        elif isinstance(record, TransformRecord):
            self.write_tf_static(record.topic, [record], t_s=record.t_s)
        elif isinstance(record, CameraInfoRecord):
            self._camera_info(record)
        elif isinstance(record, ImageRecord):
            self._image(record)
        elif isinstance(record, PointCloudRecord):
            self._pointcloud(record)
        else:  # pragma: no cover - exhaustive over Record
            raise TypeError(f"cannot write {type(record).__name__}")

    def _odometry(self, r: OdometryRecord) -> None:
        twist = self.t["geometry_msgs/msg/Twist"](
            linear=self._vec3(r.linear_mps), angular=self._vec3(r.angular_radps)
        )
        if np.isnan(r.position_m).all():
            msg = self.t["geometry_msgs/msg/TwistStamped"](
                header=self._header(r.stamp_s, r.frame_id), twist=twist
            )
            self.write_msg(r.topic, "geometry_msgs/msg/TwistStamped", r.t_s, msg)
            return
        x, y, z = (float(a) for a in r.position_m)
        pose = self.t["geometry_msgs/msg/Pose"](
            position=self.t["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=self._quat(r.orientation_xyzw),
        )
        msg = self.t["nav_msgs/msg/Odometry"](
            header=self._header(r.stamp_s, r.frame_id),
            child_frame_id=r.child_frame_id,
            pose=self.t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=self.t["geometry_msgs/msg/TwistWithCovariance"](
                twist=twist, covariance=np.zeros(36)
            ),
        )
        self.write_msg(r.topic, "nav_msgs/msg/Odometry", r.t_s, msg)

    def _gps(self, r: GpsRecord) -> None:
        msg = self.t["sensor_msgs/msg/NavSatFix"](
            header=self._header(r.stamp_s, r.frame_id),
            status=self.t["sensor_msgs/msg/NavSatStatus"](status=r.status, service=1),
            latitude=r.lat_deg,
            longitude=r.lon_deg,
            altitude=r.alt_m,
            position_covariance=np.asarray(r.position_covariance, dtype=np.float64),
            position_covariance_type=2,
        )
        self.write_msg(r.topic, "sensor_msgs/msg/NavSatFix", r.t_s, msg)

    def write_tf_static(
        self, topic: str, transforms: Sequence[TransformRecord], *, t_s: float
    ) -> None:
        """One tf2_msgs/TFMessage holding all `transforms`."""
        msg = self.t["tf2_msgs/msg/TFMessage"](
            transforms=[
                self.t["geometry_msgs/msg/TransformStamped"](
                    header=self._header(tf.stamp_s, tf.parent),
                    child_frame_id=tf.child,
                    transform=self.t["geometry_msgs/msg/Transform"](
                        translation=self._vec3(tf.translation_m),
                        rotation=self._quat(tf.rotation_xyzw),
                    ),
                )
                for tf in transforms
            ]
        )
        self.write_msg(topic, "tf2_msgs/msg/TFMessage", t_s, msg)

    def _camera_info(self, r: CameraInfoRecord) -> None:
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        arrays = [np.asarray(a, dtype=np.float64).reshape(-1) for a in (r.d, r.k, r.r, r.p)]
        roi = self.t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        msg = self.t["sensor_msgs/msg/CameraInfo"](
            header=self._header(r.stamp_s, r.frame_id),
            height=r.height,
            width=r.width,
            distortion_model=r.distortion_model,
            binning_x=0,
            binning_y=0,
            roi=roi,
            **dict(zip(names, arrays, strict=True)),
        )
        self.write_msg(r.topic, "sensor_msgs/msg/CameraInfo", r.t_s, msg)

    def _image(self, r: ImageRecord) -> None:
        payload = r.payload
        if isinstance(payload, CompressedPayload):
            msg = self.t["sensor_msgs/msg/CompressedImage"](
                header=self._header(r.stamp_s, r.frame_id),
                format=payload.format,
                data=np.asarray(payload.data, dtype=np.uint8),
            )
            self.write_msg(r.topic, "sensor_msgs/msg/CompressedImage", r.t_s, msg)
        elif isinstance(payload, RawPayload):
            msg = self.t["sensor_msgs/msg/Image"](
                header=self._header(r.stamp_s, r.frame_id),
                height=payload.height,
                width=payload.width,
                encoding=payload.encoding,
                is_bigendian=int(payload.big_endian),
                step=payload.step,
                data=np.asarray(payload.data, dtype=np.uint8),
            )
            self.write_msg(r.topic, "sensor_msgs/msg/Image", r.t_s, msg)
        else:
            raise TypeError("only compressed and raw images can be written to a bag")

    def _pointcloud(self, r: PointCloudRecord) -> None:
        pts = r.points
        fields = []
        for name in pts.dtype.names or ():
            sub, offset = pts.dtype.fields[name][:2]  # type: ignore[index]
            base, shape = (sub.base, sub.shape) if sub.shape else (sub, ())
            fields.append(
                self.t["sensor_msgs/msg/PointField"](
                    name=name,
                    offset=offset,
                    datatype=_NUMPY_TO_POINTFIELD[base.str[1:]],
                    count=int(np.prod(shape)) if shape else 1,
                )
            )
        data = np.ascontiguousarray(pts).view(np.uint8).reshape(-1)
        msg = self.t["sensor_msgs/msg/PointCloud2"](
            header=self._header(r.stamp_s, r.frame_id),
            height=1,
            width=len(pts),
            fields=fields,
            is_bigendian=pts.dtype.fields[pts.dtype.names[0]][0].byteorder == ">"  # type: ignore[index]
            if pts.dtype.names
            else False,
            point_step=pts.dtype.itemsize,
            row_step=pts.dtype.itemsize * len(pts),
            data=data,
            is_dense=True,
        )
        self.write_msg(r.topic, "sensor_msgs/msg/PointCloud2", r.t_s, msg)

    def write_imu(
        self,
        topic: str,
        *,
        t_s: float,
        stamp_s: float,
        frame_id: str,
        orientation_xyzw: npt.ArrayLike,
        angular_radps: npt.ArrayLike,
        linear_mps2: npt.ArrayLike,
    ) -> None:
        """sensor_msgs/Imu (as the USyd car's `/vn100/imu`), covariances zero."""
        msg = self.t["sensor_msgs/msg/Imu"](
            header=self._header(stamp_s, frame_id),
            orientation=self._quat(orientation_xyzw),
            orientation_covariance=np.zeros(9),
            angular_velocity=self._vec3(angular_radps),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=self._vec3(linear_mps2),
            linear_acceleration_covariance=np.zeros(9),
        )
        self.write_msg(topic, "sensor_msgs/msg/Imu", t_s, msg)

    def write_frame_info(
        self,
        topic: str,
        *,
        t_s: float,
        stamp_s: float,
        frame_id: str,
        camera_timestamp_us: int,
        frame_counter: int,
        global_counter: int,
    ) -> None:
        """gmsl_frame_msg/FrameInfo: frame `frame_counter` of the camera's video."""
        msg = self.t[FRAME_INFO_TYPE](
            header=self._header(stamp_s, frame_id),
            ros_timestamp=self._time(stamp_s),
            camera_timestamp=camera_timestamp_us,
            frame_counter=frame_counter,
            global_counter=global_counter,
        )
        self.write_msg(topic, FRAME_INFO_TYPE, t_s, msg)


class H264Writer:
    """Encodes BGR frames into a raw H.264 stream, as the USyd car's cameras record."""

    def __init__(
        self,
        path: Path,
        *,
        width: int,
        height: int,
        fps: float = 30.0,
        preset: str = "ultrafast",
        bit_rate: int = 0,
        gop: int | None = None,
        bframes: int = 0,
    ) -> None:
        """PRESET: libx264's; BIT_RATE (bit/s): a target rate (0: libx264's constant quality);
        GOP: an IDR exactly every GOP frames (no scene-cut IDRs; None: libx264's choice);
        BFRAMES: that many B-frames between P frames (decoding order is then not display
        order; 0, the cars' cameras' zero-latency stream: none)."""
        self.path = path
        self._container = av.open(str(path), mode="w", format="h264")
        codec = "libx264" if "libx264" in av.codecs_available else "h264"
        stream = self._container.add_stream(codec, rate=Fraction(fps).limit_denominator(1000))
        assert isinstance(stream, VideoStream)
        self._stream = stream
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = "yuv420p"
        if codec == "libx264":
            options: dict[str, object] = {"preset": preset, "tune": "zerolatency"}
            if bframes:  # zerolatency means no B-frames
                options = {"preset": preset, "x264-params": f"bframes={bframes}:b-adapt=0"}
            if gop:
                options["sc_threshold"] = "0"
            self._stream.options = options
        if gop:
            self._stream.gop_size = gop
        if bit_rate:
            self._stream.bit_rate = bit_rate
        self.frames = 0

    def write(self, bgr: npt.NDArray[np.uint8]) -> None:
        """Encode one BGR uint8 frame (height × width × 3, the size given); it is frame `frames`."""
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(bgr), format="bgr24")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and close the file."""
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
