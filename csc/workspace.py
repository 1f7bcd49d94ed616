"""The workspace of a run: its folders, its segments file and each drive's manifest.

`csc run OUT` lays a run out as

    OUT/data/              the extracted tables, one folder per drive (+ segments.geojson)
    OUT/profiles/          the speed profiles and the sanity fit
    OUT/replay/            the controller's timelines and metrics
    OUT/figures/           the paper's figures and tables
    OUT/tune/              csc tune's fit

and every other command finds the same folders beside its data folder (`--data DATA`:
`DATA/../profiles`, ...), unless a flag names one (`Workspace.of_data`).

A drive's `manifest.json` says what it was extracted from, with what, and what came out
(`Manifest`); it is written last, so its presence means the tables beside it are
complete. This module is the only one that reads or writes it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from csc.atomic import write_text
from csc.errors import CscError
from csc.tables import INCOMPLETE, MANIFEST, TABLES, extracted_drives

if TYPE_CHECKING:
    from csc.segments import Segments

SEGMENTS = "segments.geojson"
MANIFEST_VERSION = 1
"""The manifest layout this csc writes; one without `version` (csc before it) is 0."""
KEY_FIELDS = ("csc_version", "inputs", "config", "detector")
"""The manifest's fields that decide whether a drive is current (csc.extract.manifest)."""


class ManifestError(CscError):
    """A drive's manifest cannot be read: not JSON, a bad field, or a newer version."""


# -- the folders -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Workspace:
    """The folders of a run: extracted drives in `data`; profiles, replay, figures, tune."""

    data: Path
    profiles: Path
    replay: Path
    figures: Path
    tune: Path

    @classmethod
    def at(cls, root: Path) -> Workspace:
        """The layout of `csc run --out ROOT`: ROOT/data, ROOT/profiles, ..."""
        return cls(
            root / "data", root / "profiles", root / "replay", root / "figures", root / "tune"
        )

    @classmethod
    def of_data(
        cls,
        data: Path,
        *,
        profiles: Path | None = None,
        replay: Path | None = None,
        figures: Path | None = None,
        tune: Path | None = None,
    ) -> Workspace:
        """The workspace around the data folder DATA: each folder not given is beside DATA
        (`DATA/../profiles`, ...), as `csc run` lays them out."""
        root = data.parent
        return cls(
            data,
            profiles if profiles is not None else root / "profiles",
            replay if replay is not None else root / "replay",
            figures if figures is not None else root / "figures",
            tune if tune is not None else root / "tune",
        )

    @classmethod
    def of_drive(cls, drive: Path, *, profiles: Path | None = None) -> Workspace:
        """The workspace of the drive folder DRIVE (DATA/<drive>)."""
        return cls.of_data(drive.parent, profiles=profiles)

    @property
    def segments_file(self) -> Path:
        """Where the run keeps its road-type zones: DATA/segments.geojson."""
        return self.data / SEGMENTS

    def drives(self) -> list[Path]:
        """The extracted drive folders of `data`, sorted (csc.tables.extracted_drives)."""
        return extracted_drives(self.data)

    def segments(self, given: Path | None, *, required: bool) -> SegmentsFound:
        """The segments file: GIVEN (it must exist), else DATA/segments.geojson.

        The default missing is a note (`road type unknown`) where REQUIRED is false (the
        command runs without road types) and an error where it is true; either names the
        `*.segments.geojson` files beside the drives' bags. A GIVEN file that is missing
        is an error (csc.segments.load_segments).
        """
        if given is not None or self.segments_file.is_file():
            return SegmentsFound(given or self.segments_file, None)
        beside = self._segments_beside_bags()
        listed = f"; beside the drives' bags: {', '.join(map(str, beside))}" if beside else ""
        if required:
            raise CscError(
                "no segments file: give --segments FILE (GeoJSON road-type zones), or put one "
                f"at {self.segments_file}{listed}"
            )
        return SegmentsFound(
            None, f"no {self.segments_file}: road type unknown (give --segments FILE){listed}"
        )

    def zones(self, given: Path | None) -> Segments:
        """The zones of a command that needs road types: `segments(GIVEN, required=True)`,
        loaded (a bad file is a SegmentsError naming it)."""
        from csc.segments import load_segments  # noqa: PLC0415  (shapely only when needed)

        return load_segments(self.segments(given, required=True).path or self.segments_file)

    def _segments_beside_bags(self) -> list[Path]:
        """The `*.segments.geojson` files beside the bags the drives' manifests name."""
        found: set[Path] = set()
        for folder in (
            sorted(p for p in self.data.iterdir() if p.is_dir()) if self.data.is_dir() else []
        ):
            try:
                manifest = read(folder)
            except ManifestError:
                continue
            if manifest is not None:
                found |= set(Path(manifest.path).parent.glob(f"*.{SEGMENTS}"))
        return sorted(found)


