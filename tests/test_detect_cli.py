"""`csc models` and `csc detect` in-process: output, exit codes, one-line errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from csc.assets import asset_path
from csc.cli import app

runner = CliRunner()


def test_models_list_names_every_asset() -> None:
    result = runner.invoke(app, ["models", "list"])
    assert result.exit_code == 0, result.output
    for name in ("yolov3-tiny.weights", "yolov3-tiny.cfg", "coco.names", "bus.jpg", "yolov3.cfg"):
        assert name in result.stdout
    assert "fetched" in result.stdout


def test_models_fetch_of_cached_assets_prints_their_paths() -> None:
    """Already fetched: verified by sha256, nothing downloaded."""
    result = runner.invoke(app, ["models", "fetch", "--model", "yolov3-tiny"])
    assert result.exit_code == 0, result.output
    assert str(asset_path("yolov3-tiny.weights")) in result.stdout
    assert "downloading" not in result.stderr


def test_models_fetch_unknown_model_is_bad_usage() -> None:
    result = runner.invoke(app, ["models", "fetch", "--model", "yolov9"])
    assert result.exit_code == 2
    assert "yolov9" in result.output and "yolov3-tiny" in result.output


def test_missing_model_says_which_command_fetches_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bus = str(asset_path("bus.jpg"))
    monkeypatch.setenv("CSC_HOME", str(tmp_path / "empty-cache"))
    result = runner.invoke(app, ["detect", bus])
    assert result.exit_code == 1
    assert "run `csc models fetch --model yolov3-tiny`" in result.stderr
    assert result.stderr.count("\n") == 1


def test_detect_prints_the_bus_persons() -> None:
    """At the default 608 px input; the same persons as OpenCV 4 DNN at 608."""
    result = runner.invoke(app, ["detect", str(asset_path("bus.jpg"))])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].endswith("bus.jpg  3 detections")
    net = cv2.dnn.readNetFromDarknet(
        str(asset_path("yolov3-tiny.cfg")), str(asset_path("yolov3-tiny.weights"))
    )
    image = cv2.imread(str(asset_path("bus.jpg")))
    net.setInput(cv2.dnn.blobFromImage(image, 1 / 255, (608, 608), swapRB=True, crop=False))
    rows = np.concatenate(net.forward(net.getUnconnectedOutLayersNames()))
    best = rows[np.argmax(rows[:, 5])]
    h, w = image.shape[:2]
    cx, cy, bw, bh = best[0] * w, best[1] * h, best[2] * w, best[3] * h
    score, *box = (float(v) for v in lines[1].split()[1:])
    assert lines[1].split()[0] == "person" and score == pytest.approx(best[5], abs=0.002)
    want = (cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2)
    assert box == pytest.approx(want, abs=1.0)


def test_detect_unreadable_image_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"garbage")
    result = runner.invoke(app, ["detect", str(asset_path("bus.jpg")), str(bad)])
    assert result.exit_code == 1
    assert (
        result.stderr
        == f"csc: error: {bad}: cannot read the image (not an image file, or corrupt)\n"
    )
    assert "Traceback" not in result.output


def test_detect_bad_option_value_names_it(tmp_path: Path) -> None:
    result = runner.invoke(app, ["detect", "--device", "tpu", str(asset_path("bus.jpg"))])
    assert result.exit_code == 1
    assert 'device = "tpu" must be one of cpu, cuda' in result.stderr


def test_detect_yolov3_without_weights_says_what_to_pass() -> None:
    result = runner.invoke(app, ["detect", "--model", "yolov3", str(asset_path("bus.jpg"))])
    assert result.exit_code == 1
    assert "needs your own weights: pass --weights yolov3.weights" in result.stderr


def test_cli_help_stays_torch_free() -> None:
    import subprocess
    import sys

    code = "import sys, csc, csc.cli, csc.detect; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_detect_info_names_the_cpu_and_the_path_the_network_takes() -> None:
    from csc.config import DetectorConfig
    from csc.detect.capability import cpu_info

    result = runner.invoke(app, ["detect", "--info"])
    assert result.exit_code == 0, result.output
    cpu, libs, path = result.stdout.splitlines()
    assert cpu.startswith(f"cpu: {cpu_info().model} (")
    assert libs.startswith("torch ") and "OpenCV" in libs
    defaults = DetectorConfig()
    assert path.startswith(
        f"detector: yolov3-tiny at {defaults.input_size} px, batch {defaults.batch_size}: "
    )
    assert path.endswith(("fp32", "bf16"))


def test_detect_without_images_or_info_is_bad_usage() -> None:
    result = runner.invoke(app, ["detect"])
    assert result.exit_code == 2
    assert "--info" in result.output
