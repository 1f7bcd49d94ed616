"""The detector on the real YOLOv3-tiny COCO weights and real photos, against OpenCV 4.

OpenCV's `cv2.dnn.readNetFromDarknet` is the independent reference: the same weights, the
same photos, its own preprocessing (`blobFromImage`) and NMS (`NMSBoxes`).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F  # noqa: N812
from numpy.typing import NDArray

from csc.assets import asset_path, is_fetched
from csc.config import DetectorConfig
from csc.detect import Detections, Detector, darknet, load_detector
from csc.detect import detector as detector_mod
from csc.detect.capability import (
    CpuInfo,
    cpu_info,
    native_bf16,
    onednn_ops,
    packed_conv_problem,
    parse_cpuinfo,
)
from csc.detect.cfg import MaxpoolSpec
from csc.detect.darknet import maxpool, onednn_available
from csc.detect.decode import iou_matrix, nms
from csc.detect.detector import bf16_choice
from csc.detect.preprocess import read_image
from csc.errors import DetectorError

F32 = NDArray[np.float32]
PHOTOS = ("bus.jpg", "person.jpg")
# person.jpg is optional (Debian's darknet package): its tests skip where it is not fetched
needs_person_jpg = pytest.mark.skipif(
    not is_fetched("person.jpg"),
    reason="person.jpg not fetched (optional: Debian package darknet, needs apt-get)",
)

# OpenCV 4.14 DNN, yolov3-tiny at 416, score >= 0.25, NMS 0.45: x1, y1, x2, y2, score
BUS_PERSONS = np.array(
    [
        [41.83, 385.47, 223.24, 915.71, 0.9841],
        [222.39, 397.89, 350.69, 848.10, 0.9638],
        [704.60, 357.37, 802.14, 878.82, 0.6982],
    ]
)


def opencv_rows(cfg: Path, weights: Path, image: NDArray[np.uint8], size_px: int) -> F32:
    """OpenCV DNN's output rows for IMAGE: cx, cy, w, h, obj, obj * class (all heads)."""
    net = cv2.dnn.readNetFromDarknet(str(cfg), str(weights))
    blob = cv2.dnn.blobFromImage(image, 1 / 255, (size_px, size_px), swapRB=True, crop=False)
    net.setInput(blob)
    return np.concatenate(net.forward(net.getUnconnectedOutLayersNames())).astype(np.float32)


def opencv_persons(
    rows: F32, shape: tuple[int, ...], *, score: float = 0.25, iou: float = 0.45
) -> tuple[F32, F32]:
    """The usual OpenCV post-processing: person score, NMSBoxes, boxes clipped to the image."""
    height, width = shape[:2]
    scores = rows[:, 5]
    cand = scores >= score
    cx, cy = rows[cand, 0] * width, rows[cand, 1] * height
    w, h = rows[cand, 2] * width, rows[cand, 3] * height
    xywh = np.stack([cx - w / 2, cy - h / 2, w, h], axis=1)
    keep = np.asarray(cv2.dnn.NMSBoxes(xywh.tolist(), scores[cand].tolist(), score, iou))
    keep = keep.reshape(-1)
    boxes = np.concatenate([xywh[keep, :2], xywh[keep, :2] + xywh[keep, 2:]], axis=1)
    boxes[:, 0::2] = boxes[:, 0::2].clip(0, width)
    boxes[:, 1::2] = boxes[:, 1::2].clip(0, height)
    order = np.argsort(-scores[cand][keep])
    return boxes[order].astype(np.float32), scores[cand][keep][order]


def assert_matches(
    found: Detections, boxes: F32, scores: F32, *, min_iou: float, score_tol: float
) -> None:
    """Same count; each box has its own counterpart of IoU >= MIN_IOU, score within TOL."""
    assert len(found) == len(scores), (found, boxes, scores)
    iou = iou_matrix(found.boxes_xyxy, boxes.astype(np.float32))
    close = np.abs(found.scores[:, None] - scores[None, :]) <= score_tol
    free = np.ones(len(scores), dtype=bool)
    for i in range(len(found)):
        ok = (iou[i] >= min_iou) & close[i] & free
        assert ok.any(), f"box {found.boxes_xyxy[i]} ({found.scores[i]:.3f}) has no counterpart"
        j = int(np.argmax(np.where(ok, iou[i], -1)))
        free[j] = False


