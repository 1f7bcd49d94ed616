"""A recorded drive read in one pass: the interface every bag adapter implements.

`RosbagDrive` reads ROS1 `.bag`, ROS2 sqlite3 / MCAP bags (rosbags' AnyReader) and
ROS1-profile MCAP (`mcap convert` output, csc.bags.mcap_ros1) through one
`MessageSource`. It resolves the config's topics against the bag (`TopicPlan`), then
yields records of all the planned topics in bag-time order from a single pass over the
file. Message types are compared normalised: `pkg/Type` is `pkg/msg/Type`.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, Self

from csc.bags import convert
from csc.bags.mcap_ros1 import mcap_profile
from csc.bags.records import Record, Role
from csc.bags.recovery import Recovery
from csc.bags.source import MessageSource, TopicInfo
from csc.config import Config, camera_name
from csc.errors import BagError, FrameDecodeError, MessageTypeError, MissingTopicError

log = logging.getLogger(__name__)

ODOMETRY_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped")
GPS_TYPES = ("sensor_msgs/msg/NavSatFix",)
LIDAR_TYPES = ("sensor_msgs/msg/PointCloud2",)
TF_TYPES = ("tf2_msgs/msg/TFMessage",)
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
RAW_IMAGE_TYPE = "sensor_msgs/msg/Image"
FRAME_INFO_TYPE = "gmsl_frame_msg/msg/FrameInfo"

Handler = Callable[[Any, float], Iterable[Record]]


@dataclass(frozen=True)
class CameraSource:
    """Where one camera's frames come from.

    `kind` is `compressed` or `raw` (an image topic), or `video` (the USyd layout: a video
    file beside the bag, indexed by `<ns>/frame_info`).
    """

    camera: str
    namespace: str
    info_topic: str | None
    kind: str
    image_topic: str
    video_path: Path | None = None


@dataclass(frozen=True)
class TopicPlan:
    """The config's topics resolved against one bag; None where the bag lacks a role."""

    odometry: str | None
    gps: str | None
    lidar: str | None
    tf_static: str | None
    cameras: tuple[CameraSource, ...]

    def topics(self) -> list[str]:
        """Every topic the one pass reads."""
        out = [t for t in (self.odometry, self.gps, self.lidar, self.tf_static) if t]
        for cam in self.cameras:
            out += [t for t in (cam.info_topic, cam.image_topic) if t]
        return out


@dataclass
class ReadStats:
    """What one pass read and what it skipped (with the reason), for manifests and summaries."""

    messages: Counter[str] = field(default_factory=Counter)
    skipped: Counter[str] = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)

    def skip(self, topic: str, reason: str, n: int = 1) -> None:
        """Count `n` messages of `topic` skipped for `reason` (one counter per topic and reason)."""
        log.debug("skipped %d on %s: %s", n, topic, reason)
        self.skipped[f"{topic}: {reason}"] += n


class Drive(Protocol):
    """A drive (bag, plus videos for the USyd layout) that yields records in one pass."""

    path: Path
    layout: str
    name: str
    topics: dict[str, TopicInfo]
    plan: TopicPlan
    stats: ReadStats
    start_s: float
    end_s: float

    def records(
        self, *, start_s: float | None = None, end_s: float | None = None
    ) -> Iterator[Record]:
        """Every record of the planned topics in bag-time order, from one pass; with START_S
        / END_S (bag seconds) only those in that span."""
        ...

    def close(self) -> None:
        """Close the bag (and any videos); the drive cannot be read afterwards."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(self, *exc: object) -> None: ...


def drive_name(path: Path) -> str:
    """The drive's name: the bag's stem (`x` of `x.bag.active` too), or the ROS2 folder's name."""
    if path.is_dir():
        return path.name
    return Path(path.name.removesuffix(ACTIVE_SUFFIX)).stem


ACTIVE_SUFFIX = ".active"  # what `rosbag record` calls a bag it has not closed yet


def is_ros1_bag(path: Path) -> bool:
    """A ROS1 bag file name: `.bag`, or `.bag.active` (a recording never closed)."""
    return path.suffix == ".bag" or path.name.endswith(".bag" + ACTIVE_SUFFIX)


def _require_type(path: Path, topic: str, info: TopicInfo, allowed: tuple[str, ...]) -> None:
    if info.msgtype not in allowed:
        raise MessageTypeError(
            f"{path}: topic {topic} is {info.msgtype}, csc expects {' or '.join(allowed)}; "
            "point the config at the right topic"
        )


def _short(msgtype: str) -> str:
    return msgtype.replace("/msg/", "/")


