"""Darknet cfg and weights files, and the full YOLOv3 architecture against OpenCV 4.

No YOLOv3 weights ship in any registry, so the real `yolov3.cfg` (its input shrunk to
128 px to keep the test fast; the same 107 layers) gets generated weights written in
Darknet format, and csc and OpenCV must give the same outputs from that file.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from csc.assets import asset_path, is_fetched
from csc.config import DetectorConfig
from csc.detect import load_detector
from csc.detect.cfg import (
    ConvSpec,
    DarknetCfg,
    MaxpoolSpec,
    RouteSpec,
    ShortcutSpec,
    UpsampleSpec,
    YoloSpec,
    layer_shapes,
    parse_cfg,
)
from csc.detect.preprocess import read_image
from csc.detect.weights import (
    DarknetWeights,
    Header,
    expected_floats,
    random_weights,
    read_weights,
    write_weights,
)
from csc.errors import DetectorError
from tests.test_detect import assert_matches, opencv_persons, opencv_rows

YOLOV3_INPUT_PX = 128
# yolov3.cfg is optional (Debian's darknet package): its tests skip where it is not fetched
needs_yolov3_cfg = pytest.mark.skipif(
    not is_fetched("yolov3.cfg"),
    reason="yolov3.cfg not fetched (optional: Debian package darknet, needs apt-get)",
)


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, DarknetWeights]:
    """The stock yolov3.cfg at 128 px and generated weights for it, in Darknet format."""
    folder = tmp_path_factory.mktemp("yolov3")
    text = asset_path("yolov3.cfg").read_text()
    text = re.sub(r"^(width|height)=\d+", rf"\1={YOLOV3_INPUT_PX}", text, flags=re.M)
    cfg_path = folder / "yolov3-128.cfg"
    cfg_path.write_text(text)
    cfg = parse_cfg(cfg_path)
    weights_path = folder / "yolov3-random.weights"
    weights = random_weights(cfg, seed=3)
    write_weights(weights_path, weights, cfg)
    return cfg_path, weights_path, weights


@pytest.fixture(scope="module")
def yolov3(generated: tuple[Path, Path, DarknetWeights]) -> tuple[Path, Path]:
    return generated[0], generated[1]


def test_tiny_cfg_parses_to_its_layers() -> None:
    cfg = parse_cfg(asset_path("yolov3-tiny.cfg"))
    assert len(cfg.layers) == 24
    kinds = [type(layer).__name__ for layer in cfg.layers]
    assert kinds.count("ConvSpec") == 13 and kinds.count("MaxpoolSpec") == 6
    assert cfg.layers[11] == MaxpoolSpec(size=2, stride=1, padding=1)
    assert cfg.layers[17] == RouteSpec(layers=(13,), groups=1, group_id=0)
    assert cfg.layers[20] == RouteSpec(layers=(19, 8), groups=1, group_id=0)
    head = cfg.layers[16]
    assert head == YoloSpec(anchors=((81, 82), (135, 169), (344, 319)), classes=80, scale_x_y=1.0)
    assert cfg.layers[0] == ConvSpec(3, 16, 3, 1, 1, 1, True, "leaky")
    assert cfg.layers[15].activation == "linear"  # type: ignore[union-attr]
    assert cfg.yolo_layers == (16, 23) and cfg.classes == 80


def test_tiny_shapes_keep_13_by_13_through_the_stride_1_maxpool() -> None:
    """Darknet pads size - 1 = 1 cell right and bottom, so 13x13 stays 13x13."""
    shapes = layer_shapes(parse_cfg(asset_path("yolov3-tiny.cfg")), height=416, width=416)
    assert (shapes[10].height, shapes[11].height) == (13, 13)
    assert (shapes[16].channels, shapes[16].height) == (255, 13)
    assert (shapes[23].channels, shapes[23].height) == (255, 26)
    assert (shapes[20].channels, shapes[20].height) == (128 + 256, 26)


@needs_yolov3_cfg
def test_yolov3_cfg_parses_to_its_layers() -> None:
    cfg = parse_cfg(asset_path("yolov3.cfg"))
    assert len(cfg.layers) == 107
    assert sum(isinstance(s, ShortcutSpec) for s in cfg.layers) == 23
    assert sum(isinstance(s, UpsampleSpec) for s in cfg.layers) == 2
    assert cfg.yolo_layers == (82, 94, 106)
    assert cfg.layers[4] == ShortcutSpec(source=1, activation="linear")
    assert cfg.layers[86] == RouteSpec(layers=(85, 61), groups=1, group_id=0)
    shapes = layer_shapes(cfg, height=416, width=416)
    assert [shapes[i].height for i in cfg.yolo_layers] == [13, 26, 52]


def test_real_tiny_weights_fill_the_cfg_exactly() -> None:
    cfg = parse_cfg(asset_path("yolov3-tiny.cfg"))
    weights = read_weights(asset_path("yolov3-tiny.weights"), cfg)
    assert weights.header == Header(major=0, minor=2, revision=0, seen=32013312)
    assert expected_floats(cfg) == 8_858_734
    first = weights.layers[0]
    assert first is not None and first.weights.shape == (16, 3, 3, 3)
    assert first.rolling_variance is not None and (first.rolling_variance > 0).all()


def test_weights_round_trip_byte_for_byte(tmp_path: Path) -> None:
    cfg = parse_cfg(asset_path("yolov3-tiny.cfg"))
    original = asset_path("yolov3-tiny.weights")
    copy = tmp_path / "copy.weights"
    write_weights(copy, read_weights(original, cfg), cfg)
    assert copy.read_bytes() == original.read_bytes()


@needs_yolov3_cfg
def test_generated_yolov3_weights_round_trip(generated: tuple[Path, Path, DarknetWeights]) -> None:
    cfg_path, weights_path, want = generated
    cfg = parse_cfg(cfg_path)
    weights = read_weights(weights_path, cfg)
    for got_layer, want_layer in zip(weights.layers, want.layers, strict=True):
        if want_layer is None:
            assert got_layer is None
            continue
        assert got_layer is not None
        for got, expected in zip(got_layer.arrays(), want_layer.arrays(), strict=True):
            np.testing.assert_array_equal(got, expected)


def test_old_header_with_32_bit_seen(tmp_path: Path) -> None:
    """Weights of version 0.1 store `seen` in 4 bytes (the size check knows)."""
    cfg = parse_cfg(asset_path("yolov3-tiny.cfg"))
    weights = read_weights(asset_path("yolov3-tiny.weights"), cfg)
    old = tmp_path / "old.weights"
    write_weights(old, type(weights)(Header(0, 1, 0, 7), weights.layers), cfg)
    assert old.stat().st_size == 16 + 4 * expected_floats(cfg)
    assert read_weights(old, cfg).header == Header(0, 1, 0, 7)


@needs_yolov3_cfg
def test_full_yolov3_same_outputs_as_opencv(yolov3: tuple[Path, Path]) -> None:
    """Every anchor's decoded row of all three heads, before thresholds, and the boxes."""
    cfg_path, weights_path = yolov3
    image = read_image(asset_path("bus.jpg"))
    config = DetectorConfig(model="yolov3", input_size=YOLOV3_INPUT_PX, score_threshold=0.25)
    detector = load_detector(config, weights=weights_path, cfg=cfg_path)
    rows = opencv_rows(cfg_path, weights_path, image, YOLOV3_INPUT_PX)
    ours = detector.raw_outputs([image])[0]
    assert ours.shape == rows.shape == (3 * (4 * 4 + 8 * 8 + 16 * 16), 85)
    assert rows[:, 4].std() > 0.1  # the generated weights give varied, not flat, outputs
    np.testing.assert_allclose(ours[:, :5], rows[:, :5], rtol=1e-3, atol=1e-4)
    edge = np.abs(ours[:, 5:] - 0.2) < 1e-3  # OpenCV zeroes class scores <= 0.2
    clipped = np.where(ours[:, 5:] > 0.2, ours[:, 5:], 0)
    np.testing.assert_allclose(clipped[~edge], rows[:, 5:][~edge], atol=1e-4)
    boxes, scores = opencv_persons(rows, image.shape)
    (found,) = detector.detect([image])
    assert len(found) >= 1
    assert_matches(found, boxes, scores, min_iou=0.95, score_tol=0.02)


