"""Camera models against OpenCV's own projections; extrinsics from /tf_static chains."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from csc.bags.records import CameraInfoRecord, TransformRecord
from csc.fusion.camera import (
    CameraModel,
    CameraModelError,
    DistortionModel,
    camera_from_info,
    project_points,
)
from csc.fusion.extrinsics import (
    BODY_TO_OPTICAL,
    TransformChainError,
    sensor_extrinsics,
    transform_between,
)

K = np.array([[1010.0, 0.0, 960.0], [0.0, 1005.0, 604.0], [0.0, 0.0, 1.0]])
FISHEYE_D = np.array([-0.052, 0.011, -0.0041, 0.0007])
PLUMB_D = np.array([-0.28, 0.07, 0.001, -0.0005, 0.0])
RATIONAL_D = np.array([0.2, -0.1, 0.001, 0.0005, 0.01, 0.25, -0.08, 0.02])


def info(model: str, d: np.ndarray) -> CameraInfoRecord:
    p = np.hstack([K, np.zeros((3, 1))])
    return CameraInfoRecord(
        0.0, 0.0, "/gmsl/A0/camera_info", "A0", "cam", 1920, 1208, model, d, K, np.eye(3), p
    )


def points_in_view(n: int, half_angle_deg: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ang = np.deg2rad(rng.uniform(0, half_angle_deg, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    dist = rng.uniform(1.0, 40.0, n)
    return (
        np.column_stack([np.sin(ang) * np.cos(phi), np.sin(ang) * np.sin(phi), np.cos(ang)])
        * dist[:, None]
    )


@pytest.mark.parametrize(
    ("model", "d", "half_angle"),
    [
        ("plumb_bob", PLUMB_D, 40.0),
        ("rational_polynomial", RATIONAL_D, 45.0),
        ("plumb_bob", np.zeros(5), 50.0),
    ],
)
def test_pinhole_matches_cv2_project_points(model: str, d: np.ndarray, half_angle: float) -> None:
    cam = camera_from_info(info(model, d))
    pts = points_in_view(2000, half_angle)
    uv, valid = cam.project(pts)
    assert valid.all()
    ref, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, d)
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)


def test_fisheye_matches_cv2_fisheye_project_points() -> None:
    cam = camera_from_info(info("equidistant", FISHEYE_D))
    assert cam.model is DistortionModel.EQUIDISTANT
    pts = points_in_view(2000, 85.0)
    uv, valid = cam.project(pts)
    assert valid.all()
    ref, _ = cv2.fisheye.projectPoints(
        pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, FISHEYE_D
    )
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)


def test_fisheye_round_trips_through_cv2_undistort() -> None:
    cam = camera_from_info(info("equidistant", FISHEYE_D))
    pts = points_in_view(500, 70.0, seed=3)
    uv, _ = cam.project(pts)
    back = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), K, FISHEYE_D).reshape(-1, 2)
    np.testing.assert_allclose(back, pts[:, :2] / pts[:, 2:], atol=1e-5)


def test_points_behind_the_camera_and_outside_the_image_are_dropped() -> None:
    cam = camera_from_info(info("equidistant", FISHEYE_D))
    pts = np.array(
        [[0.0, 0.0, 5.0], [0.0, 0.0, -5.0], [1.0, 0.5, -0.1], [50.0, 0.0, 1.0], [0.0, 0.0, 0.1]]
    )
    _, valid = cam.project(pts, min_depth_m=0.2)
    assert valid.tolist() == [True, False, False, True, False]
    proj = project_points(pts, camera=cam, to_camera=np.eye(4), min_depth_m=0.2)
    assert proj.index.tolist() == [0]  # the 88.9° point lands outside the 1920x1208 frame
    np.testing.assert_allclose(proj.uv, [[960.0, 604.0]])
    np.testing.assert_allclose(proj.xyzuv(pts), [[0.0, 0.0, 5.0, 960.0, 604.0]])


def test_pinhole_domain_stops_where_the_distortion_folds_back() -> None:
    cam = CameraModel(DistortionModel.PLUMB_BOB, K, np.array([-0.4, 0.0, 0.0, 0.0]), 1920, 1208)
    assert cam.limit == pytest.approx(np.sqrt(1 / 1.2), abs=1e-3)  # d/dr (r - 0.4 r³) = 0
    r = np.array([0.5 * cam.limit, 1.5 * cam.limit])
    _, valid = cam.project(np.column_stack([r, np.zeros(2), np.ones(2)]))
    assert valid.tolist() == [True, False]


def test_unknown_distortion_model_is_a_clear_error() -> None:
    with pytest.raises(
        CameraModelError, match=r"/gmsl/A0/camera_info: .*'kannala' is not supported"
    ):
        camera_from_info(info("kannala", FISHEYE_D))


def tf(parent: str, child: str, xyz: list[float], xyzw: list[float]) -> TransformRecord:
    return TransformRecord(0.0, 0.0, "/tf_static", parent, child, np.array(xyz), np.array(xyzw))


USYD_TF = [
    tf("base_link", "velodyne_front_link", [1.2, 0.0, 1.37], [0.0, 0.0609622, 0.0, 0.9981401]),
    tf("base_link", "gmsl_centre_link", [1.6, 0.0, 1.5], [-0.5, 0.5, -0.5, 0.5]),
]


def test_chain_lidar_to_camera_through_base_link() -> None:
    ex = sensor_extrinsics(
        USYD_TF, lidar_frame="velodyne_front_link", camera_frame="/gmsl_centre_link"
    )
    ahead_base = np.array([11.6, 0.0, 1.5, 1.0])  # 10 m straight ahead of the camera
    lidar = np.linalg.solve(ex.lidar_to_base, ahead_base)
    np.testing.assert_allclose(ex.lidar_to_camera @ lidar, [0.0, 0.0, 10.0, 1.0], atol=1e-6)
    left_base = np.array([1.6, 2.0, 1.5, 1.0])  # left of the camera: optical x is negative
    np.testing.assert_allclose(ex.base_to_camera @ left_base, [-2.0, 0.0, 0.0, 1.0], atol=1e-6)


def test_body_camera_frame_is_rotated_to_optical() -> None:
    body = [USYD_TF[0], tf("base_link", "cam_body", [1.6, 0.0, 1.5], [0.0, 0.0, 0.0, 1.0])]
    ex = sensor_extrinsics(
        body, lidar_frame="velodyne_front_link", camera_frame="cam_body", camera_frame_optical=False
    )
    optical = sensor_extrinsics(
        USYD_TF, lidar_frame="velodyne_front_link", camera_frame="gmsl_centre_link"
    )
    np.testing.assert_allclose(ex.lidar_to_camera, optical.lidar_to_camera, atol=1e-6)
    assert BODY_TO_OPTICAL[2, 0] == 1.0


def test_missing_chain_names_the_frames() -> None:
    with pytest.raises(
        TransformChainError, match=r"from 'velodyne_front_link' to 'gmsl_left_link'.*base_link"
    ):
        transform_between(USYD_TF, source="velodyne_front_link", target="gmsl_left_link")