@pytest.fixture(scope="module")
def detector() -> Detector:
    return load_detector(DetectorConfig(input_size=416))  # the OpenCV references are at 416


@pytest.fixture(scope="module")
def photos() -> dict[str, NDArray[np.uint8]]:
    return {name: read_image(asset_path(name)) for name in PHOTOS if is_fetched(name)}


@pytest.mark.parametrize("name", ["bus.jpg", pytest.param("person.jpg", marks=needs_person_jpg)])
def test_same_persons_as_opencv(
    detector: Detector, photos: dict[str, NDArray[np.uint8]], name: str
) -> None:
    image = photos[name]
    rows = opencv_rows(asset_path("yolov3-tiny.cfg"), asset_path("yolov3-tiny.weights"), image, 416)
    boxes, scores = opencv_persons(rows, image.shape)
    assert len(scores) >= 1
    (found,) = detector.detect([image])
    assert_matches(found, boxes, scores, min_iou=0.95, score_tol=0.02)


def test_raw_outputs_equal_opencv(detector: Detector, photos: dict[str, NDArray[np.uint8]]) -> None:
    """Before any threshold: every anchor's box, objectness and class score."""
    image = photos["bus.jpg"]
    rows = opencv_rows(asset_path("yolov3-tiny.cfg"), asset_path("yolov3-tiny.weights"), image, 416)
    ours = detector.raw_outputs([image])[0]
    assert ours.shape == rows.shape == (2535, 85)
    np.testing.assert_allclose(ours[:, :5], rows[:, :5], atol=2e-4)
    # OpenCV zeroes class scores <= its yolo `thresh` (0.2); compare away from that edge
    edge = np.abs(ours[:, 5:] - 0.2) < 1e-3
    clipped = np.where(ours[:, 5:] > 0.2, ours[:, 5:], 0)
    np.testing.assert_allclose(clipped[~edge], rows[:, 5:][~edge], atol=2e-4)


def test_known_answer_bus(detector: Detector, photos: dict[str, NDArray[np.uint8]]) -> None:
    """The three clearly visible people of bus.jpg: boxes and scores (OpenCV 4 reference)."""
    (found,) = detector.detect([photos["bus.jpg"]])
    assert len(found) == 3
    np.testing.assert_allclose(found.boxes_xyxy, BUS_PERSONS[:, :4], atol=2.0)
    np.testing.assert_allclose(found.scores, BUS_PERSONS[:, 4], atol=0.01)
    assert (found.class_ids == 0).all()
    assert found.boxes_xyxy.dtype == np.float32 and found.scores.dtype == np.float32


def test_batches_give_the_per_frame_answers(photos: dict[str, NDArray[np.uint8]]) -> None:
    """Frames of different sizes, batched by batch_size (with a short last batch)."""
    bus = photos["bus.jpg"]
    frames = [bus, np.ascontiguousarray(bus[200:, ::-1]), bus[:540, :405]]
    batched = load_detector(DetectorConfig(input_size=416, batch_size=2)).detect(frames)
    single = load_detector(DetectorConfig(input_size=416, batch_size=1))
    assert len(batched) == 3
    for frame, got in zip(frames, batched, strict=True):
        (want,) = single.detect([frame])
        np.testing.assert_allclose(got.boxes_xyxy, want.boxes_xyxy, atol=0.05)
        np.testing.assert_allclose(got.scores, want.scores, atol=1e-4)
    assert load_detector(DetectorConfig(input_size=416)).detect([]) == []


@pytest.mark.parametrize(
    ("channels_last", "pack"), [(False, True), (True, False)], ids=["nchw", "eager-nhwc"]
)
def test_eager_torch_gives_the_packed_answer(
    detector: Detector, photos: dict[str, NDArray[np.uint8]], channels_last: bool, pack: bool
) -> None:
    """The default (oneDNN packed, fused convs on channels_last) against plain torch."""
    assert detector.packed == onednn_available()
    eager = load_detector(DetectorConfig(input_size=416, channels_last=channels_last), pack=pack)
    assert not eager.packed
    for image in photos.values():
        (want,) = detector.detect([image])
        (got,) = eager.detect([image])
        np.testing.assert_allclose(got.boxes_xyxy, want.boxes_xyxy, atol=0.05)
        np.testing.assert_allclose(got.scores, want.scores, atol=1e-4)


