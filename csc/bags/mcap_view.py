"""MCAP files of protobuf and JSON messages, for Foxglove (what `csc export` writes).

A protobuf channel's schema is the message class's own descriptors (a serialised
`FileDescriptorSet`, built as `mcap-protobuf-support` builds it), so messages of
`foxglove-schemas-protobuf` carry Foxglove's schemas unchanged; a JSON channel carries a
JSON Schema.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self

from google.protobuf.message import Message
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set


class McapViewWriter:
    """Writes messages to a new MCAP file (zstd chunks); channels are made on first use."""

    def __init__(self, path: Path, *, library: str) -> None:
        self._handle: IO[bytes] = path.open("wb")
        self._writer = Writer(self._handle, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=library)
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def _protobuf_channel(self, topic: str, message: Message) -> int:
        if topic not in self._channels:
            cls = type(message)
            schema = self._writer.register_schema(
                name=cls.DESCRIPTOR.full_name,
                encoding=SchemaEncoding.Protobuf,
                data=build_file_descriptor_set(cls).SerializeToString(),
            )
            self._channels[topic] = self._writer.register_channel(
                topic, MessageEncoding.Protobuf, schema
            )
        return self._channels[topic]

    def _json_channel(self, topic: str, name: str, schema: dict[str, Any]) -> int:
        if topic not in self._channels:
            schema_id = self._writer.register_schema(
                name=name, encoding=SchemaEncoding.JSONSchema, data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic, MessageEncoding.JSON, schema_id
            )
        return self._channels[topic]

    def _add(self, topic: str, channel: int, log_ns: int, data: bytes) -> None:
        seq = self.counts.get(topic, 0)
        self._writer.add_message(
            channel, log_time=log_ns, data=data, publish_time=log_ns, sequence=seq
        )
        self.counts[topic] = seq + 1

    def write_protobuf(self, topic: str, log_ns: int, message: Message) -> None:
        """One protobuf MESSAGE on TOPIC at log time LOG_NS (ns)."""
        self._add(
            topic, self._protobuf_channel(topic, message), log_ns, message.SerializeToString()
        )

    def write_json(
        self, topic: str, log_ns: int, message: dict[str, Any], *, name: str, schema: dict[str, Any]
    ) -> None:
        """One JSON object on TOPIC (its channel's schema: NAME, the JSON Schema SCHEMA)."""
        channel = self._json_channel(topic, name, schema)
        self._add(topic, channel, log_ns, json.dumps(message).encode())

    def close(self) -> None:
        """Write the summary and close the file."""
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
        finally:
            self._handle.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        if kind is None:
            self.close()
        else:
            self._handle.close()
