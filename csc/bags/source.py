"""An open bag file as its topics, its time span and its raw messages in log-time order.

A `MessageSource` is what a `Drive` reads from: `RosbagsSource` wraps rosbags' AnyReader
(ROS1 `.bag`, ROS2 sqlite3 and ROS2-profile MCAP), `csc.bags.mcap_ros1.Ros1McapSource`
reads ROS1-profile MCAP (what `mcap convert` makes of a `.bag`). Every source names its
message types the one way csc compares them (`normalise_type`): `pkg/msg/Type`, also
where the file says `pkg/Type` (ROS1 names, Foxglove's writers).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass
from io import BufferedReader
from pathlib import Path
from typing import Any, Protocol

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

# (topic, normalised message type, log time in ns, serialised message)
RawMessage = tuple[str, str, int, Any]


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag; `msgtype` is normalised (`pkg/msg/Type`), `?` when mixed."""

    topic: str
    msgtype: str
    count: int


def normalise_type(msgtype: str) -> str:
    """`pkg/Type` → `pkg/msg/Type`; any other name (`pkg/msg/Type` included) as it is."""
    pkg, sep, name = msgtype.partition("/")
    if sep and pkg and name and "/" not in name:
        return f"{pkg}/msg/{name}"
    return msgtype


class MessageSource(Protocol):
    """One open bag file."""

    topics: dict[str, TopicInfo]
    start_s: float  # first message's log time; 0 when the bag has none
    end_s: float

    def messages(
        self, topics: Collection[str], *, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """The messages of `topics` (non-empty), in log-time order, in one pass.

        `start_ns` (inclusive) and `stop_ns` (exclusive) bound the log times read; the
        readers skip what lies outside through the file's index where it has one.
        """
        ...

    def deserialize(self, data: Any, msgtype: str) -> Any:
        """One message of (normalised) `msgtype` as a rosbags message object."""
        ...

    def close(self) -> None:
        """Close the file; the source cannot be read afterwards."""
        ...


class RosbagsSource:
    """ROS1 `.bag`, ROS2 bag folder, bare `.db3` or ROS2-profile `.mcap`, via AnyReader."""

    def __init__(self, path: Path) -> None:
        ros1 = path.suffix == ".bag"
        store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
        self._reader = AnyReader([path], default_typestore=store)
        self._reader.open()
        try:
            self.topics = {
                topic: TopicInfo(
                    topic, normalise_type(info.msgtype) if info.msgtype else "?", info.msgcount
                )
                for topic, info in self._reader.topics.items()
            }
            empty = not any(i.count for i in self.topics.values())
            self.start_s = 0.0 if empty else self._reader.start_time * 1e-9
            self.end_s = 0.0 if empty else self._reader.end_time * 1e-9
        except BaseException:
            self._reader.close()
            raise
        typestore = self._reader.typestore
        self._deserialize = typestore.deserialize_ros1 if ros1 else typestore.deserialize_cdr

    def messages(
        self, topics: Collection[str], *, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """The messages of `topics`, in log-time order, in one pass (none: no such topic;
        with `start_ns` / `stop_ns`, only those in that span of log time)."""
        conns = [c for c in self._reader.connections if c.topic in topics]
        if not conns:  # AnyReader reads every connection when given none
            return
        # the typestore registers every definition under its normalised name
        types = {c.id: normalise_type(c.msgtype) for c in conns}
        for conn, t_ns, data in self._reader.messages(
            connections=conns, start=start_ns, stop=stop_ns
        ):
            yield conn.topic, types[conn.id], t_ns, data

    def deserialize(self, data: Any, msgtype: str) -> Any:
        """One message of (normalised) `msgtype`: ROS1 for a `.bag`, CDR otherwise."""
        return self._deserialize(data, msgtype)

    def close(self) -> None:
        """Close the reader (again is fine)."""
        if self._reader.stack is not None:
            self._reader.close()


def topics_of(
    channel_topics: Mapping[int, str], types: Mapping[int, str], counts: Mapping[int, int]
) -> dict[str, TopicInfo]:
    """Each topic of an MCAP's channels (id -> topic) with its type and message count.

    TYPES maps a channel to its type (`encoding:name` where csc cannot read it); a topic
    whose channels disagree on the type has type `?`.
    """
    by_topic: dict[str, list[int]] = {}
    for cid, topic in sorted(channel_topics.items()):
        by_topic.setdefault(topic, []).append(cid)
    out = {}
    for topic, cids in sorted(by_topic.items()):
        names = {types[c].rsplit(":", 1)[-1] for c in cids}
        msgtype = names.pop() if len(names) == 1 else "?"
        out[topic] = TopicInfo(topic, msgtype, sum(counts.get(c, 0) for c in cids))
    return out


class FileSource:
    """The file handling of a source that reads one bag file of its own (the ROS1 and
    MCAP scans, the ROS1-profile MCAP reader): opened at construction, closed by `close`.

    A subclass surveys the file in `_open` (which may raise: the file is then closed) and
    sets `_deserialize`.
    """

    _deserialize: Callable[[Any, str], Any]

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: BufferedReader = path.open("rb")
        try:
            self._open()
        except BaseException:
            self._file.close()
            raise

    def _open(self) -> None:
        raise NotImplementedError

    def deserialize(self, data: Any, msgtype: str) -> Any:
        """The message object of one raw message DATA of type MSGTYPE."""
        return self._deserialize(data, msgtype)

    def close(self) -> None:
        """Close the file read."""
        self._file.close()