@pytest.mark.parametrize("pack", [True, False], ids=["onednn-packed", "eager-autocast"])
def test_bf16_keeps_count_and_boxes(
    detector: Detector, photos: dict[str, NDArray[np.uint8]], pack: bool
) -> None:
    """bf16 (forced, so it runs on any CPU) finds fp32's persons on each path this CPU has."""
    if pack and not onednn_available(torch.bfloat16):
        pytest.skip(f"oneDNN packed bf16 does not run here: {packed_conv_problem(torch.bfloat16)}")
    bf16 = load_detector(DetectorConfig(input_size=416, bf16="force"), pack=pack)
    assert bf16.bf16
    assert bf16.packed == (pack and onednn_available(torch.bfloat16))  # the probe's choice
    for image in photos.values():
        (want,) = detector.detect([image])
        (got,) = bf16.detect([image])
        assert_matches(got, want.boxes_xyxy, want.scores, min_iou=0.9, score_tol=0.05)


def test_packed_path_follows_the_probe_and_falls_back_to_eager_torch(
    detector: Detector, photos: dict[str, NDArray[np.uint8]], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where the probe says oneDNN's packed convolutions cannot run (forced here, so the
    fallback runs on every CPU), the detector runs eager torch, says why in its path, and
    finds the same persons."""
    assert detector.packed == onednn_available()
    monkeypatch.setattr(darknet, "packed_conv_problem", lambda _dtype: "no oneDNN on this CPU")
    eager = load_detector(DetectorConfig(input_size=416))
    assert not eager.packed
    assert eager.path == "eager torch (oneDNN packed: no oneDNN on this CPU), fp32"
    for image in photos.values():
        (want,) = detector.detect([image])
        (got,) = eager.detect([image])
        np.testing.assert_allclose(got.boxes_xyxy, want.boxes_xyxy, atol=0.05)
        np.testing.assert_allclose(got.scores, want.scores, atol=1e-4)


AMD_AVX2 = CpuInfo("AMD EPYC", frozenset({"sse4_2", "avx", "avx2", "fma"}))
XEON_AMX = CpuInfo(
    "Intel(R) Xeon(R) Platinum 8480+", frozenset({"avx2", "avx512f", "avx512_bf16", "amx_bf16"})
)


@pytest.mark.parametrize(
    ("setting", "cpu", "device", "want_bf16", "note"),
    [
        (False, XEON_AMX, "cpu", False, False),
        (True, XEON_AMX, "cpu", True, False),
        (True, AMD_AVX2, "cpu", False, True),
        ("force", AMD_AVX2, "cpu", True, False),
        (True, AMD_AVX2, "cuda", True, False),
    ],
    ids=["off", "amx", "avx2-declines", "avx2-forced", "cuda"],
)
def test_bf16_only_where_it_pays(
    monkeypatch: pytest.MonkeyPatch,
    *,
    setting: bool | str,
    cpu: CpuInfo,
    device: str,
    want_bf16: bool,
    note: bool,
) -> None:
    monkeypatch.setattr(detector_mod, "cpu_info", lambda: cpu)
    bf16, said = bf16_choice(setting, torch.device(device))
    assert bf16 == want_bf16
    assert (said is not None) == note
    if said is not None:
        assert "AMD EPYC" in said and "running fp32" in said and '"force"' in said


def test_a_cpu_without_native_bf16_runs_fp32_when_bf16_is_asked(
    photos: dict[str, NDArray[np.uint8]],
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
) -> None:
    monkeypatch.setattr(detector_mod, "cpu_info", lambda: AMD_AVX2)
    detector_mod._say_once.cache_clear()  # said once a process: maybe by an earlier test
    with caplog.at_level("WARNING", logger="csc.detect.detector"):
        declined = load_detector(DetectorConfig(input_size=416, bf16=True))
    assert not declined.bf16
    assert declined.path.endswith("fp32; " + str(declined.bf16_note))
    assert declined.network.input_dtype == torch.float32
    assert [r.message for r in caplog.records] == [declined.bf16_note]  # one line


@pytest.mark.parametrize(
    ("text", "model", "native"),
    [
        (
            "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu avx avx2 fma\n",
            "AMD EPYC",
            False,
        ),
        (
            "model name\t: Intel Xeon\nflags\t: avx512f avx512bw amx_bf16 amx_tile\n",
            "Intel Xeon",
            True,
        ),
        ("processor\t: 0\nFeatures\t: fp asimd bf16 i8mm\nCPU part\t: 0xd40\n", None, True),
    ],
    ids=["amd-avx2", "xeon-amx", "arm-neoverse"],
)
def test_cpu_flags_from_proc_cpuinfo(text: str, model: str | None, native: bool) -> None:
    info = parse_cpuinfo(text)
    if model is not None:
        assert info.model == model
    assert native_bf16(info) == native


def test_the_probe_matches_what_this_cpu_runs() -> None:
    """fp32 packed convolutions run wherever torch has oneDNN; bf16 ones only where the CPU
    can (avx512bw/vl/dq or avx_ne_convert): on an AVX2-only CPU the probe says no."""
    cpu = cpu_info()
    if onednn_ops():
        assert packed_conv_problem(torch.float32) is None
    runs_bf16 = "avx_ne_convert" in cpu.flags or {"avx512bw", "avx512vl", "avx512dq"} <= cpu.flags
    if cpu.flags and {"avx2"} <= cpu.flags and not runs_bf16:
        assert packed_conv_problem(torch.bfloat16) is not None


def test_letterbox_maps_boxes_back_to_the_image(
    detector: Detector, photos: dict[str, NDArray[np.uint8]]
) -> None:
    """Letterboxing bus.jpg (810x1080) is a plain resize of it centred on a gray
    1080x1080 square: the same persons, 135 px to the left."""
    image = photos["bus.jpg"]
    square = np.full((1080, 1080, 3), 128, np.uint8)
    square[:, 135:945] = image
    (want,) = detector.detect([square])
    (got,) = load_detector(DetectorConfig(input_size=416, letterbox=True)).detect([image])
    shifted = want.boxes_xyxy - np.array([135, 0, 135, 0], np.float32)
    assert len(got) >= 2
    assert_matches(got, shifted.clip(0, 1080), want.scores, min_iou=0.95, score_tol=0.03)


@needs_person_jpg
def test_gray_and_bgra_frames_are_converted(
    detector: Detector, photos: dict[str, NDArray[np.uint8]]
) -> None:
    image = photos["person.jpg"]
    gray = np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    bgra = np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2BGRA), dtype=np.uint8)
    (from_gray,), (from_bgra,) = detector.detect([gray]), detector.detect([bgra])
    assert len(from_gray) >= 1
    assert len(from_bgra) == 1


@needs_person_jpg
def test_more_classes_on_request(photos: dict[str, NDArray[np.uint8]]) -> None:
    """person.jpg also holds a dog and a horse (a `sheep` to YOLOv3-tiny)."""
    multi = load_detector(DetectorConfig(input_size=416, classes=["person", "dog", "sheep"]))
    (found,) = multi.detect([photos["person.jpg"]])
    names = [multi.class_names[i] for i in found.class_ids]
    assert sorted(set(names)) == ["dog", "person", "sheep"]
    assert names[0] == "person" and (np.diff(found.scores) <= 0).all()


def test_nms_drops_overlaps_keeps_order() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [20, 20, 30, 30], [0, 0, 10, 9]], np.float32)
    scores = np.array([0.5, 0.9, 0.7, 0.3], np.float32)
    assert nms(boxes, scores, iou_threshold=0.45).tolist() == [1, 2]
    assert nms(boxes, scores, iou_threshold=0.95).tolist() == [1, 2, 0, 3]
    assert nms(boxes[:0], scores[:0], iou_threshold=0.45).tolist() == []


def test_unreadable_image_is_one_clear_line(tmp_path: Path) -> None:
    bad = tmp_path / "frame.jpg"
    bad.write_bytes(b"\xff\xd8 not really a jpeg")
    with pytest.raises(DetectorError, match=r"frame\.jpg: cannot read the image"):
        read_image(bad)
    with pytest.raises(DetectorError, match=r"missing\.jpg: image not found"):
        read_image(tmp_path / "missing.jpg")


def test_bad_frames_are_clear_errors(detector: Detector) -> None:
    with pytest.raises(DetectorError, match="frame 1: expected a uint8"):
        detector.detect([np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8, 3), np.float32)])
    with pytest.raises(DetectorError, match=r"frame 0: expected an \(H, W, 3\)"):
        detector.detect([np.zeros((8, 8, 5), np.uint8)])


def test_model_choice_errors(tmp_path: Path) -> None:
    with pytest.raises(DetectorError, match="needs your own weights: pass --weights"):
        load_detector(DetectorConfig(input_size=416, model="yolov3"))
    with pytest.raises(DetectorError, match="'unicorn' is not among the model's classes"):
        load_detector(DetectorConfig(input_size=416, classes=["unicorn"]))
    names = tmp_path / "two.names"
    names.write_text("person\nbike\n")
    with pytest.raises(DetectorError, match=r"80 classes but .*two\.names lists 2"):
        load_detector(DetectorConfig(input_size=416), names=names)


def test_cuda_without_gpu_is_a_clear_error() -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    with pytest.raises(DetectorError, match="sees no CUDA GPU; use --device cpu"):
        load_detector(dataclasses.replace(DetectorConfig(input_size=416), device="cuda"))


@functools.lru_cache(maxsize=1)
def _footage_people() -> tuple[tuple[NDArray[np.uint8], list[tuple[int, int, int, int]]], ...]:
    """Frames of vtest.avi and the boxes of their lone, whole people (the sprites' rule)."""
    from csc.synth import sprites

    frames = sprites.read_footage(asset_path(sprites.FOOTAGE))
    background = sprites.footage_background(frames)
    picks = range(100, len(frames), 100)
    return tuple((frames[k], sprites.lone_people(frames[k], background)) for k in picks)


@pytest.mark.parametrize(("cfg_fix", "ratio_range"), [(True, (0.85, 1.2)), (False, (0.3, 0.65))])
def test_boxes_span_whole_people_with_the_trained_anchor_masks(
    tmp_path: Path, cfg_fix: bool, ratio_range: tuple[float, float]
) -> None:
    """Real walkers of OpenCV's footage, their silhouettes from a background model.

    With the masks the released weights were trained on (`mask = 1,2,3`, the fetched cfg
    as csc stores it) a box is as tall as the person; with the later copies' `0,1,2` it
    covers about half of them, centred on the torso (OpenCV's DNN agrees: same cfg).
    """
    from csc.detect.cfg import trained_tiny_masks

    cfg = asset_path("yolov3-tiny.cfg")
    if not cfg_fix:
        text = cfg.read_bytes()
        assert trained_tiny_masks(text.replace(b"1,2,3", b"0,1,2")) == text
        cfg = tmp_path / "corrected.cfg"
        cfg.write_bytes(text.replace(b"mask = 1,2,3", b"mask = 0,1,2"))
    net = load_detector(DetectorConfig(input_size=416), cfg=cfg)
    ratios = []
    for frame, people in _footage_people():
        (found,) = net.detect([frame])
        for x1, y1, x2, y2 in people:
            truth = np.array([[x1, y1, x2, y2]], dtype=np.float32)
            iou = iou_matrix(found.boxes_xyxy, truth)[:, 0] if len(found) else np.zeros(0)
            inside = (found.boxes_xyxy[:, 0] >= x1 - 4) & (found.boxes_xyxy[:, 2] <= x2 + 4)
            cands = np.flatnonzero(inside | (iou > 0.3))
            if cands.size:
                best = cands[np.argmax(iou[cands])]
                b = found.boxes_xyxy[best]
                ratios.append(float(b[3] - b[1]) / (y2 - y1))
    assert len(ratios) >= 8
    lo, hi = ratio_range
    assert lo <= float(np.median(ratios)) <= hi, ratios


@pytest.mark.parametrize("shape", [(1, 16, 32, 48), (2, 8, 13, 13), (1, 4, 7, 9), (1, 3, 8, 5)])
@pytest.mark.parametrize(
    "spec",
    [
        MaxpoolSpec(2, 2, 0),
        MaxpoolSpec(2, 2, 1),  # YOLOv3-tiny's: Darknet's default padding, size - 1
        MaxpoolSpec(2, 1, 1),
        MaxpoolSpec(3, 1, 2),
    ],
    ids=str,
)
def test_maxpool_on_channels_last_equals_max_pool2d(
    shape: tuple[int, int, int, int], spec: MaxpoolSpec
) -> None:
    """The strided-maximum paths (NHWC) give max_pool2d's answer on Darknet's padding."""
    x = torch.randn(*shape, generator=torch.Generator().manual_seed(1))
    x[0, 0, 0, 0] = float("nan")
    before = spec.padding // 2
    padded = F.pad(x, (before, spec.padding - before) * 2, value=float("-inf"))
    want = F.max_pool2d(padded, spec.size, spec.stride)
    got = maxpool(x.contiguous(memory_format=torch.channels_last), spec)
    assert got.shape == want.shape
    assert torch.equal(torch.nan_to_num(got, nan=9.0), torch.nan_to_num(want, nan=9.0))


class _HeadsTuple(torch.nn.Module):
    """A network whose forward gives a tuple (what torch.onnx.export takes)."""

    def __init__(self, network: torch.nn.Module) -> None:
        super().__init__()
        self.network = network

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return tuple(self.network(x))


def test_onnx_export_gives_eager_torchs_heads_on_real_photos(
    photos: dict[str, NDArray[np.uint8]], tmp_path: Path
) -> None:
    """The eager network traced to ONNX (batch dynamic), run by ONNX Runtime on real photos:
    the raw heads of eager torch. The channels_last stride-1 maxpool computes into views of
    its output, which a trace drops (the export was the identity there, heads off by up to
    10): traces take max_pool2d. Eager torch still takes the strided maxima."""
    ort = pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (optional)")
    eager = load_detector(DetectorConfig(input_size=416), pack=False)
    images, _ = eager._prepare(list(photos.values()), 0)
    assert images.is_contiguous(memory_format=torch.channels_last)
    path = tmp_path / "tiny.onnx"
    batch = {0: "batch"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tracer's notes on shapes frozen as constants
        torch.onnx.export(
            _HeadsTuple(eager.network).eval(),
            (images[:1],),
            str(path),
            opset_version=17,
            dynamo=False,
            input_names=["images"],
            dynamic_axes={"images": batch},
        )
    assert not darknet.tracing()
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, {"images": images.contiguous().numpy()})
    with torch.inference_mode():
        want = eager.network(images)
    assert [g.shape for g in got] == [tuple(w.shape) for w in want]
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w.numpy(), atol=1e-3)


