"""`csc export`: the controller's view of a drive as an MCAP in Foxglove's own schemas, to
open in Foxglove together with the drive's bag.

Topics (every timestamp is the tables' measurement time; the MCAP log time is the bag's
receive time where the tables have it, so both files play on one clock):

* `<camera namespace>/annotations` (`foxglove.ImageAnnotations`, one per extracted
  frame): the person boxes as line loops in the original image's pixels, coloured like
  `csc render` (accepted 3D match, rejected by the sanity check, no match), with labels.
* `/csc/pedestrians` (`foxglove.SceneUpdate`, one per lidar scan): each 3D pedestrian a
  cylinder with a range and z-score label, in the lidar's frame (the bag's point cloud
  frame), the scan's previous entities deleted first.
* `/csc/tracks` (`foxglove.SceneUpdate`, one per scan of the pedestrian tracks): each
  confirmed track an arrow along its velocity (its length: where it walks in 1 s) from its
  ground point, labelled `#12 1.3 m/s`, in `base_link` at the scan's time (the vehicle's
  pose interpolated from the odometry), the scan's previous entities deleted first; none
  where the drive has no tracks.
* `/csc/road_type` (`foxglove.SceneUpdate`): the road-type zone and its limit as a text
  above the vehicle (`base_link`), at every change of zone and once a second.
* `<camera namespace>/csc_frames/compressed` (`foxglove.CompressedImage`, JPEG; only with
  `images`): the extracted frames themselves, for a USyd-layout drive, whose camera video
  beside the bag Foxglove cannot read.
* `/csc/speeds` (JSON, one per replay step): driver, legal, context, proximity and final
  speed (km/h, null where undefined), the binding layer by name and code, the counts.
  Foxglove has no schema for a row of numbers; the Plot panel plots these fields.

Schemas come from `foxglove-schemas-protobuf` (serialised descriptors, as
`mcap-protobuf-support` registers them); `csc.bags.mcap_view` writes the file.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import pandas as pd
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive

from csc.atomic import atomic_path
from csc.bags import open_drive
from csc.bags.mcap_view import McapViewWriter
from csc.bags.records import ImageRecord
from csc.controller.final import BINDING_NAMES
from csc.fusion.calibration import BASE_FRAME
from csc.fusion.extrinsics import apply as to_frame
from csc.playback.draw import ROAD_NAMES, match_label, track_label
from csc.playback.inputs import DriveView
from csc.playback.scene import (
    ARROW_S,
    boxes_by_frame,
    groups,
    matches_by_frame,
    poses_at,
    tracks_in_vehicle_frame,
)
from csc.playback.span import ViewCalibration, frame_keys, read_calibration, span_records

F64 = npt.NDArray[np.float64]
SPEEDS_TOPIC = "/csc/speeds"
PEDESTRIANS_TOPIC = "/csc/pedestrians"
ROAD_TOPIC = "/csc/road_type"
TRACKS_TOPIC = "/csc/tracks"
SCAN_LIFETIME_NS = 200_000_000  # a scan's pedestrians fade if the next scan is missing
BODY_DIAMETER_M, BODY_HEIGHT_M = 0.6, 1.7
ROAD_EVERY_S = 1.0
SPEED_FIELDS = ("driver_kph", "legal_kph", "context_kph", "proximity_kph", "final_kph")
SPEEDS_SCHEMA = {
    "title": "csc.Speeds",
    "description": "The controller's layers at one replay step (km/h; null: undefined)",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        **{name: {"type": ["number", "null"]} for name in SPEED_FIELDS},
        "binding": {"type": "string", "description": "layer that sets the final speed"},
        "binding_code": {"type": "integer", "description": f"index in {list(BINDING_NAMES)}"},
        "road_type": {"type": "string"},
        "n_2d": {"type": ["number", "null"], "description": "persons in the front camera"},
        "n_3d": {"type": "integer", "description": "3D pedestrians of the latest scan"},
        "scale": {"type": "number", "description": "lateral scaling factor k"},
    },
}

ACCEPTED_RGBA = (0.0, 0.62, 0.45, 1.0)
REJECTED_RGBA = (0.9, 0.16, 0.16, 1.0)
UNMATCHED_RGBA = (0.67, 0.67, 0.67, 1.0)
TRACK_RGBA = (1.0, 1.0, 1.0, 1.0)
COASTING_RGBA = (0.75, 0.75, 0.75, 1.0)


@dataclass(frozen=True)
class ExportResult:
    """What `export_drive` wrote: messages per topic, and the lidar frame used."""

    path: Path
    messages: dict[str, int]
    frame_id: str


def ns(t_s: float) -> int:
    """Seconds to integer nanoseconds (the MCAP's times)."""
    return round(t_s * 1e9)


def _colour(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _column(table: pd.DataFrame, name: str, dtype: Any = np.float64) -> npt.NDArray[Any]:
    return table[name].to_numpy(dtype)


def _status(pedestrians: pd.DataFrame, camera: str) -> dict[tuple[int, int], tuple[bool, str]]:
    """(frame_index, box_id) -> (sane, label) of each frame's matches (`matches_by_frame`)."""
    out: dict[tuple[int, int], tuple[bool, str]] = {}
    if pedestrians.empty:
        return out
    box = _column(pedestrians, "box_id", np.int64)
    rng, z = _column(pedestrians, "range"), _column(pedestrians, "zscore")
    sane = _column(pedestrians, "sane", bool)
    for frame, rows in matches_by_frame(pedestrians, camera).items():
        for i in rows.tolist():
            label = match_label(float(rng[i]), float(z[i]), bool(sane[i]))
            out[(frame, int(box[i]))] = (bool(sane[i]), label)
    return out


def image_annotations(view: DriveView) -> Iterator[tuple[int, ImageAnnotations]]:
    """(log time ns, message) for every extracted frame of the front camera."""
    status = _status(view.pedestrians, view.camera)
    det = view.detections
    by_frame = boxes_by_frame(det)
    frames = view.frames
    t = _column(frames, "t")
    receive = _column(frames, "t_receive") if "t_receive" in frames else t
    index = _column(frames, "frame_index", np.int64)
    for i in range(len(frames)):
        msg = ImageAnnotations()
        stamp = ns(float(t[i]))
        boxes = by_frame.get(int(index[i]), np.empty((0, 4)))
        for b, (x1, y1, x2, y2) in enumerate(boxes.tolist()):
            sane, label = status.get((int(index[i]), b), (None, ""))
            rgba = UNMATCHED_RGBA if sane is None else ACCEPTED_RGBA if sane else REJECTED_RGBA
            box = msg.points.add()
            box.timestamp.FromNanoseconds(stamp)
            box.type = PointsAnnotation.LINE_LOOP
            box.points.extend(
                [Point2(x=x1, y=y1), Point2(x=x2, y=y1), Point2(x=x2, y=y2), Point2(x=x1, y=y2)]
            )
            box.outline_color.CopyFrom(_colour(rgba))
            box.thickness = 2.0
            if label:
                text = msg.texts.add()
                text.timestamp.FromNanoseconds(stamp)
                text.position.CopyFrom(Point2(x=x1, y=max(y1 - 4.0, 0.0)))
                text.text = label
                text.font_size = 14.0
                text.text_color.CopyFrom(_colour(rgba))
                text.background_color.CopyFrom(Color(r=0, g=0, b=0, a=0.6))
        yield ns(float(receive[i])), msg


def _replacing_update(t_s: float) -> tuple[SceneUpdate, int]:
    """A SceneUpdate at T_S that first deletes every entity shown before, and its stamp (ns)."""
    msg = SceneUpdate()
    stamp = ns(t_s)
    gone = msg.deletions.add()
    gone.timestamp.FromNanoseconds(stamp)
    gone.type = SceneEntityDeletion.ALL
    return msg, stamp


def pedestrian_updates(
    view: DriveView, lidar_to_base: F64 | None, lidar_frame: str
) -> Iterator[tuple[int, SceneUpdate]]:
    """(log time ns, message) for every lidar scan: its 3D pedestrians, in LIDAR_FRAME
    (base_link where the lidar's pose is unknown)."""
    peds = view.pedestrians
    frame_id = lidar_frame if lidar_to_base is not None else BASE_FRAME
    by_scan = groups(peds, "t")
    scans = view.scans
    t_scan = _column(scans, "t")
    receive = _column(scans, "t_receive") if "t_receive" in scans else t_scan
    for t, t_receive in zip(t_scan.tolist(), receive.tolist(), strict=True):
        msg, stamp = _replacing_update(t)
        rows = by_scan.get(t)
        if rows is not None:
            base = rows[["x", "y", "z"]].to_numpy(np.float64)
            xyz = base
            if lidar_to_base is not None:
                xyz = to_frame(np.asarray(np.linalg.inv(lidar_to_base), np.float64), base)
            msg.entities.extend(_pedestrians(rows, base, xyz, stamp, frame_id))
        yield ns(t_receive), msg


def _pedestrians(
    rows: pd.DataFrame, base: F64, xyz: F64, stamp: int, frame_id: str
) -> Iterator[SceneEntity]:
    """One scan's pedestrians: a cylinder and a label each, at XYZ (in FRAME_ID)."""
    camera = rows["camera"].astype(str).to_numpy() if "camera" in rows else None
    box_id, frame = _column(rows, "box_id", np.int64), _column(rows, "frame_index", np.int64)
    rng, z, sane = _column(rows, "range"), _column(rows, "zscore"), _column(rows, "sane", bool)
    for i in range(len(rows)):
        rgba = ACCEPTED_RGBA if sane[i] else REJECTED_RGBA
        name = f"{camera[i] if camera is not None else ''}/{int(box_id[i])}"
        entity = SceneEntity(frame_id=frame_id, id=name)
        entity.timestamp.FromNanoseconds(stamp)
        entity.lifetime.FromNanoseconds(SCAN_LIFETIME_NS)
        x, y, h = (float(v) for v in xyz[i])
        body = CylinderPrimitive(bottom_scale=1.0, top_scale=1.0)
        body.pose.CopyFrom(_pose(x, y, h))
        body.size.x = body.size.y = BODY_DIAMETER_M
        body.size.z = BODY_HEIGHT_M
        body.color.CopyFrom(_colour((*rgba[:3], 0.5)))
        entity.cylinders.append(body)
        label = TextPrimitive(billboard=True, font_size=14.0, scale_invariant=True)
        label.pose.CopyFrom(_pose(x, y, h + BODY_HEIGHT_M / 2 + 0.3))
        label.text = match_label(float(rng[i]), float(z[i]), bool(sane[i]))
        label.color.CopyFrom(_colour(rgba))
        entity.texts.append(label)
        meta = {
            "x_base_m": float(base[i, 0]), "y_base_m": float(base[i, 1]),
            "z_base_m": float(base[i, 2]), "range_m": float(rng[i]), "zscore": float(z[i]),
            "sane": bool(sane[i]), "box_id": int(box_id[i]), "frame_index": int(frame[i]),
        }  # fmt: skip
        entity.metadata.extend(KeyValuePair(key=k, value=repr(v)) for k, v in meta.items())
        yield entity


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
    pose.orientation.z, pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return pose


def track_updates(view: DriveView) -> Iterator[tuple[int, SceneUpdate]]:
    """(log time ns, message) for every scan of the tracks table: its confirmed tracks, in
    base_link at the scan's time (scans without a vehicle pose: none)."""
    tracks = view.tracks
    if tracks.empty:
        return
    by_scan = groups(tracks[_column(tracks, "confirmed", bool)], "t")
    t_scan = np.unique(_column(tracks, "t"))
    scans = view.scans
    receive = t_scan
    if "t_receive" in scans and len(scans):  # the scans' receive times (tracks: a scan's t)
        receive = np.interp(t_scan, _column(scans, "t"), _column(scans, "t_receive"))
    for t, t_receive, pose in zip(
        t_scan.tolist(), receive.tolist(), poses_at(view.odometry, t_scan), strict=True
    ):
        msg, stamp = _replacing_update(t)
        rows = by_scan.get(t)
        if rows is not None and pose is not None:
            xy, v = tracks_in_vehicle_frame(rows, t, pose)
            msg.entities.extend(_tracks(rows, xy, v, stamp))
        yield ns(t_receive), msg


def _tracks(rows: pd.DataFrame, xy: F64, v: F64, stamp: int) -> Iterator[SceneEntity]:
    """One scan's tracks: an arrow (ARROW_S of walking) and a label each, at XY (base_link)."""
    ids, measured = _column(rows, "track_id", np.int64), _column(rows, "measured", bool)
    for i in range(len(rows)):
        if not (np.isfinite(xy[i]).all() and np.isfinite(v[i]).all()):
            continue
        rgba = TRACK_RGBA if measured[i] else COASTING_RGBA
        entity = SceneEntity(frame_id=BASE_FRAME, id=f"track/{int(ids[i])}")
        entity.timestamp.FromNanoseconds(stamp)
        entity.lifetime.FromNanoseconds(SCAN_LIFETIME_NS)
        x, y = (float(c) for c in xy[i])
        speed = math.hypot(float(v[i, 0]), float(v[i, 1]))
        length = speed * ARROW_S
        arrow = ArrowPrimitive(shaft_diameter=0.06, head_diameter=0.18)
        arrow.pose.CopyFrom(_pose(x, y, 0.0, math.atan2(float(v[i, 1]), float(v[i, 0]))))
        arrow.head_length = min(0.25, 0.4 * length)
        arrow.shaft_length = length - arrow.head_length
        arrow.color.CopyFrom(_colour(rgba))
        entity.arrows.append(arrow)
        label = TextPrimitive(billboard=True, font_size=14.0, scale_invariant=True)
        label.pose.CopyFrom(_pose(x, y, BODY_HEIGHT_M + 0.7))
        label.text = track_label(int(ids[i]), speed)
        label.color.CopyFrom(_colour(rgba))
        entity.texts.append(label)
        meta = {
            "track_id": int(ids[i]), "x_base_m": x, "y_base_m": y,
            "vx_base_mps": float(v[i, 0]), "vy_base_mps": float(v[i, 1]), "speed_mps": speed,
            "measured": bool(measured[i]),
        }  # fmt: skip
        entity.metadata.extend(KeyValuePair(key=k, value=repr(val)) for k, val in meta.items())
        yield entity


def _number(value: Any) -> float | None:
    v = float(value)
    return v if math.isfinite(v) else None


def speed_rows(view: DriveView) -> Iterator[tuple[int, dict[str, Any]]]:
    """(log time ns, JSON object) for every replay step."""
    tl = view.timeline
    cols = {c: tl[c].to_numpy(np.float64) for c in (*SPEED_FIELDS, "n_2d")}
    n_3d = tl["n_3d"].to_numpy(np.int64)
    binding = tl["binding"].astype(str).to_numpy()
    road = tl["road_type"].astype(str).to_numpy()
    for i, t in enumerate(tl["t"].to_numpy(np.float64)):
        stamp = ns(float(t))
        row: dict[str, Any] = {"timestamp": {"sec": stamp // 10**9, "nsec": stamp % 10**9}}
        row.update({c: _number(cols[c][i]) for c in SPEED_FIELDS})
        row["binding"] = str(binding[i])
        row["binding_code"] = BINDING_NAMES.index(str(binding[i]))
        row["road_type"] = str(road[i])
        row["n_2d"] = _number(cols["n_2d"][i])
        row["n_3d"] = int(n_3d[i])
        row["scale"] = view.scale
        yield stamp, row


def road_updates(view: DriveView) -> Iterator[tuple[int, SceneUpdate]]:
    """(log time ns, message) at every change of zone and once a second after."""
    tl = view.timeline
    t = tl["t"].to_numpy(np.float64)
    road = tl["road_type"].astype(str).to_numpy()
    limit = tl["legal_kph"].to_numpy(np.float64)
    last_t, last_road = -math.inf, None
    for i in range(t.size):
        if road[i] == last_road and t[i] - last_t < ROAD_EVERY_S:
            continue
        last_t, last_road = float(t[i]), road[i]
        stamp = ns(float(t[i]))
        msg = SceneUpdate()
        entity = msg.entities.add()
        entity.frame_id, entity.id = BASE_FRAME, "road_type"
        entity.timestamp.FromNanoseconds(stamp)
        entity.frame_locked = True
        text = entity.texts.add()
        text.pose.CopyFrom(_pose(0.0, 0.0, 3.0))
        text.billboard, text.font_size, text.scale_invariant = True, 16.0, True
        name = ROAD_NAMES.get(str(road[i]), str(road[i]))
        text.text = name + (f" · limit {limit[i]:.0f} km/h" if math.isfinite(limit[i]) else "")
        text.color.CopyFrom(Color(r=1, g=1, b=1, a=1))
        entity.metadata.append(KeyValuePair(key="road_type", value=str(road[i])))
        yield stamp, msg


def camera_frames(view: DriveView, *, quality: int = 85) -> Iterator[tuple[int, CompressedImage]]:
    """(log time ns, JPEG) of every extracted frame of the front camera, read from the bag
    (its video, for the USyd layout), at the original resolution (the annotations' pixels)."""
    frames = view.frames
    if frames.empty:
        return
    receive = frames["t_receive"] if "t_receive" in frames else frames["t"]
    t = frames["t"].to_numpy(np.float64)
    with open_drive(view.bag, view.config, required=()) as drive:
        wanted = dict(zip(frame_keys(frames, drive, view.camera), t.tolist(), strict=True))
        span = (float(receive.min()) - 0.2, float(receive.max()) + 0.2)
        for key, record in span_records(drive, view.camera, *span):
            if key is None or key not in wanted or not isinstance(record, ImageRecord):
                continue
            ok, jpeg = cv2.imencode(".jpg", record.decode(), [cv2.IMWRITE_JPEG_QUALITY, quality])
            if not ok:
                continue
            stamp = ns(wanted.pop(key))
            msg = CompressedImage(frame_id=record.frame_id, format="jpeg", data=jpeg.tobytes())
            msg.timestamp.FromNanoseconds(stamp)
            yield ns(record.t_s), msg


def frames_topic(config_camera_ns: str) -> str:
    """The exported camera frames' topic (`/gmsl/A0/csc_frames/compressed`)."""
    return f"{config_camera_ns.rstrip('/')}/csc_frames/compressed"


def annotations_topic(config_camera_ns: str) -> str:
    """The image annotations' topic, in the camera's namespace (`/gmsl/A0/annotations`)."""
    return f"{config_camera_ns.rstrip('/')}/annotations"


def _tagged(k: int, stream: Iterator[tuple[int, Any]]) -> Iterator[tuple[int, int, Any]]:
    for log_ns, msg in stream:
        yield log_ns, k, msg


def export_drive(view: DriveView, out: Path, *, images: bool = False) -> ExportResult:
    """Write VIEW's controller view to the MCAP file OUT (atomically); with IMAGES also the
    extracted camera frames (for bags that hold no images: the USyd layout)."""
    calib = ViewCalibration(view.camera, optical=view.config.fusion.camera_frame_optical)
    read_calibration(view.bag, view.config, calib, until_s=None, camera=False)
    to_base = calib.lidar_to_base()
    frame_id = calib.lidar_frame if to_base is not None else BASE_FRAME
    image_topic = annotations_topic(view.config.topics.cameras[0])
    streams: list[tuple[str, Iterator[tuple[int, Any]]]] = [
        (image_topic, image_annotations(view)),
        (PEDESTRIANS_TOPIC, pedestrian_updates(view, to_base, calib.lidar_frame)),
        (TRACKS_TOPIC, track_updates(view)),
        (ROAD_TOPIC, road_updates(view)),
        (SPEEDS_TOPIC, speed_rows(view)),
    ]
    if images:
        streams.append((frames_topic(view.config.topics.cameras[0]), camera_frames(view)))
    with atomic_path(out) as tmp, McapViewWriter(tmp, library="csc export") as writer:
        # each stream is in time order: merged as they are made, nothing is held back
        tagged = [_tagged(k, it) for k, (_, it) in enumerate(streams)]
        for log_ns, k, msg in heapq.merge(*tagged, key=lambda m: (m[0], m[1])):
            topic = streams[k][0]
            if isinstance(msg, dict):
                writer.write_json(topic, log_ns, msg, name="csc.Speeds", schema=SPEEDS_SCHEMA)
            else:
                writer.write_protobuf(topic, log_ns, msg)
        counts = dict(writer.counts)
    return ExportResult(out, counts, frame_id)
