"""The 3D-pedestrian stage inside extraction: every lidar scan fused with the person boxes.

For each scan, the camera-independent part (self-returns, ground, clusters) runs once;
then, for every camera whose nearest detected frame is within `[fusion]
max_camera_offset_s` of the scan, its boxes validate clusters (classifyPolygons) and the
matches become `pedestrians.parquet` rows (one per fused 3D match; `t` is the scan's time,
`frame_t` and `frame_index` the frame's). Extrinsics come from the bag's own `/tf_static`
(lidar → base_link → camera), intrinsics from each camera's CameraInfo, both collected by
csc.fusion.calibration. Scans that cannot
be fused (no CameraInfo, no tf chain, no frame near in time) are counted, not guessed.
A scan whose cameras' frames hold no person box is fused without finding its clusters:
with no box, no cluster can match (about half the scans of the synthetic campus drive).

It also keeps the frame with the most matches and draws the overlay picture of the paper
(the matched clusters' projected points over their boxes) into `overlay.jpg`.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import numpy.typing as npt

from csc.atomic import atomic_path
from csc.bags.records import CameraInfoRecord, PointCloudRecord, TransformRecord
from csc.config import Config
from csc.extract.scans import FrameBoxes, measurement_time
from csc.fusion import ScanFusion, detect_objects, fuse_camera, pedestrian_columns
from csc.fusion.calibration import Calibration
from csc.tables import OVERLAY, PEDESTRIANS, SCHEMAS, Columns, write_table

log = logging.getLogger(__name__)


class FusionStage:
    """`ScanStage` of csc.extract.scans: lidar-camera fusion during the one pass."""

    def __init__(self, config: Config) -> None:
        self.config = config.fusion
        self.calibrated = Calibration(camera_frame_optical=self.config.camera_frame_optical)
        self.rows = Columns(SCHEMAS[PEDESTRIANS])  # compact arrays, not a frame a scan
        self.counts: Counter[str] = Counter()
        self.best: tuple[int, npt.NDArray[np.uint8]] | None = None

    # -- calibration -------------------------------------------------------------------------
    def calibration(self, record: TransformRecord | CameraInfoRecord) -> None:
        """Keep a tf_static transform or a camera's intrinsics as they arrive (csc.fusion
        Calibration); an unusable CameraInfo is counted."""
        if isinstance(record, TransformRecord):
            self.calibrated.add_transform(record)
        else:
            problem = self.calibrated.add_camera_info(record)
            if problem is not None:
                self.counts[f"camera {record.camera}: {problem}"] += 1

    # -- one scan ----------------------------------------------------------------------------
    def scan(self, scan: PointCloudRecord, frames: Mapping[str, FrameBoxes]) -> None:
        """Fuse one lidar scan with the boxes of every camera whose frame is near in time.

        A camera takes part when its frame is within `[fusion] max_camera_offset_s` of the scan and
        its CameraInfo and tf chain are known; the matches become rows, the rest is counted.
        """
        t = measurement_time(scan.stamp_s, scan.t_s)
        usable = {
            cam: f
            for cam, f in frames.items()
            if abs(f.t - t) <= self.config.max_camera_offset_s and cam in self.calibrated.cameras
        }
        if not usable:
            self.counts["scans without a camera frame near in time"] += 1
            return
        objects = None
        for cam, frame in usable.items():
            ex = self.calibrated.extrinsics(scan.frame_id, cam)
            if ex is None:
                self.counts[f"scans without a tf chain {scan.frame_id} -> {cam}"] += 1
                continue
            self.counts["scans fused"] += 1
            if not len(frame.boxes_xyxy):  # no box: no match, whatever the clusters
                continue
            if objects is None:
                xyz = scan.xyz()
                xyz = xyz[np.isfinite(xyz).all(axis=1)]
                objects = detect_objects(xyz, lidar_to_base=ex.lidar_to_base, config=self.config)
            fused = fuse_camera(
                objects,
                frame.boxes_xyxy,
                camera=self.calibrated.cameras[cam],
                base_to_camera=ex.base_to_camera,
                config=self.config,
            )
            if len(fused.matches):
                self.rows.extend(
                    **pedestrian_columns(fused.matches, t_s=t, camera=cam),
                    frame_t=frame.t,
                    frame_index=frame.frame_index,
                )
                self._keep_overlay(fused, frame)

    def _keep_overlay(self, fused: ScanFusion, frame: FrameBoxes) -> None:
        n = len(fused.matches)
        if frame.image is None or (self.best is not None and n <= self.best[0]):
            return
        from csc.fusion.overlay import draw_overlay  # noqa: PLC0415  (cv2 only when drawing)

        image = frame.image
        scale = image.shape[1] / frame.width
        if scale != 1.0:  # the frame was decoded at reduced size: draw at that size
            fused = _scaled(fused, scale)
        self.best = (n, draw_overlay(image, fused, frame.boxes_xyxy * scale))

    # -- end of the drive --------------------------------------------------------------------
    def finish(self, folder: Path) -> Mapping[str, int]:
        """Write `pedestrians.parquet` (and the overlay if any matched) in FOLDER; name → rows."""
        table = self.rows.table()
        write_table(folder / PEDESTRIANS, table)
        if self.best is not None:
            import cv2  # noqa: PLC0415

            with atomic_path(folder / OVERLAY) as tmp:
                ok, data = cv2.imencode(".jpg", self.best[1], [cv2.IMWRITE_JPEG_QUALITY, 90])
                if ok:
                    tmp.write_bytes(data.tobytes())
        for what, n in sorted(self.counts.items()):
            log.info("%s: %s: %d", folder.name, what, n)
        return {PEDESTRIANS: table.num_rows}


def _scaled(fused: ScanFusion, scale: float) -> ScanFusion:
    """The fusion with its UV cloud in pixels of an image SCALE times the original's size."""
    import dataclasses  # noqa: PLC0415

    cloud = fused.cloud.copy()
    cloud[:, 3:5] *= scale
    return dataclasses.replace(fused, cloud=cloud)