class RosbagDrive:
    """ROS1 `.bag`, ROS1-profile MCAP or ROS2 (sqlite3, MCAP) bag with image topics in it."""

    layout = "ros1"

    def __init__(
        self,
        path: Path,
        config: Config,
        *,
        required: Collection[Role] = (Role.ODOMETRY,),
    ) -> None:
        self.path = path
        self.name = drive_name(path)
        self.config = config
        self.stats = ReadStats()
        self.layout = bag_layout(path)
        try:
            self._source = open_source(path)
        except Exception as err:  # the readers raise several types for damaged files
            raise BagError(_open_error(path, err)) from None
        # what a scan of a bag without its index (or cut short) recovered; None: all of it
        self.recovery: Recovery | None = getattr(self._source, "recovery", None)
        if self.recovery is not None:
            self.stats.notes.append(self.recovery.line())
        try:
            self._survey(required)
        except BaseException:  # no Drive is returned, so nobody else can close the source
            self._source.close()
            raise

    # -- topic plan --------------------------------------------------------------------
    def _survey(self, required: Collection[Role]) -> None:
        """Topics, time span and the topic plan of the open bag."""
        self.topics = self._source.topics
        self.start_s = self._source.start_s
        self.end_s = self._source.end_s
        self.plan = self._resolve(required)

    def _missing(self, role: str, topic: str) -> MissingTopicError:
        have = ", ".join(f"{t} ({_short(i.msgtype)})" for t, i in sorted(self.topics.items()))
        return MissingTopicError(
            f"{self.path}: topic {topic} ({role}) not found; set [topics] {role} in the "
            f"config to one of the bag's topics: {have or 'none'}"
        )

    def _role_topic(
        self, role: Role, topic: str, allowed: tuple[str, ...], required: Collection[Role]
    ) -> str | None:
        info = self.topics.get(topic)
        if info is None:
            if role in required:
                raise self._missing(role.value, topic)
            self.stats.notes.append(f"no {role.value} topic {topic}")
            return None
        _require_type(self.path, topic, info, allowed)
        if info.count == 0:
            if role in required:
                raise MissingTopicError(
                    f"{self.path}: topic {topic} ({role.value}) has no messages; "
                    "this drive cannot be used"
                )
            self.stats.notes.append(f"{role.value} topic {topic} has no messages")
        return topic

    def _image_source(self, camera: str, ns: str, info_topic: str | None) -> CameraSource | None:
        """The camera's image topic under `ns`: compressed preferred, then raw Image."""
        under = [i for t, i in sorted(self.topics.items()) if t.startswith(ns + "/")]
        compressed = [i.topic for i in under if i.msgtype == COMPRESSED_TYPE]
        raw = [i.topic for i in under if i.msgtype == RAW_IMAGE_TYPE]
        if compressed:
            return CameraSource(camera, ns, info_topic, "compressed", compressed[0])
        if raw:
            return CameraSource(camera, ns, info_topic, "raw", raw[0])
        if f"{ns}/frame_info" in self.topics:
            expected = f"{self.name}-{camera}{self.config.reader.video_suffix}"
            raise BagError(
                f"{self.path}: {ns}/frame_info indexes a video, but {expected} is not beside "
                "the bag; copy the camera videos next to it"
            )
        return None

    def _resolve(self, required: Collection[Role]) -> TopicPlan:
        cfg = self.config.topics
        cameras = []
        for namespace in cfg.cameras:
            ns = namespace.rstrip("/")
            camera = camera_name(ns)
            infos = [
                t
                for t, i in sorted(self.topics.items())
                if t.startswith(ns + "/") and i.msgtype == CAMERA_INFO_TYPE
            ]
            source = self._image_source(camera, ns, infos[0] if infos else None)
            if source is None:
                if Role.IMAGE in required:
                    raise self._missing("cameras", f"{ns}/<image topic>")
                self.stats.notes.append(f"camera {ns}: no image source")
                continue
            if source.info_topic is None:
                self.stats.notes.append(f"camera {ns}: no CameraInfo topic")
            cameras.append(source)
        return TopicPlan(
            odometry=self._role_topic(Role.ODOMETRY, cfg.odometry, ODOMETRY_TYPES, required),
            gps=self._role_topic(Role.GPS, cfg.gps, GPS_TYPES, required),
            lidar=self._role_topic(Role.LIDAR, cfg.lidar, LIDAR_TYPES, required),
            tf_static=self._role_topic(Role.TF_STATIC, cfg.tf_static, TF_TYPES, required),
            cameras=tuple(cameras),
        )

    # -- handlers ------------------------------------------------------------------------
    def _camera_handlers(self, cam: CameraSource) -> dict[str, Handler]:
        handlers: dict[str, Handler] = {}
        if cam.info_topic:
            info_topic = cam.info_topic
            handlers[info_topic] = lambda m, t: (convert.camera_info(m, t, info_topic, cam.camera),)
        convert_image = convert.compressed_image if cam.kind == "compressed" else convert.raw_image
        count = iter(range(1 << 62))
        handlers[cam.image_topic] = lambda m, t: (
            convert_image(m, t, cam.image_topic, cam.camera, next(count)),
        )
        return handlers

    def _handlers(self) -> dict[str, Handler]:
        plan = self.plan
        handlers: dict[str, Handler] = {}
        if plan.odometry:
            topic = plan.odometry
            fn = (
                convert.odometry
                if self.topics[topic].msgtype == ODOMETRY_TYPES[0]
                else convert.twist_stamped
            )
            handlers[topic] = lambda m, t: (fn(m, t, topic),)
        if plan.gps:
            gps = plan.gps
            handlers[gps] = lambda m, t: (convert.nav_sat_fix(m, t, gps),)
        if plan.lidar:
            lidar = plan.lidar
            handlers[lidar] = lambda m, t: (convert.point_cloud2(m, t, lidar),)
        if plan.tf_static:
            tf = plan.tf_static
            handlers[tf] = lambda m, t: convert.tf_message(m, t, tf)
        for cam in plan.cameras:
            handlers.update(self._camera_handlers(cam))
        return handlers

    # -- the one pass ---------------------------------------------------------------------
    def records(
        self, *, start_s: float | None = None, end_s: float | None = None
    ) -> Iterator[Record]:
        """Every record of the planned topics, in bag-time order, from one pass.

        `start_s` and `end_s` (receive times, inclusive) read only that span of the bag.
        """
        handlers = self._handlers()
        log.info("%s: %s layout, reading %s", self.path, self.layout, ", ".join(sorted(handlers)))
        if not any(topic in self.topics for topic in handlers):
            return
        stats, deserialize = self.stats, self._source.deserialize
        try:
            start_ns = None if start_s is None else math.floor(start_s * 1e9)
            stop_ns = None if end_s is None else math.floor(end_s * 1e9) + 1
            messages = self._source.messages(handlers.keys(), start_ns=start_ns, stop_ns=stop_ns)
            for topic, msgtype, t_ns, data in messages:
                stats.messages[topic] += 1
                try:
                    msg = deserialize(data, msgtype)
                except Exception:  # a damaged message: skip it, keep the drive
                    stats.skip(topic, "undeserialisable message")
                    continue
                try:
                    out = handlers[topic](msg, t_ns * 1e-9)
                except FrameDecodeError as err:
                    stats.skip(topic, str(err))
                    continue
                except (AttributeError, ValueError, TypeError, IndexError) as err:
                    stats.skip(topic, f"malformed message ({type(err).__name__})")
                    continue
                yield from out
        except BagError:
            raise
        except Exception as err:  # corrupt chunk, truncated file, bad compression
            raise corrupt_bag(self.path, err) from None

    def close(self) -> None:
        """Close the bag file."""
        self._source.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_ros1_mcap(path: Path) -> bool:
    """A bare `.mcap` file of the `ros1` profile (what `mcap convert` writes)."""
    return path.suffix == ".mcap" and path.is_file() and mcap_profile(path) == "ros1"