def _with(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "model.cfg"
    path.write_text(text)
    return path


def test_unknown_layer_type_is_one_clear_line(tmp_path: Path) -> None:
    text = asset_path("yolov3-tiny.cfg").read_text().replace("[maxpool]", "[dropout]", 1)
    line = text.splitlines().index("[dropout]") + 1
    with pytest.raises(DetectorError) as err:
        parse_cfg(_with(tmp_path, text))
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'model.cfg'}:{line}: unknown layer type [dropout]")
    assert "csc supports [convolutional], [maxpool]" in message and "\n" not in message


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (("activation=leaky", "activation=gelu"), "unknown activation 'gelu'"),
        (("filters=16", "filters=many"), r"filters = 'many': expected a number"),
        (("layers = -1, 8", "layers = -1, 30"), "reference 30 is not an earlier layer"),
        (("filters=255", "filters=256"), "the layer before gives 256 channels"),
        (("[net]", "[nett]"), "must start with a \\[net\\] section"),
    ],
)
def test_bad_cfg_values_are_clear(tmp_path: Path, edit: tuple[str, str], match: str) -> None:
    text = asset_path("yolov3-tiny.cfg").read_text().replace(*edit, 1)
    with pytest.raises(DetectorError, match=match):
        parse_cfg(_with(tmp_path, text))


