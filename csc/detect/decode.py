"""YOLO box decoding with the cfg's anchors, and non-maximum suppression.

For a head of A anchors on an H x W grid, channel block a of cell (row, col) holds
tx, ty, tw, th, objectness and one logit per class. As in Darknet (and OpenCV):
cx = (col + s*sigmoid(tx) - (s-1)/2) / W, cy likewise over H (s = scale_x_y, 1 in
YOLOv3), w = exp(tw) * anchor_w / net_width, h = exp(th) * anchor_h / net_height, all
relative to the network input; a class score is sigmoid(obj) * sigmoid(class logit).
Rows come out in OpenCV's order: head, then row, column, anchor.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from csc.detect.cfg import YoloSpec


def decode_head(raw: Tensor, spec: YoloSpec, *, net_height: int, net_width: int) -> Tensor:
    """(B, A*(5+C), H, W) raw head -> (B, H*W*A, 5+C) float32 rows:
    cx, cy, w, h (fractions of the input), sigmoid(obj), sigmoid(class logits)."""
    batch, _, height, width = raw.shape
    n_anchors = len(spec.anchors)
    p = raw.float().view(batch, n_anchors, 5 + spec.classes, height, width)
    p = p.permute(0, 3, 4, 1, 2)  # B, H, W, A, 5+C
    rows = torch.arange(height, device=raw.device, dtype=torch.float32).view(1, height, 1, 1)
    cols = torch.arange(width, device=raw.device, dtype=torch.float32).view(1, 1, width, 1)
    anchors = torch.tensor(spec.anchors, device=raw.device, dtype=torch.float32)
    s = spec.scale_x_y
    xy = torch.sigmoid(p[..., 0:2]) * s - (s - 1) / 2
    cx = (xy[..., 0] + cols) / width
    cy = (xy[..., 1] + rows) / height
    w = torch.exp(p[..., 2]) * anchors[:, 0] / net_width
    h = torch.exp(p[..., 3]) * anchors[:, 1] / net_height
    rest = torch.sigmoid(p[..., 4:])
    out = torch.cat([torch.stack([cx, cy, w, h], dim=-1), rest], dim=-1)
    return out.reshape(batch, height * width * n_anchors, 5 + spec.classes)


def iou_matrix(a: NDArray[np.float32], b: NDArray[np.float32]) -> NDArray[np.float32]:
    """Pairwise IoU of (n, 4) and (m, 4) x1, y1, x2, y2 boxes."""
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=-1)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=-1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=-1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0).astype(np.float32)


def nms(
    boxes_xyxy: NDArray[np.float32], scores: NDArray[np.float32], *, iou_threshold: float
) -> NDArray[np.intp]:
    """Greedy NMS (as OpenCV's NMSBoxes): indices kept, best score first; a box is dropped
    when its IoU with a kept box exceeds IOU_THRESHOLD."""
    order = np.argsort(-scores, kind="stable")
    if order.size <= 1:
        return order
    iou = iou_matrix(boxes_xyxy[order], boxes_xyxy[order])
    keep = np.ones(order.size, dtype=bool)
    for i in range(order.size):
        if keep[i]:
            keep[i + 1 :] &= iou[i, i + 1 :] <= iou_threshold
    return order[keep]
