"""The extraction's settings travel with each drive: later stages take them from its manifest.

A drive's tables depend on settings of the extraction: which camera is the front one (its
person count is the density), the rate frames were fed to the detector (`camera_hz`) and
the detector itself (model and input size). `csc profile`, `csc replay` and `csc figures`
read them from each drive's `manifest.json`, so a drive extracted with `--config F` needs
no `--config` afterwards. They are resolved once per command (`resolve`):

* the front camera is `--camera` where given, else the manifests' (all drives alike);
* a config file that sets one of these settings to another value than a manifest is an
  error naming the drive and both values, unless that setting is given on the command;
* drives extracted with different detectors or rates are not pooled silently: that is an
  error listing them, unless `--mixed` is given.

Drive folders without a manifest (tables made by hand) follow the config.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from csc.config import LoadedConfig, camera_name
from csc.errors import CscError
from csc.extract import manifest


class SettingsError(CscError):
    """The drives' manifests disagree with each other or with the config."""


@dataclass(frozen=True)
class DriveSettings:
    """The settings one drive's tables were extracted with.

    `front_camera` and `cameras` are camera names (`A0`), `camera_hz` frames per second fed
    to the detector, `detector` the model and input size (`yolov3-tiny @ 608 px`); `bag`
    the recorded path of its bag (None where unknown).
    """

    drive: str
    front_camera: str
    cameras: tuple[str, ...]
    camera_hz: float
    detector: str
    bag: Path | None


@dataclass(frozen=True)
class Resolved:
    """The settings a command runs with, and the drives' own (None: a drive without one)."""

    front_camera: str
    drives: tuple[DriveSettings | None, ...]
    notes: tuple[str, ...]


def _detector_label(section: dict[str, Any]) -> str:
    return f"{section.get('model', '?')} @ {section.get('input_size', '?')} px"


def drive_settings(folder: Path) -> DriveSettings | None:
    """The settings in FOLDER's manifest (None without a readable manifest)."""
    data = manifest.read(folder)
    if data is None:
        return None
    config = data.get("config", {})
    topics, detector = config.get("topics", {}), config.get("detector", {})
    namespaces = topics.get("cameras") or []
    if not namespaces or "camera_hz" not in detector:
        return None
    cameras = tuple(camera_name(ns) for ns in namespaces)
    bag = data.get("path")
    return DriveSettings(
        drive=folder.name,
        front_camera=cameras[0],
        cameras=cameras,
        camera_hz=float(detector["camera_hz"]),
        detector=_detector_label(detector),
        bag=Path(bag) if isinstance(bag, str) else None,
    )


def _config_detector(loaded: LoadedConfig) -> str:
    d = loaded.config.detector
    return _detector_label({"model": d.model, "input_size": d.input_size})


def _check_pooled(drives: Sequence[DriveSettings], mixed: bool) -> None:
    for what, value in (("detector", "detector"), ("camera_hz", "camera_hz")):
        groups: dict[Any, list[str]] = {}
        for d in drives:
            groups.setdefault(getattr(d, value), []).append(d.drive)
        if len(groups) > 1 and not mixed:
            listed = "; ".join(f"{v}: {', '.join(names)}" for v, names in groups.items())
            raise SettingsError(
                f"the drives were extracted with different {what} settings ({listed}); "
                "give each group its own --data folder, re-extract them alike, or pass "
                "--mixed to pool them anyway"
            )


def _check_config(
    drives: Sequence[DriveSettings], loaded: LoadedConfig, camera: str | None
) -> None:
    cfg = loaded.config
    checks = (
        ("topics.cameras", "front camera", cfg.topics.front_camera, "front_camera", camera),
        ("detector.camera_hz", "camera_hz", cfg.detector.camera_hz, "camera_hz", None),
        ("detector.model", "detector", _config_detector(loaded), "detector", None),
        ("detector.input_size", "detector", _config_detector(loaded), "detector", None),
    )
    for key, what, configured, attr, given in checks:
        if given is not None or not loaded.sets(key):
            continue
        for d in drives:
            extracted = getattr(d, attr)
            if extracted != configured:
                flag = " pass --camera to choose the camera, or" if attr == "front_camera" else ""
                raise SettingsError(
                    f"{d.drive}: extracted with {what} {extracted}, but {loaded.path} "
                    f"({loaded.origin}) sets {what} {configured};{flag} use the config the "
                    "drive was extracted with, or re-extract it with this one"
                )


def resolve(
    folders: Sequence[Path],
    loaded: LoadedConfig,
    *,
    camera: str | None = None,
    mixed: bool = False,
) -> Resolved:
    """The settings for a command over the drive FOLDERS (see the module docstring).

    CAMERA is `--camera` (None: not given); MIXED is `--mixed`.
    """
    settings = tuple(drive_settings(f) for f in folders)
    known = [s for s in settings if s is not None]
    _check_config(known, loaded, camera)
    _check_pooled(known, mixed)
    notes = []
    if camera is not None:
        front = camera
    elif known:
        fronts = sorted({s.front_camera for s in known})
        if len(fronts) > 1:
            listed = ", ".join(f"{s.drive}: {s.front_camera}" for s in known)
            raise SettingsError(
                f"the drives were extracted with different front cameras ({listed}); pass "
                "--camera NAME, or give each group its own --data folder"
            )
        front = fronts[0]
        if front != loaded.config.topics.front_camera:
            notes.append(f"front camera {front}, as the drives were extracted")
    else:
        front = loaded.config.topics.front_camera
    return Resolved(front, settings, tuple(notes))