def test_input_size_the_network_cannot_take() -> None:
    with pytest.raises(DetectorError, match=r"input 400x400 does not fit .* multiple of 32"):
        load_detector(DetectorConfig(input_size=400))


def test_truncated_weights_file_is_one_clear_line(tmp_path: Path) -> None:
    original = asset_path("yolov3-tiny.weights").read_bytes()
    cut = tmp_path / "yolov3-tiny.weights"
    cut.write_bytes(original[: len(original) // 2])
    with pytest.raises(DetectorError) as err:
        load_detector(DetectorConfig(), weights=cut)
    message = str(err.value)
    assert message.startswith(f"{cut}: weights file is truncated: {len(original) // 2} bytes")
    assert f"yolov3-tiny.cfg needs {len(original)}" in message and "\n" not in message


@needs_yolov3_cfg
def test_weights_of_another_cfg_are_refused(yolov3: tuple[Path, Path]) -> None:
    _, yolov3_weights = yolov3
    with pytest.raises(DetectorError, match="weights file is too long"):
        load_detector(DetectorConfig(), weights=yolov3_weights)


def test_not_a_weights_file(tmp_path: Path) -> None:
    junk = tmp_path / "junk.weights"
    junk.write_bytes(b"<html>404 not found</html>" * 10)
    with pytest.raises(DetectorError, match="not a Darknet weights file"):
        load_detector(DetectorConfig(), weights=junk)
    tiny = tmp_path / "tiny.weights"
    tiny.write_bytes(b"\0\0\0")
    with pytest.raises(DetectorError, match="too short for a Darknet weights file"):
        load_detector(DetectorConfig(), weights=tiny)
    with pytest.raises(DetectorError, match=r"missing\.weights: weights file not found"):
        load_detector(DetectorConfig(), weights=tmp_path / "missing.weights")


def test_cfg_file_not_found(tmp_path: Path) -> None:
    with pytest.raises(DetectorError, match=r"nope\.cfg: cfg file not found"):
        load_detector(DetectorConfig(), cfg=tmp_path / "nope.cfg")


def test_route_groups_take_one_channel_group(tmp_path: Path) -> None:
    """YOLOv4-tiny's `[route] groups=2 group_id=1` halves the channels."""
    text = asset_path("yolov3-tiny.cfg").read_text()
    text = text.replace(
        "[maxpool]\nsize=2\nstride=2\n", "[route]\nlayers=-1\ngroups=2\ngroup_id=1\n", 1
    )
    cfg: DarknetCfg = parse_cfg(_with(tmp_path, text))
    assert cfg.layers[1] == RouteSpec(layers=(0,), groups=2, group_id=1)
    assert cfg.out_channels[1] == 8 and cfg.layers[2].in_channels == 8  # type: ignore[union-attr]
