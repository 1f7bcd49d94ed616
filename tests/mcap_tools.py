"""MCAP files as the ecosystem's tools write them, made with Foxglove's libraries, not csc's.

* `mcap_convert(bag, out)` does to a ROS1 bag what Foxglove's `mcap convert` CLI does
  (its go/ros/bag2mcap.go): the bag's records walked in file order; one `ros1msg` schema
  per topic and md5sum, named with the bag's type name (`nav_msgs/Odometry`) and holding
  the connection's own message definition; one `ros1` channel per connection, its
  metadata the connection header less `type` and `message_definition`; each message's
  bytes as they are, log and publish time the bag's time; profile `ros1`, lz4 chunks.
  Written with Foxglove's `mcap` library; the bag is parsed here, not by rosbags.
* `write_foxglove_ros2(path, records)` writes records as a bare ROS2 MCAP with
  `mcap-ros2-support` (its own CDR encoder), schemas named short (`nav_msgs/Odometry`)
  as Foxglove's tools name them, zstd chunks.
* `write_foxglove_ros1(path, records)` writes them as a ROS1-profile MCAP with
  `mcap-ros1-support`, the messages serialised by its own genpy classes.

The message definitions embedded are rosbags' text of the ROS1 Noetic / ROS2 types (a
definition is only text; the bytes are Foxglove's libraries').
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
from mcap.writer import CompressionType, Writer
from mcap_ros1._vendor.genpy import dynamic
from mcap_ros1._vendor.genpy.rostime import Time
from mcap_ros1.writer import Writer as Ros1Writer
from mcap_ros2.writer import Writer as Ros2Writer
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

BAG_MAGIC = b"#ROSBAG V2.0\n"
OP_MESSAGE, OP_CHUNK, OP_CONNECTION = 0x02, 0x05, 0x07


# -- `mcap convert` ----------------------------------------------------------------------------
def _fields(header: bytes) -> dict[str, bytes]:
    """A ROS1 record header: u32-length-prefixed `key=value` fields."""
    out: dict[str, bytes] = {}
    pos = 0
    while pos < len(header):
        (n,) = struct.unpack_from("<I", header, pos)
        key, _, value = header[pos + 4 : pos + 4 + n].partition(b"=")
        out[key.decode()] = value
        pos += 4 + n
    return out


def bag_records(data: bytes, pos: int = len(BAG_MAGIC)) -> Iterator[tuple[dict[str, bytes], bytes]]:
    """(header, data) of every record of a ROS1 bag in file order, chunks opened."""
    while pos < len(data):
        (hlen,) = struct.unpack_from("<I", data, pos)
        header = _fields(data[pos + 4 : pos + 4 + hlen])
        pos += 4 + hlen
        (dlen,) = struct.unpack_from("<I", data, pos)
        body = data[pos + 4 : pos + 4 + dlen]
        pos += 4 + dlen
        if header["op"][0] == OP_CHUNK:
            compression = header["compression"].decode()
            assert compression in ("none", "lz4"), compression
            yield from bag_records(body if compression == "none" else lz4.frame.decompress(body), 0)
        else:
            yield header, body


def mcap_convert(
    bag: Path,
    out: Path,
    *,
    compression: CompressionType = CompressionType.LZ4,
    chunk_size: int = 1 << 20,
    chunked: bool = True,
    order: Any = None,
) -> Path:
    """The ROS1-profile MCAP `mcap convert bag out` writes (see the module doc).

    `order`, if given, reorders the messages (a function of the list of them), to write a
    file whose messages are not in log-time order; `chunked=False` is `--chunked=false`.
    """
    data = bag.read_bytes()
    assert data.startswith(BAG_MAGIC)
    messages: list[tuple[int, int, bytes]] = []  # connection, time ns, data
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("wb") as f:
        writer = Writer(f, chunk_size=chunk_size, compression=compression, use_chunking=chunked)
        writer.start(profile="ros1", library="csc tests (mcap convert)")
        schemas: dict[tuple[bytes, bytes], int] = {}
        channels: dict[int, int] = {}
        for header, body in bag_records(data):
            op = header["op"][0]
            if op == OP_CONNECTION:
                (conn,) = struct.unpack("<I", header["conn"])
                if conn in channels:  # connections are repeated in the bag's index
                    continue
                info = _fields(body)
                typ, msgdef = info.pop("type"), info.pop("message_definition")
                key = (header["topic"], info["md5sum"])
                if key not in schemas:
                    schemas[key] = writer.register_schema(typ.decode(), "ros1msg", msgdef)
                channels[conn] = writer.register_channel(
                    header["topic"].decode(),
                    "ros1",
                    schemas[key],
                    {k: v.decode() for k, v in info.items()},
                )
            elif op == OP_MESSAGE:
                (conn,) = struct.unpack("<I", header["conn"])
                sec, nsec = struct.unpack("<II", header["time"])
                messages.append((conn, sec * 1_000_000_000 + nsec, body))
        for seq, (conn, t_ns, body) in enumerate(order(messages) if order else messages):
            writer.add_message(channels[conn], t_ns, body, t_ns, sequence=seq)
        writer.finish()
    return out


# -- Foxglove's ROS2 writer, short type names ---------------------------------------------------
@dataclass(frozen=True)
class FrameInfo:
    """gmsl_frame_msg/FrameInfo of the USyd layout: frame `frame_counter` of the video."""

    topic: str
    t_s: float
    stamp_s: float
    frame_id: str
    camera_timestamp_us: int
    frame_counter: int
    global_counter: int


FRAME_INFO_ROS2 = """\
std_msgs/Header header
builtin_interfaces/Time ros_timestamp
uint64 camera_timestamp
uint32 frame_counter
uint32 global_counter
"""
FRAME_INFO_ROS1 = FRAME_INFO_ROS2.replace("builtin_interfaces/Time", "time")
TF_MESSAGE = "geometry_msgs/TransformStamped[] transforms\n"
_POINTFIELD = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}


def _ros2_msgdef(short: str) -> str:
    """The ROS2 .msg text of `pkg/Type` with its dependencies, as Foxglove's tools embed it."""
    store = get_typestore(Stores.LATEST)
    store.register(get_types_from_msg(FRAME_INFO_ROS2, "gmsl_frame_msg/msg/FrameInfo"))
    pkg, name = short.split("/")
    text, _ = store.generate_msgdef(f"{pkg}/msg/{name}", ros_version=2)
    return text


