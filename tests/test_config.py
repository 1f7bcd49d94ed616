"""The typed config: defaults, dump/load round trip, errors that name the key."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from csc import config as cfg
from csc.errors import ConfigError


def test_defaults_are_the_usyd_topics_and_paper_parameters() -> None:
    c = cfg.Config()
    assert c.topics.odometry == "/zio/odometry/rear"
    assert c.topics.gps == "/ublox_gps/fix"
    assert c.topics.lidar == "/velodyne/front/points"
    assert c.topics.cameras == ["/gmsl/A0"]
    assert c.detector.model == "yolov3-tiny"
    assert c.detector.score_threshold == 0.25
    assert c.detector.camera_hz == 5.0
    assert c.profile.density_bins == [0, 3, 6, 9]
    assert c.profile.speed_bin_kph == 5.0


def test_dump_comments_every_key_and_loads_back(tmp_path: Path) -> None:
    text = cfg.dump()
    lines = text.splitlines()
    keys = [i for i, line in enumerate(lines) if line and not line.startswith(("#", "["))]
    assert keys
    for i in keys:
        assert lines[i - 1].startswith("# "), lines[i]
    path = tmp_path / "csc.toml"
    path.write_text(text)
    assert cfg.load(path) == cfg.Config()
    assert set(tomllib.loads(text)) == {f.name for f in dataclasses.fields(cfg.Config)}


def test_partial_file_overrides_only_its_keys(tmp_path: Path) -> None:
    path = tmp_path / "csc.toml"
    path.write_text('[topics]\ncameras = ["/gmsl/A0", "/gmsl/A1"]\n[controller]\nscale = 5\n')
    c = cfg.load(path)
    assert c.topics.cameras == ["/gmsl/A0", "/gmsl/A1"]
    assert c.controller.scale == 5.0 and isinstance(c.controller.scale, float)
    assert c.topics.odometry == "/zio/odometry/rear"
    assert c.detector == cfg.DetectorConfig()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[detector]\nscor_threshold = 0.3\n", r"unknown key \[detector\] scor_threshold"),
        ("[detectr]\nmodel = 'x'\n", r"unknown section \[detectr\]"),
        ("[detector]\ncamera_hz = 'fast'\n", r"\[detector\] camera_hz: expected a number"),
        ("[detector]\ncamera_hz = 0\n", r"\[detector\] camera_hz = 0.0 must be > 0"),
        ("[detector]\nscore_threshold = 1.5\n", r"score_threshold = 1.5 must be between 0 and 1"),
        ("[detector]\ndevice = 'tpu'\n", r"device = \"tpu\" must be one of cpu, cuda"),
        ("[controller]\ndecel_mps2 = -1.0\n", r"\[controller\] decel_mps2 = -1.0 must be > 0"),
        ("[controller]\nscale = 0\n", r"\[controller\] scale = 0.0 must be > 0"),
        ("[profile]\ndensity_bins = []\n", r"density_bins = \[\] must hold at least one"),
        ("[profile]\ndensity_bins = [0, 3, 3]\n", r"must be strictly increasing"),
        ("[profile]\ndensity_bins = [0, 2.5]\n", r"density_bins\[1\]: expected an integer"),
        ("[topics]\ncameras = '/gmsl/A0'\n", r"\[topics\] cameras: expected a list"),
        ("[topics]\nodometry = 'zio/odom'\n", r"odometry = \"zio/odom\" must be a topic name"),
        ("topics = 3\n", r"\[topics\] must be a table"),
        ("[topics\n", r"not valid TOML"),
        ("[detector]\nbf16 = 'yes'\n", r'bf16 = "yes" must be true, false or "force"'),
        ("[detector]\nbf16 = 1\n", r"bf16: expected true or false or a str, got 1"),
    ],
)
def test_bad_values_name_the_file_and_key(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        cfg.load(path)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_bf16_takes_true_false_or_force(tmp_path: Path) -> None:
    path = tmp_path / "csc.toml"
    for text, want in (("true", True), ("false", False), ('"force"', "force")):
        path.write_text(f"[detector]\nbf16 = {text}\n")
        assert cfg.load(path).detector.bf16 == want


def test_missing_file_says_how_to_make_one(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"not found; `csc config dump > nope.toml`"):
        cfg.load(tmp_path / "nope.toml")


def test_load_none_gives_defaults() -> None:
    assert cfg.load(None) == cfg.Config()


def test_moved_keys_are_read_under_their_old_names_with_one_warning_each(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "csc.toml"
    path.write_text(
        '[fusion]\nsanity_fit = "inverse"\nsanity_z_limit = 3\nsanity_iterations = 1\n'
        "hull_ratio = 0.5\n[extract]\ncurvature_min_speed_mps = 1.0\n"
    )
    with caplog.at_level("WARNING", logger="csc.config"):
        loaded = cfg.discover(path)
    c = loaded.config
    assert (c.sanity.fit, c.sanity.z_limit, c.sanity.iterations) == ("inverse", 3.0, 1)
    assert c.controller.curvature_min_speed_mps == 1.0 and c.fusion.hull_ratio == 0.5
    assert loaded.sets("sanity.fit") and not loaded.sets("fusion.sanity_fit")
    assert [r.getMessage() for r in caplog.records] == [
        f"{path}: [fusion] sanity_fit is now [sanity] fit; rename it",
        f"{path}: [fusion] sanity_z_limit is now [sanity] z_limit; rename it",
        f"{path}: [fusion] sanity_iterations is now [sanity] iterations; rename it",
        f"{path}: [extract] curvature_min_speed_mps is now [controller] curvature_min_speed_mps;"
        " rename it",
    ]
    assert "sanity_fit" not in cfg.dump(c)  # `csc config dump` writes the file renamed
    assert cfg.from_mapping({"fusion": {"sanity_z_limit": 3.0}}).sanity.z_limit == 3.0


def test_an_old_and_a_new_name_that_disagree_are_an_error(tmp_path: Path) -> None:
    path = tmp_path / "csc.toml"
    path.write_text('[fusion]\nsanity_fit = "inverse"\n[sanity]\nfit = "loglog"\n')
    match = r'\[fusion\] sanity_fit = "inverse" and \[sanity\] fit = "loglog" disagree'
    with pytest.raises(ConfigError, match=match) as info:
        cfg.load(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    path.write_text("[sanity]\nz_limit = 3.0\n[fusion]\nsanity_z_limit = 3\n")  # the same value
    assert cfg.load(path).sanity.z_limit == 3.0
    path.write_text('[fusion]\nsanity_fit = "cubic"\n')  # checked under the new name
    with pytest.raises(ConfigError, match=r'\[sanity\] fit = "cubic" must be one of'):
        cfg.load(path)
