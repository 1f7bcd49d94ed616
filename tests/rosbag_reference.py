"""ROS's own rosbag library as the reference for csc's ROS1 recovery (run by Debian's python3).

Debian's `python3-rosbag` (with `python3-roslz4`) installs ROS 1's rosbag for the system
interpreter, not for csc's virtual environment, so the tests run this script in a
subprocess with /usr/bin/python3; it imports nothing of csc.

    python3 tests/rosbag_reference.py write SPEC.pickle OUT.bag
        write a bag with rosbag.Bag: SPEC is a pickle of {"compression": "none" | "bz2" |
        "lz4", "chunk_threshold": bytes, "connections": {topic: connection header},
        "messages": [(topic, log time ns, serialised bytes), ...]}
    python3 tests/rosbag_reference.py recover BAG OUT.pickle
        `rosbag reindex` of a copy of BAG: OUT is a pickle of [(topic, log time ns,
        message bytes), ...] (None: refused)
    python3 tests/rosbag_reference.py reindex BAG CUTS.json OUT.pickle
        for every byte offset in CUTS, cut a copy of BAG there, repair it as
        `rosbag reindex` does and read it back: OUT is a pickle of {cut: None (refused)
        or [(topic, log time ns, sha256 of the message), ...] in the order rosbag reads}
"""

from __future__ import annotations

import hashlib
import json
import pickle
import sys
import tempfile
from pathlib import Path
from typing import Any


def write(spec_path: str, out: str) -> None:
    import genpy
    import rosbag

    spec = pickle.loads(Path(spec_path).read_bytes())
    bag = rosbag.Bag(
        out, "w", compression=spec["compression"], chunk_threshold=spec["chunk_threshold"]
    )
    types = {}
    for topic, header in spec["connections"].items():
        types[topic] = type(
            "Raw",
            (),
            {
                "_type": header["type"],
                "_md5sum": header["md5sum"],
                "_full_text": header["message_definition"],
            },
        )
    try:
        for topic, t_ns, data in spec["messages"]:
            header = spec["connections"][topic]
            raw = (header["type"], data, header["md5sum"], None, types[topic])
            t = genpy.Time(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
            bag.write(topic, raw, t, raw=True, connection_header=header)
    finally:
        bag.close()


def reindexed(path: str, *, raw: bool = False) -> list[tuple[str, int, Any]] | None:
    """What `rosbag reindex` makes of the bag at PATH (modified in place), read back."""
    import rosbag
    from rosbag.rosbag_main import reindex_op

    try:
        inbag = rosbag.Bag(path, "r", allow_unindexed=True)
    except Exception:
        return None
    try:
        if inbag.version == 102:
            return None
        outbag = rosbag.Bag(path, "a", allow_unindexed=True)
        try:
            reindex_op(inbag, outbag, True)
        finally:
            outbag.close()
    except Exception:
        return None
    finally:
        inbag.close()
    try:
        bag = rosbag.Bag(path, "r")
    except Exception:
        return None
    try:
        out = []
        for topic, msg, t in bag.read_messages(raw=True):
            data = msg[1] if raw else hashlib.sha256(msg[1]).hexdigest()
            out.append((topic, t.to_nsec(), data))
        return out
    finally:
        bag.close()


def reindex(bag: str, cuts_path: str, out: str) -> None:
    data = Path(bag).read_bytes()
    cuts = json.loads(Path(cuts_path).read_text())
    results = {}
    with tempfile.TemporaryDirectory(prefix="rosbag-reference-") as folder:
        path = Path(folder) / "cut.bag"
        for cut in cuts:
            path.write_bytes(data[:cut])
            results[cut] = reindexed(str(path))
    Path(out).write_bytes(pickle.dumps(results))


def recover(bag: str, out: str) -> None:
    """`rosbag reindex` of a copy of BAG: its messages' bytes (None: refused)."""
    with tempfile.TemporaryDirectory(prefix="rosbag-reference-") as folder:
        path = Path(folder) / "copy.bag"
        path.write_bytes(Path(bag).read_bytes())
        Path(out).write_bytes(pickle.dumps(reindexed(str(path), raw=True)))


if __name__ == "__main__":
    command, *args = sys.argv[1:]
    {"write": write, "reindex": reindex, "recover": recover}[command](*args)