def _time(t_s: float) -> dict[str, int]:
    ns = round(t_s * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _header(stamp_s: float, frame_id: str) -> dict[str, Any]:
    return {"stamp": _time(stamp_s), "frame_id": frame_id}


def _vec3(v: Any) -> dict[str, float]:
    x, y, z = (float(a) for a in v)
    return {"x": x, "y": y, "z": z}


def _quat(q: Any) -> dict[str, float]:
    x, y, z, w = (float(a) for a in q)
    return {"x": x, "y": y, "z": z, "w": w}


def _floats(a: Any) -> list[float]:
    return [float(x) for x in np.asarray(a, dtype=np.float64).reshape(-1)]


def _tf(tf: TransformRecord) -> dict[str, Any]:
    return {
        "header": _header(tf.stamp_s, tf.parent),
        "child_frame_id": tf.child,
        "transform": {"translation": _vec3(tf.translation_m), "rotation": _quat(tf.rotation_xyzw)},
    }


def _cloud(r: PointCloudRecord) -> dict[str, Any]:
    pts = r.points
    fields = []
    for name in pts.dtype.names or ():
        sub, offset = pts.dtype.fields[name][:2]  # type: ignore[index]
        fields.append(
            {"name": name, "offset": offset, "datatype": _POINTFIELD[sub.str[1:]], "count": 1}
        )
    return {
        "header": _header(r.stamp_s, r.frame_id),
        "height": 1,
        "width": len(pts),
        "fields": fields,
        "is_bigendian": False,
        "point_step": pts.dtype.itemsize,
        "row_step": pts.dtype.itemsize * len(pts),
        "data": np.ascontiguousarray(pts).tobytes(),
        "is_dense": True,
    }


def ros2_message(record: Record | FrameInfo) -> tuple[str, dict[str, Any]]:
    """(short type name, message as a dict) of a record, for mcap-ros2-support's encoder."""
    if isinstance(record, OdometryRecord):
        twist = {"linear": _vec3(record.linear_mps), "angular": _vec3(record.angular_radps)}
        header = _header(record.stamp_s, record.frame_id)
        if np.isnan(record.position_m).all():
            return "geometry_msgs/TwistStamped", {"header": header, "twist": twist}
        pose = {"position": _vec3(record.position_m), "orientation": _quat(record.orientation_xyzw)}
        return "nav_msgs/Odometry", {
            "header": header,
            "child_frame_id": record.child_frame_id,
            "pose": {"pose": pose, "covariance": [0.0] * 36},
            "twist": {"twist": twist, "covariance": [0.0] * 36},
        }
    if isinstance(record, GpsRecord):
        return "sensor_msgs/NavSatFix", {
            "header": _header(record.stamp_s, record.frame_id),
            "status": {"status": record.status, "service": 1},
            "latitude": record.lat_deg,
            "longitude": record.lon_deg,
            "altitude": record.alt_m,
            "position_covariance": _floats(record.position_covariance),
            "position_covariance_type": 2,
        }
    if isinstance(record, CameraInfoRecord):
        return "sensor_msgs/CameraInfo", {
            "header": _header(record.stamp_s, record.frame_id),
            "height": record.height,
            "width": record.width,
            "distortion_model": record.distortion_model,
            "d": _floats(record.d),
            "k": _floats(record.k),
            "r": _floats(record.r),
            "p": _floats(record.p),
            "binning_x": 0,
            "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
        }
    if isinstance(record, ImageRecord):
        payload, header = record.payload, _header(record.stamp_s, record.frame_id)
        if isinstance(payload, CompressedPayload):
            data = np.asarray(payload.data, np.uint8).tobytes()
            return "sensor_msgs/CompressedImage", {
                "header": header,
                "format": payload.format,
                "data": data,
            }
        assert isinstance(payload, RawPayload)
        return "sensor_msgs/Image", {
            "header": header,
            "height": payload.height,
            "width": payload.width,
            "encoding": payload.encoding,
            "is_bigendian": int(payload.big_endian),
            "step": payload.step,
            "data": np.asarray(payload.data, np.uint8).tobytes(),
        }
    if isinstance(record, PointCloudRecord):
        return "sensor_msgs/PointCloud2", _cloud(record)
    if isinstance(record, FrameInfo):
        return "gmsl_frame_msg/FrameInfo", {
            "header": _header(record.stamp_s, record.frame_id),
            "ros_timestamp": _time(record.stamp_s),
            "camera_timestamp": record.camera_timestamp_us,
            "frame_counter": record.frame_counter,
            "global_counter": record.global_counter,
        }
    raise TypeError(f"no ROS2 message for {type(record).__name__}")


def _tf_message(tfs: Sequence[TransformRecord]) -> dict[str, Any]:
    return {"transforms": [_tf(t) for t in tfs]}


def write_foxglove_ros2(
    path: Path,
    records: Iterable[Record | FrameInfo],
    *,
    compression: CompressionType = CompressionType.ZSTD,
) -> Path:
    """A bare ROS2 MCAP of `records` by mcap-ros2-support; the tf_static transforms go into
    one TFMessage at the first one's time, as tests.factory.write_bag writes them."""
    records = list(records)
    tfs: Sequence[TransformRecord] = [r for r in records if isinstance(r, TransformRecord)]
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        writer = Ros2Writer(f, compression=compression)
        schemas: dict[str, Any] = {}

        def write(topic: str, t_s: float, short: str, msg: dict[str, Any]) -> None:
            if short not in schemas:
                schemas[short] = writer.register_msgdef(short, _ros2_msgdef(short))
            t_ns = round(t_s * 1e9)
            writer.write_message(topic, schemas[short], msg, log_time=t_ns, publish_time=t_ns)

        if tfs:
            write(tfs[0].topic, tfs[0].t_s, "tf2_msgs/TFMessage", _tf_message(tfs))
        for record in records:
            if not isinstance(record, TransformRecord):
                write(record.topic, record.t_s, *ros2_message(record))
        writer.finish()
    return path


# -- Foxglove's ROS1 writer ----------------------------------------------------------------------
def _ros1_classes(short: str) -> dict[str, Any]:
    """genpy classes (mcap-ros1-support's vendored genpy) of `pkg/Type` and its fields."""
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(FRAME_INFO_ROS1, "gmsl_frame_msg/msg/FrameInfo"))
    store.register(get_types_from_msg(TF_MESSAGE, "tf2_msgs/msg/TFMessage"))
    pkg, name = short.split("/")
    text, _ = store.generate_msgdef(f"{pkg}/msg/{name}", ros_version=1)
    classes: dict[str, Any] = dynamic.generate_dynamic(short, text)
    return classes


