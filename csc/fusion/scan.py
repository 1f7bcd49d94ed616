"""One lidar scan through the whole fusion: 3D objects, projection, classifyPolygons, bounds.

`detect_objects` does what does not depend on a camera (self-returns, ground, clusters),
`fuse_camera` matches those objects with one camera's person boxes. Extraction calls
`detect_objects` once per scan and `fuse_camera` once per camera, and turns the result
into `pedestrians.parquet` columns with `pedestrian_columns`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt
import shapely

from csc.config import FusionConfig
from csc.fusion import clusters as cl
from csc.fusion import ground as gr
from csc.fusion.camera import CameraModel, project_points
from csc.fusion.classify import Matches, MatchThresholds, check_bounds, classify_polygons
from csc.fusion.extrinsics import apply
from csc.fusion.hulls import concave_hulls
from csc.tables import PEDESTRIANS, SCHEMAS

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

PEDESTRIAN_COLUMNS = tuple(c for c in SCHEMAS[PEDESTRIANS].names if not c.startswith("frame_"))
"""The `pedestrians.parquet` columns (csc.tables) a scan's matches give; extraction adds the
frame's `frame_t` and `frame_index`, the sanity check `zscore` and `sane`.

`box_cut`: the person box touches the image's top or bottom edge, so its height is only a
lower bound of the person's (the sanity check judges such a box one-sided).
"""


class PointLabel(IntEnum):
    """Labels of points that belong to no cluster (clusters are 0, 1, ...)."""

    NOISE = -1  # an obstacle point of a cluster with too few points
    GROUND = -2
    HIGH = -3  # higher above the ground than max_height_m
    DROPPED = -4  # a self-return, beyond max_range_m, or not finite


@dataclass(frozen=True, slots=True, eq=False)
class Objects:
    """The camera-independent 3D detection of one scan, in base_link.

    `label` has one entry per input point: its cluster id or a `PointLabel`; `clustered`
    the indices of the points with a cluster id; `sensor_origin_m` the lidar's position.
    `hulls` maps
    cluster ids to ground-plane hulls (all clusters with `all_hulls`, else filled in by
    `fuse_camera` for the matched ones).
    """

    points_base: F64
    label: I64
    ground_z_m: F64
    clustered: I64
    clusters: cl.Clusters
    hulls: dict[int, shapely.Geometry]
    sensor_origin_m: F64


def remove_self_and_far(points_base: F64, config: FusionConfig) -> npt.NDArray[np.bool_]:
    """Mask of the points (base_link, m) outside the vehicle's own box and within `max_range_m`."""
    return gr.keep_mask(
        points_base,
        self_box_min_m=config.self_box_min_m,
        self_box_max_m=config.self_box_max_m,
        max_range_m=config.max_range_m,
    )