@dataclass(frozen=True)
class SegmentsFound:
    """The segments file a command uses (None: none, road type unknown) and why not."""

    path: Path | None
    note: str | None

    def load(self) -> Segments | None:
        """The zones of `path` (None without one); a bad file is a SegmentsError."""
        from csc.segments import load_segments  # noqa: PLC0415  (shapely only when needed)

        return load_segments(self.path) if self.path is not None else None


def segments_beside(path: Path) -> list[Path]:
    """The `*.segments.geojson` files in PATH (a folder, searched recursively) or beside it
    (`csc synth` writes one beside each bag)."""
    if path.is_dir():
        return sorted(path.rglob(f"*.{SEGMENTS}"))
    return sorted(path.parent.glob(f"*.{SEGMENTS}"))


# -- the manifest ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ThreadsUsed:
    """The threads a drive was extracted with: the budget per drive and what set it."""

    per_drive: int
    source: str


@dataclass(frozen=True)
class VideoGap:
    """What one camera's video lacked (the manifest's `recovered.videos[camera]`)."""

    frames_missing: int
    missing_from_s: float | None


@dataclass(frozen=True)
class Manifest:
    """One drive's manifest (docs/tables.md): the key it was extracted under (`csc_version`,
    `inputs`, `config`, `detector`: JSON as csc.extract.manifest.drive_key makes it), and
    what came out. `version` is the layout (0: written by a csc without one)."""

    csc_version: str
    inputs: tuple[Mapping[str, Any], ...]
    config: Mapping[str, Any]
    detector: Mapping[str, Any]
    drive: str
    layout: str
    path: str
    input_paths: tuple[str, ...]
    start_s: float
    end_s: float
    duration_s: float
    counts: Mapping[str, int]
    skipped: Mapping[str, int]
    notes: tuple[str, ...]
    messages: Mapping[str, int]
    tables: Mapping[str, int]
    recovered: Mapping[str, Any] | None
    timings: Mapping[str, float]
    threads: ThreadsUsed | None
    slurm_job: str | None
    extracted_at: str
    version: int = MANIFEST_VERSION

    def key(self) -> dict[str, Any]:
        """The fields that decide whether the drive is current, as JSON."""
        normalised: dict[str, Any] = json.loads(
            json.dumps({k: getattr(self, k) for k in KEY_FIELDS})
        )
        return normalised

    def video_gap(self, camera: str) -> VideoGap | None:
        """What CAMERA's video lacked (None: every frame was there)."""
        lack = ((self.recovered or {}).get("videos") or {}).get(camera)
        if lack is None:
            return None
        frm = lack.get("missing_from_s")
        return VideoGap(lack["frames_missing"], None if frm is None else float(frm))

    def to_json(self) -> dict[str, Any]:
        """The manifest as written: `version` first, then the fields in the runner's order."""
        data: dict[str, Any] = {"version": self.version}
        for f in fields(self):
            if f.name != "version":
                value = getattr(self, f.name)
                data[f.name] = vars(value) if isinstance(value, ThreadsUsed) else value
        normalised: dict[str, Any] = json.loads(json.dumps(data))
        return normalised


OPTIONAL_V0 = ("recovered", "threads", "slurm_job")
"""Fields a version-0 manifest may lack (csc added them later): None when absent."""


def _refuse(path: Path, why: str) -> ManifestError:
    return ManifestError(
        f"{path}: {why}; re-extract the drive (csc extract --force) to rewrite its manifest"
    )