def bag_layout(path: Path) -> str:
    """The layout name of a bag file or folder (the USyd layout aside)."""
    if is_ros1_bag(path):
        return "ros1"
    if is_ros1_mcap(path):
        return "ros1-mcap"
    return "ros2-mcap" if _ros2_storage(path) == "mcap" else "ros2-sqlite3"


def open_source(path: Path) -> MessageSource:
    """The bag's messages: csc's reader for ROS1-profile MCAP, rosbags' for the rest.

    A file the indexed readers refuse (no index or summary, a cut end) is read by a
    linear scan of its records instead, as far as it is valid; so is a `.bag.active`.
    """
    from csc.bags import scan  # noqa: PLC0415  (scan imports this module)

    return scan.open_source(path)


def _ros2_storage(path: Path) -> str:
    if path.is_dir():
        return "mcap" if any(path.glob("*.mcap")) else "sqlite3"
    return "mcap" if path.suffix == ".mcap" else "sqlite3"


def _one_line(err: Exception, *, named: bool = False, limit: int = 200) -> str:
    """An exception's text on one short line (rosbags quotes whole message definitions)."""
    text = " ".join(str(err).split())
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    if not text:
        return type(err).__name__
    return f"{type(err).__name__}: {text}" if named else text


def corrupt_bag(path: Path, err: Exception) -> BagError:
    """The one-line error of a bag whose messages cannot be read on (ERR, from the reader)."""
    return BagError(
        f"{path}: corrupt or truncated bag ({_one_line(err, named=True)}); "
        "re-copy the file or leave this drive out"
    )


def _open_error(path: Path, err: Exception) -> str:
    text = _one_line(err)
    hint = "re-copy the file or leave this drive out"
    if is_ros1_bag(path):
        hint = "not even its first chunk is readable: re-copy the file or leave this drive out"
    return f"{path}: cannot open bag ({text}); {hint}"
