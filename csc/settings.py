"""The extraction's settings travel with each drive: later stages take them from its manifest.

A drive's tables depend on settings of the extraction: which camera is the front one (its
person count is the density), the rate frames were fed to the detector (`camera_hz`) and
the detector itself (model and input size). `csc profile`, `csc replay` and `csc figures`
read them from each drive's `manifest.json`, so a drive extracted with `--config F` needs
no `--config` afterwards. They are resolved once per command (`resolve`):

* the front camera is `--camera` where given, else the manifests' (all drives alike);
* a config file that sets one of these settings, or any other setting extraction read
  (the manifest records them all), to another value than a manifest is an error naming
  the drive and both values, unless that setting is given on the command (`--camera`):
  the tables were made with the drive's, so the file's would silently not apply;
* drives extracted with different detectors or rates are not pooled silently: that is an
  error listing them, unless `--mixed` is given.

Drive folders without a manifest (tables made by hand) follow the config. `csc render`
and `csc export` read the bag again, so they take every setting extraction read from the
manifest (`follow_drive`), by the same rule: unset follows the drive, set to another value
is an error naming the drive and both values.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from csc import workspace
from csc.config import Config, LoadedConfig, camera_name, from_mapping
from csc.errors import ConfigError, CscError
from csc.workspace import Manifest, manifest_path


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


def _recorded(manifest: Manifest, folder: Path) -> Config:
    """The extraction's settings as FOLDER's manifest recorded them (keys this csc does not
    know are left out: they cannot matter to it)."""
    defaults = _json(Config())
    sections = {
        name: {k: v for k, v in values.items() if k in defaults[name]}
        for name, values in manifest.config.items()
        if name in defaults and isinstance(values, dict)
    }
    try:
        return from_mapping(sections, source=str(manifest_path(folder)))
    except ConfigError as err:
        raise SettingsError(
            f"{err}; re-extract the drive (csc extract --force) to record this csc's settings"
        ) from None


def _json(config: Config) -> dict[str, dict[str, Any]]:
    normalised: dict[str, dict[str, Any]] = json.loads(json.dumps(asdict(config)))
    return normalised


def drive_settings(folder: Path) -> DriveSettings | None:
    """The settings in FOLDER's manifest (None without a manifest)."""
    return _settings_of(folder, workspace.read(folder))


def _settings_of(folder: Path, data: Manifest | None) -> DriveSettings | None:
    """The settings in DATA, FOLDER's manifest (None without one, or without cameras)."""
    if data is None or not isinstance(data.config.get("topics"), dict):
        return None
    recorded = _recorded(data, folder)
    cameras = tuple(camera_name(ns) for ns in recorded.topics.cameras)
    if not cameras:
        return None
    d = recorded.detector
    return DriveSettings(
        drive=folder.name,
        front_camera=cameras[0],
        cameras=cameras,
        camera_hz=d.camera_hz,
        detector=_detector_label({"model": d.model, "input_size": d.input_size}),
        bag=Path(data.path),
    )


def _check_recorded(
    folder: Path, manifest: Manifest, loaded: LoadedConfig, *, skip: frozenset[str] = frozenset()
) -> Config:
    """The drive's recorded extraction settings (`_recorded`), after checking that LOADED's
    file sets none of them (but the `section.key` names in SKIP) to another value: a
    SettingsError naming the drive and both values."""
    then = _recorded(manifest, folder)
    recorded, current = _json(then), _json(loaded.config)
    for section, values in recorded.items():
        if section not in manifest.config:
            continue
        for key, value in values.items():
            name = f"{section}.{key}"
            if (
                name not in skip
                and key in manifest.config[section]
                and loaded.sets(name)
                and current[section][key] != value
            ):
                raise SettingsError(
                    f"{folder.name}: extracted with {name} = {json.dumps(value)}, but "
                    f"{loaded.path} ({loaded.origin}) sets {name} = "
                    f"{json.dumps(current[section][key])}; use the config the drive was "
                    "extracted with, or re-extract it with this one"
                )
    return then


def follow_drive(folder: Path, manifest: Manifest, loaded: LoadedConfig) -> Config:
    """LOADED's config with every setting FOLDER's drive was extracted with as its manifest
    recorded it (playback reads the bag and fuses again as extraction did).

    The rule of `resolve`, over every recorded setting: one the config file leaves unset
    follows the drive; one it sets to another value is a SettingsError naming the drive
    and both values.
    """
    then = _check_recorded(folder, manifest, loaded)
    recorded = _json(then)
    sections = {name: getattr(then, name) for name in recorded if name in manifest.config}
    return dataclasses.replace(loaded.config, **sections)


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


_FRONT_CAMERA = frozenset({"topics.cameras"})  # its own rule: --camera, or the drives'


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
    manifests = [workspace.read(f) for f in folders]
    settings = tuple(_settings_of(f, m) for f, m in zip(folders, manifests, strict=True))
    known = [s for s in settings if s is not None]
    _check_config(known, loaded, camera)
    for folder, found, drive in zip(folders, manifests, settings, strict=True):
        if drive is not None and found is not None:
            _check_recorded(folder, found, loaded, skip=_FRONT_CAMERA)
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