def _is_num(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _map_of(value: object, check: Any) -> bool:
    return isinstance(value, dict) and all(
        isinstance(k, str) and check(v) for k, v in value.items()
    )


def _videos_ok(videos: object) -> bool:
    """Whether `recovered.videos` maps cameras to what their videos lacked."""
    return _map_of(
        videos,
        lambda lack: (
            isinstance(lack, dict)
            and _is_int(lack.get("frames_missing"))
            and (lack.get("missing_from_s") is None or _is_num(lack["missing_from_s"]))
        ),
    )


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_str(value: object) -> bool:
    return isinstance(value, str)


def _list_of(value: object, check: Any) -> bool:
    return isinstance(value, list) and all(check(v) for v in value)


CHECKS: Mapping[str, Any] = {
    "csc_version": _is_str,
    "inputs": lambda v: _list_of(v, lambda i: isinstance(i, dict)),
    "config": lambda v: isinstance(v, dict),
    "detector": lambda v: isinstance(v, dict),
    "drive": _is_str,
    "layout": _is_str,
    "path": _is_str,
    "input_paths": lambda v: _list_of(v, _is_str),
    "start_s": _is_num,
    "end_s": _is_num,
    "duration_s": _is_num,
    "counts": lambda v: _map_of(v, _is_int),
    "skipped": lambda v: _map_of(v, _is_int),
    "notes": lambda v: _list_of(v, _is_str),
    "messages": lambda v: _map_of(v, _is_int),
    "tables": lambda v: _map_of(v, _is_int),
    "recovered": lambda v: v is None or (isinstance(v, dict) and _videos_ok(v.get("videos", {}))),
    "timings": lambda v: _map_of(v, _is_num),
    "threads": lambda v: (
        v is None
        or (isinstance(v, dict) and _is_int(v.get("per_drive")) and _is_str(v.get("source")))
    ),
    "slurm_job": lambda v: v is None or _is_str(v),
    "extracted_at": _is_str,
}


def parse(data: object, path: Path) -> Manifest:
    """The Manifest of the JSON DATA read from PATH; a ManifestError (one line naming
    PATH, saying to re-extract) for a newer version or a missing or malformed field."""
    if not isinstance(data, dict):
        raise _refuse(path, "not a manifest (not a JSON object)")
    version = data.get("version", 0)
    if not _is_int(version) or not 0 <= version <= MANIFEST_VERSION:
        raise _refuse(
            path,
            f"manifest version {version!r}, which this csc cannot read (it reads 0 to "
            f"{MANIFEST_VERSION})",
        )
    values: dict[str, Any] = {}
    for name, check in CHECKS.items():
        if name not in data and version == 0 and name in OPTIONAL_V0:
            values[name] = None
            continue
        if name not in data or not check(data[name]):
            what = "missing" if name not in data else f"malformed ({json.dumps(data[name])[:60]})"
            raise _refuse(path, f"manifest field {name!r} {what}")
        values[name] = data[name]
    threads = values["threads"]
    if threads is not None:
        values["threads"] = ThreadsUsed(threads["per_drive"], threads["source"])
    for name in ("inputs", "input_paths", "notes"):
        values[name] = tuple(values[name])
    for name in ("start_s", "end_s", "duration_s"):
        values[name] = float(values[name])
    values["timings"] = {k: float(v) for k, v in values["timings"].items()}
    return Manifest(**values, version=version)


def manifest_path(folder: Path) -> Path:
    """FOLDER's manifest file (for messages)."""
    return folder / MANIFEST


def read(folder: Path) -> Manifest | None:
    """The drive FOLDER's manifest; None when it has none. An unreadable one is a
    ManifestError naming the file and saying to re-extract."""
    path = folder / MANIFEST
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as err:
        raise _refuse(path, f"cannot read the manifest ({err})") from None
    try:
        data = json.loads(text)
    except ValueError as err:
        raise _refuse(path, f"not valid JSON ({err})") from None
    return parse(data, path)


def sealed_mtime(folder: Path) -> float | None:
    """When FOLDER's tables were sealed (its manifest's mtime, s); None without one."""
    try:
        return (folder / MANIFEST).stat().st_mtime
    except FileNotFoundError:
        return None


def is_current(folder: Path, key: Mapping[str, Any]) -> Manifest | None:
    """FOLDER's manifest if it matches KEY and every table it names is there, else None (an
    unreadable manifest too: re-extracting rewrites it)."""
    try:
        manifest = read(folder)
    except ManifestError:
        return None
    if manifest is None or manifest.key() != {k: key[k] for k in KEY_FIELDS}:
        return None
    if (folder / INCOMPLETE).exists():
        return None
    names = [*TABLES, *manifest.tables]
    return manifest if all((folder / name).is_file() for name in names) else None


def write(folder: Path, manifest: Manifest) -> None:
    """Write MANIFEST as FOLDER's `manifest.json`, atomically; DataError if it cannot be written."""
    text = json.dumps(manifest.to_json(), indent=2, sort_keys=False) + "\n"
    write_text(folder / MANIFEST, text, sync=True)