def test_pruned_heads_are_the_full_heads_kept_rows(detector: Detector) -> None:
    """Packed heads computing the kept classes only equal those rows of the full heads."""
    if not detector.packed:
        pytest.skip("this torch has no oneDNN packed convolutions")
    network = detector.network
    x = torch.rand(1, 3, 416, 416, generator=torch.Generator().manual_seed(2))
    x = x.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        full, kept = network(x), network(x, kept_classes=True)
    yolo = sorted(network.head_inputs)
    for head, pruned, index in zip(full, kept, yolo, strict=True):
        rows = network.head_rows(index - 1, detector.keep_class_ids.tolist())
        assert pruned.shape[1] == 3 * (5 + 1) == len(rows)
        torch.testing.assert_close(pruned, head[:, rows], rtol=1e-5, atol=1e-5)


def test_a_batch_runs_its_first_layers_frame_by_frame_and_gives_each_frames_heads() -> None:
    """At batch 8 the layers on large activations run one frame at a time (YOLOv3-tiny at
    416 px: the four up to the first output of <= 2 MB, 104 x 104 x 32 floats); the heads
    of a batch of three equal each frame's heads alone."""
    if not onednn_available():
        pytest.skip("this torch has no oneDNN packed convolutions")
    detector = load_detector(DetectorConfig(batch_size=8, input_size=416))
    network = detector.network
    assert network.stem == 4
    x = torch.rand(3, 3, 416, 416, generator=torch.Generator().manual_seed(3))
    x = x.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        batch = network(x, kept_classes=True)
        alone = [network(frame, kept_classes=True) for frame in x.split(1)]
    for k, head in enumerate(batch):
        assert head.is_contiguous(memory_format=torch.channels_last)
        torch.testing.assert_close(head, torch.cat([a[k] for a in alone]), rtol=1e-5, atol=1e-5)