def remove_ground(
    points_base: F64, config: FusionConfig, *, valid: npt.NDArray[np.bool_] | None = None
) -> tuple[F64, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Each point's local ground height, and which points are obstacles and which too high.

    Only `valid` points (default: all) are considered; the others are neither.
    """
    gz = gr.ground_z(
        points_base,
        valid=valid,
        cell_m=config.ground_cell_m,
        window_cells=config.ground_window_cells,
        max_slope=config.ground_max_slope,
        extent_m=config.max_range_m,
    )
    height = points_base[:, 2] - gz
    high = height > config.max_height_m
    obstacle = (height > config.ground_height_m) & ~high
    if valid is not None:
        obstacle &= valid
        high &= valid
    return gz, obstacle, high


def detect_objects(
    points_xyz_lidar: npt.ArrayLike, *, lidar_to_base: F64, config: FusionConfig
) -> Objects:
    """Self-returns and ground removed, the rest clustered; hulls if `all_hulls`."""
    pts = apply(lidar_to_base, points_xyz_lidar)
    kept = remove_self_and_far(pts, config)
    ground_z, obstacle, high = remove_ground(pts, config, valid=kept)
    label = np.where(kept, PointLabel.GROUND, PointLabel.DROPPED).astype(np.int64)
    label[high] = PointLabel.HIGH
    obs = np.flatnonzero(obstacle)
    xy = pts[obs, :2]
    label[obs] = cl.label_points(
        xy, cell_m=config.cluster_cell_m, min_points=config.cluster_min_points
    )
    clusters = cl.summarise(pts[obs], label[obs], ground_z[obs])
    hulls: dict[int, shapely.Geometry] = {}
    if config.all_hulls:
        hulls = concave_hulls(xy, label[obs], clusters.ids, ratio=config.hull_ratio)
    clustered = obs[label[obs] >= 0]
    return Objects(
        points_base=pts,
        label=label,
        ground_z_m=ground_z,
        clustered=clustered,
        clusters=clusters,
        hulls=hulls,
        sensor_origin_m=np.asarray(lidar_to_base, dtype=np.float64)[:3, 3].copy(),
    )


@dataclass(frozen=True, slots=True, eq=False)
class ScanFusion:
    """A scan fused with one camera's person boxes.

    `cloud` is the XYZUV cloud of the clustered points that project into the image (xyz in
    base_link, u, v in pixels) and `cloud_label` their cluster ids. `matches` holds the
    validated boxes that passed the in-bounds check, `rejected` those that did not.
    """

    objects: Objects
    cloud: F64
    cloud_label: I64
    matches: Matches
    rejected: Matches
    n_boxes: int

    @property
    def clusters(self) -> cl.Clusters:
        """The scan's clusters (camera-independent, from `objects`)."""
        return self.objects.clusters


def fuse_camera(
    objects: Objects,
    boxes_xyxy: npt.ArrayLike,
    *,
    camera: CameraModel,
    base_to_camera: F64,
    config: FusionConfig,
) -> ScanFusion:
    """Project the clustered points, validate each person box, check its bounds."""
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    clustered = objects.clustered
    proj = project_points(
        objects.points_base[clustered],
        camera=camera,
        to_camera=base_to_camera,
        min_depth_m=config.min_depth_m,
    )
    index = clustered[proj.index]
    xyz, labels = objects.points_base[index], objects.label[index]
    found = classify_polygons(
        boxes,
        uv=proj.uv,
        labels=labels,
        points_base=xyz,
        clusters=objects.clusters,
        thresholds=MatchThresholds.of(config),
        camera=camera,
        base_to_camera=base_to_camera,
        sensor_origin_m=objects.sensor_origin_m,
    )
    found = check_bounds(
        found,
        boxes,
        camera=camera,
        base_to_camera=base_to_camera,
        min_height_m=config.person_min_height_m,
        max_height_m=config.person_max_height_m,
        tolerance=config.box_height_tolerance,
    )
    missing = np.setdiff1d(found.cluster_id, list(objects.hulls))
    if missing.size:
        objects.hulls.update(
            concave_hulls(
                objects.points_base[clustered, :2],
                objects.label[clustered],
                missing,
                ratio=config.hull_ratio,
            )
        )
    return ScanFusion(
        objects=objects,
        cloud=np.column_stack([xyz, proj.uv]),
        cloud_label=labels,
        matches=found.take(found.in_bounds),
        rejected=found.take(~found.in_bounds),
        n_boxes=len(boxes),
    )


def pedestrian_columns(matches: Matches, *, t_s: float, camera: str) -> dict[str, npt.ArrayLike]:
    """One scan's matches for one camera as `pedestrians.parquet` columns (PEDESTRIAN_COLUMNS):
    arrays of one value a match, `t` and `camera` scalars."""
    pos = matches.position_m
    columns: dict[str, npt.ArrayLike] = {
        "t": t_s,
        "camera": camera,
        "x": pos[:, 0],
        "y": pos[:, 1],
        "z": pos[:, 2],
        "range": matches.range_m,
        "box_height_px": matches.box_height_px,
        "overlap": matches.overlap,
        "mode": matches.mode,
        "cluster_id": matches.cluster_id,
        "box_id": matches.box_id,
        "n_points": matches.n_points,
        "camera_range_m": matches.camera_range_m,
        "box_cut": matches.box_cut,
    }
    return {name: columns[name] for name in PEDESTRIAN_COLUMNS}
