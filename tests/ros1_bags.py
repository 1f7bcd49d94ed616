"""ROS1 bags written by ROS's own rosbag library, and what its `rosbag reindex` recovers.

Debian's python3-rosbag runs under the system interpreter (tests/rosbag_reference.py);
these helpers build the messages here (a USyd-layout drive written by csc's writer, read
back raw), hand them to it, and collect its answers. Where it is not installed the tests
that need it skip, saying why.
"""

from __future__ import annotations

import functools
import json
import pickle
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from tests.factory import write_usyd_drive

SYSTEM_PYTHON = Path("/usr/bin/python3")
SCRIPT = Path(__file__).with_name("rosbag_reference.py")
COMPRESSIONS = ("none", "bz2", "lz4")
CHUNK_BYTES = 8 << 10  # small chunks: many chunk boundaries in a small bag

Reference = dict[int, list[tuple[str, int, str]] | None]


@functools.cache
def rosbag_missing() -> str | None:
    """Why ROS's rosbag cannot be used here, or None when it can."""
    if not SYSTEM_PYTHON.is_file():
        return f"{SYSTEM_PYTHON} is missing (install python3-rosbag python3-roslz4)"
    probe = subprocess.run(
        [str(SYSTEM_PYTHON), "-c", "import rosbag, roslz4"],
        capture_output=True,
        text=True,
        check=False,
    )
    if probe.returncode:
        return "ROS's rosbag is not installed: apt-get install python3-rosbag python3-roslz4"
    return None


def ros1_name(msgtype: str) -> str:
    return msgtype.replace("/msg/", "/")


def drive_spec(folder: Path, compression: str, n_frames: int) -> dict[str, Any]:
    """A USyd-layout drive (odometry 50 Hz, frame_info 10 Hz, camera_info, tf_static and an
    H.264 video in FOLDER) as what tests/rosbag_reference.py writes."""
    bag = write_usyd_drive(folder / "csc", n_frames=n_frames)
    connections: dict[str, dict[str, str]] = {}
    messages: list[tuple[str, int, bytes]] = []
    store = get_typestore(Stores.ROS1_NOETIC)
    with AnyReader([bag], default_typestore=store) as reader:
        for conn in reader.connections:
            header = {
                "topic": conn.topic,
                "type": ros1_name(conn.msgtype),
                "md5sum": conn.digest,
                "message_definition": conn.msgdef.data,
                "callerid": "/csc_test",
            }
            if conn.topic == "/tf_static":
                header["latching"] = "1"
            connections[conn.topic] = header
        seen: set[int] = set()
        for conn, t_read, data in reader.messages():
            t_ns = t_read
            while t_ns in seen:  # distinct times: the order of a merge is then unique
                t_ns += 1
            seen.add(t_ns)
            messages.append((conn.topic, t_ns, bytes(data)))
    return {
        "compression": compression,
        "chunk_threshold": CHUNK_BYTES,
        "connections": connections,
        "messages": messages,
    }


def write_with_rosbag(spec: dict[str, Any], out: Path) -> Path:
    """Write SPEC as a bag with ROS's rosbag library."""
    with tempfile.TemporaryDirectory() as tmp:
        spec_path = Path(tmp) / "spec.pickle"
        spec_path.write_bytes(pickle.dumps(spec))
        subprocess.run(
            [str(SYSTEM_PYTHON), str(SCRIPT), "write", str(spec_path), str(out)],
            check=True,
            capture_output=True,
            timeout=300,
        )
    return out


def recover_with_rosbag(bag: Path) -> list[tuple[str, int, bytes]] | None:
    """The messages `rosbag reindex` recovers of (a copy of) BAG; None: refused."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.pickle"
        subprocess.run(
            [str(SYSTEM_PYTHON), str(SCRIPT), "recover", str(bag), str(out)],
            check=True,
            capture_output=True,
            timeout=300,
        )
        result: list[tuple[str, int, bytes]] | None = pickle.loads(out.read_bytes())
    return result


def reindex_with_rosbag(bag: Path, cuts: list[int]) -> Reference:
    """What `rosbag reindex` recovers of BAG cut at each offset (None: nothing, refused)."""
    with tempfile.TemporaryDirectory() as tmp:
        cuts_path, out = Path(tmp) / "cuts.json", Path(tmp) / "out.pickle"
        cuts_path.write_text(json.dumps(cuts))
        subprocess.run(
            [str(SYSTEM_PYTHON), str(SCRIPT), "reindex", str(bag), str(cuts_path), str(out)],
            check=True,
            capture_output=True,
            timeout=600,
        )
        result: Reference = pickle.loads(out.read_bytes())
    return result