def _genpy(classes: dict[str, Any], typ: str, value: dict[str, Any]) -> Any:
    """A genpy message of `typ` from a ROS2-style dict (ROS1 names: CameraInfo's D, K...)."""
    cls = classes[typ]
    kwargs: dict[str, Any] = {}
    for name, slot in zip(cls.__slots__, cls._slot_types, strict=True):
        given = value.get(name, value.get(name.lower()))
        if given is None:
            continue  # genpy's default (a header's seq: 0)
        base = slot.split("[")[0]
        if base == "time":
            kwargs[name] = Time(given["sec"], given["nanosec"])
        elif base in classes:
            many = "[" in slot
            kwargs[name] = (
                [_genpy(classes, base, v) for v in given] if many else _genpy(classes, base, given)
            )
        else:
            kwargs[name] = given
    return cls(**kwargs)


def write_foxglove_ros1(
    path: Path,
    records: Iterable[Record | FrameInfo],
    *,
    compression: CompressionType = CompressionType.LZ4,
) -> Path:
    """A ROS1-profile MCAP of `records` by mcap-ros1-support (tf_static as one message)."""
    records = list(records)
    tfs: Sequence[TransformRecord] = [r for r in records if isinstance(r, TransformRecord)]
    path.parent.mkdir(parents=True, exist_ok=True)
    classes: dict[str, dict[str, Any]] = {}
    with path.open("wb") as f:
        writer = Ros1Writer(f, compression=compression)

        def write(topic: str, t_s: float, short: str, msg: dict[str, Any]) -> None:
            if short not in classes:
                classes[short] = _ros1_classes(short)
            t_ns = round(t_s * 1e9)
            message = _genpy(classes[short], short, msg)
            writer.write_message(topic, message, log_time=t_ns, publish_time=t_ns)

        if tfs:
            write(tfs[0].topic, tfs[0].t_s, "tf2_msgs/TFMessage", _tf_message(tfs))
        for record in records:
            if not isinstance(record, TransformRecord):
                write(record.topic, record.t_s, *ros2_message(record))
        writer.finish()
    return path


# -- re-chunking -------------------------------------------------------------------------------
def rechunk(path: Path, chunk_size: int = 16 << 10) -> Path:
    """PATH (an MCAP) re-written in place by Foxglove's writer in chunks of CHUNK_SIZE bytes,
    as recorders write them (rosbags' writer makes chunks of 1 MiB): same profile, schemas,
    channels and messages, zstd chunks with their message indexes and a summary."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        messages = [
            (schema, channel, message) for schema, channel, message in reader.iter_messages()
        ]
        summary = reader.get_summary()
    assert summary is not None
    tmp = path.with_name(path.name + ".rechunk")
    with tmp.open("wb") as f:
        writer = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile, library=header.library)
        schemas = {
            sid: writer.register_schema(s.name, s.encoding, s.data)
            for sid, s in sorted(summary.schemas.items())
        }
        channels = {
            cid: writer.register_channel(
                c.topic, c.message_encoding, schemas.get(c.schema_id, 0), c.metadata
            )
            for cid, c in sorted(summary.channels.items())
        }
        for _, channel, message in messages:
            writer.add_message(
                channels[channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        writer.finish()
    tmp.replace(path)
    return path
