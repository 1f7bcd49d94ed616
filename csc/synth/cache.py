"""A synthetic drive written once into a folder and reused: what the demo and benches share.

`synthesized(folder, ...)` gives the drive that `synthesize(folder, ...)` writes. The first
call writes it, then, last and atomically, its completion marker `.<stem>.synth.json`
beside it: the arguments and what was written. A later call with the same arguments finds
the marker (and the bag) and returns at once. Without a marker (an interrupted run) or with
one for other arguments, the stem's files are removed and the drive is written again.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from csc.atomic import write_text
from csc.synth.simulate import SynthParams, SynthResult, default_stem, synthesize

MARKER_SUFFIX = ".synth.json"


@dataclass(frozen=True, slots=True)
class CachedDrive:
    """A cached drive: what `synthesize` wrote, and whether it was there already."""

    result: SynthResult  # on reuse, as first written (`seconds`: that first write's)
    reused: bool


def marker_path(folder: Path, stem: str) -> Path:
    """The completion marker of drive STEM in FOLDER."""
    return folder / f".{stem}{MARKER_SUFFIX}"


def synthesized(
    folder: Path,
    *,
    minutes: float,
    seed: int,
    layout: str = "usyd",
    storage: str = "ros1",
    params: SynthParams | None = None,
    say: Callable[[str], None] = lambda _m: None,
) -> CachedDrive:
    """The drive `synthesize(FOLDER, ...)` writes, written unless its marker says it is there.

    SAY gets one line before a drive is written (writing takes minutes).
    """
    params = params or SynthParams()
    stem = params.stem or default_stem()
    marker = marker_path(folder, stem)
    key = {
        "minutes": minutes,
        "seed": seed,
        "layout": layout,
        "storage": storage,
        "params": dataclasses.asdict(params),
    }
    cached = _read_marker(marker, key, folder)
    if cached is not None:
        return CachedDrive(cached, reused=True)
    _remove_drive(folder, stem, marker)
    say(f"synthesising a {minutes:g}-minute {layout}/{storage} drive (seed {seed}) into {folder}")
    result = synthesize(
        folder, minutes=minutes, seed=seed, layout=layout, storage=storage, params=params
    )
    write_text(marker, json.dumps({"key": key, "result": _result_json(result, folder)}) + "\n")
    return CachedDrive(result, reused=False)


def _read_marker(marker: Path, key: dict[str, Any], folder: Path) -> SynthResult | None:
    """The result the marker holds if it was written for KEY and the bag is there."""
    try:
        data = json.loads(marker.read_text())
    except (OSError, ValueError):
        return None
    if data.get("key") != json.loads(json.dumps(key)):  # as it reads back (tuples: lists)
        return None
    try:
        result = _result_of(data["result"], folder)
    except (KeyError, TypeError):
        return None
    return result if result.bag.exists() else None


def _remove_drive(folder: Path, stem: str, marker: Path) -> None:
    """The files of drive STEM in FOLDER (an interrupted or outdated one) and its marker."""
    marker.unlink(missing_ok=True)
    for path in folder.glob(f"{stem}*"):
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()


def _result_json(result: SynthResult, folder: Path) -> dict[str, Any]:
    """RESULT for the marker, its paths relative to FOLDER."""
    return {
        f.name: str(v.relative_to(folder)) if isinstance(v, Path) else v
        for f in dataclasses.fields(result)
        for v in [getattr(result, f.name)]
    }


def _result_of(data: dict[str, Any], folder: Path) -> SynthResult:
    """The SynthResult a marker holds, its paths under FOLDER again."""
    paths = {f.name for f in dataclasses.fields(SynthResult) if "Path" in str(f.type)}
    return SynthResult(
        **{k: folder / v if k in paths and v is not None else v for k, v in data.items()}
    )
