"""YOLO box decoding and NMS against their documented formulas, with known answers (what
`make mutate` found unpinned): Darknet's decode on a small head, row order, IoU of
touching, empty and inverted boxes, NMS's threshold and greedy order."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from csc.detect.cfg import YoloSpec
from csc.detect.decode import decode_head, iou_matrix, nms


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


@pytest.mark.parametrize("scale_x_y", [1.0, 1.2])
def test_decode_head_is_darknets_formula_in_opencvs_row_order(scale_x_y: float) -> None:
    anchors = ((10.0, 14.0), (23.0, 27.0))
    spec = YoloSpec(anchors=anchors, classes=2, scale_x_y=scale_x_y)
    n_a, n_c, height, width, net_h, net_w = 2, 2, 2, 3, 64, 96
    raw = torch.linspace(-2.0, 2.0, 2 * n_a * (5 + n_c) * height * width).reshape(
        2, n_a * (5 + n_c), height, width
    )
    got = decode_head(raw, spec, net_height=net_h, net_width=net_w)
    assert got.shape == (2, height * width * n_a, 5 + n_c) and got.dtype == torch.float32
    s = scale_x_y
    for b in range(2):
        i = 0
        for row in range(height):  # head, then row, column, anchor
            for col in range(width):
                for a in range(n_a):
                    t = [float(raw[b, a * (5 + n_c) + k, row, col]) for k in range(5 + n_c)]
                    want = [
                        (col + s * _sigmoid(t[0]) - (s - 1) / 2) / width,
                        (row + s * _sigmoid(t[1]) - (s - 1) / 2) / height,
                        math.exp(t[2]) * anchors[a][0] / net_w,
                        math.exp(t[3]) * anchors[a][1] / net_h,
                        *(_sigmoid(x) for x in t[4:]),
                    ]
                    assert got[b, i].tolist() == pytest.approx(want, rel=1e-5, abs=1e-6)
                    i += 1


def test_iou_of_known_boxes() -> None:
    a = np.array([[0, 0, 2, 1], [0, 0, 1, 1], [5, 5, 5, 9], [3, 3, 1, 1]], np.float32)
    b = np.array([[0, 0, 1, 1], [1, 0, 2, 1], [0, 0, 2, 2]], np.float32)
    want = [
        [0.5, 0.5, 0.5],  # 2 x 1 against halves of it, and inside a 2 x 2
        [1.0, 0.0, 0.25],  # touching along an edge: no overlap
        [0.0, 0.0, 0.0],  # a box of no area
        [0.0, 0.0, 0.0],  # an inverted box has no area either
    ]
    assert iou_matrix(a, b) == pytest.approx(np.array(want))
    assert iou_matrix(a, b).dtype == np.float32


def test_nms_drops_only_above_the_threshold_and_only_for_kept_boxes() -> None:
    boxes = np.array([[0, 0, 2, 1], [0, 0, 1, 1], [1, 0, 3, 1], [10, 10, 11, 11]], np.float32)
    scores = np.array([0.9, 0.8, 0.7, 0.7], np.float32)
    # box 1's IoU with box 0 is exactly 0.5: kept at 0.5, dropped below it
    assert nms(boxes, scores, iou_threshold=0.5).tolist() == [0, 1, 2, 3]
    # 0.4: box 1 is dropped (0.5 with box 0); box 2 (1/3 with box 0) is kept
    assert nms(boxes, scores, iou_threshold=0.4).tolist() == [0, 2, 3]
    # 0.3: box 2 goes too; equal scores keep their order
    assert nms(boxes, scores, iou_threshold=0.3).tolist() == [0, 3]


def test_nms_a_box_dropped_drops_nothing() -> None:
    # 0 is best; 1 overlaps 0 (0.6: dropped); 2 overlaps 1 (1/3) more than 0 (1/7): kept
    boxes = np.array([[0, 0, 4, 1], [1, 0, 5, 1], [3, 0, 7, 1]], np.float32)
    scores = np.array([0.9, 0.8, 0.7], np.float32)
    assert nms(boxes, scores, iou_threshold=0.2).tolist() == [0, 2]
    assert nms(boxes[:1], scores[:1], iou_threshold=0.1).tolist() == [0]


def test_decode_head_runs_on_the_inputs_device() -> None:
    # every tensor it makes follows the input's device (here torch's shape-only device)
    spec = YoloSpec(anchors=((10.0, 14.0), (23.0, 27.0)), classes=2, scale_x_y=1.0)
    raw = torch.zeros(1, 2 * 7, 2, 3, device="meta")
    out = decode_head(raw, spec, net_height=64, net_width=96)
    assert out.device.type == "meta" and out.shape == (1, 12, 7)


def test_iou_of_boxes_away_from_the_origin_and_smaller_than_a_pixel() -> None:
    a = np.array([[10, 20, 12, 20.5], [3, 3, 3.5, 3.5], [7, 7, 7, 8]], np.float32)
    b = np.array([[11, 20, 13, 20.5], [3.25, 3, 3.75, 3.5], [7, 7, 8, 7]], np.float32)
    # 2 x 0.5 boxes overlapping by 1 x 0.5: 0.5 / 1.5; half-pixel boxes by a quarter
    # pixel: 0.125 / 0.375; two boxes of no area: no overlap (0, not NaN)
    assert np.diag(iou_matrix(a, b)).tolist() == pytest.approx([1 / 3, 1 / 3, 0.0])


def test_nms_of_two_boxes_and_of_equal_scores() -> None:
    two = np.array([[0, 0, 2, 1], [0, 0, 1.9, 1]], np.float32)
    assert nms(two, np.array([0.5, 0.9], np.float32), iou_threshold=0.5).tolist() == [1]
    # 40 disjoint boxes, scores in three levels: best first, equal scores in input order
    rng = np.random.default_rng(0)
    scores = rng.choice(np.array([0.5, 0.7, 0.9], np.float32), 40)
    x = np.arange(40, dtype=np.float32) * 10
    boxes = np.column_stack([x, np.zeros(40), x + 5, np.full(40, 5)]).astype(np.float32)
    want = sorted(range(40), key=lambda i: (-scores[i], i))
    assert nms(boxes, scores, iou_threshold=0.5).tolist() == want
