"""`csc figures`: the paper's figures and tables, rebuilt from extracted drives.

From `data/` (and the segments file) it rebuilds the profiles (shared + semi-shared, as
the paper groups them, and regular) and the sanity-check fit into `profiles/`, replays
every drive over a sweep of scales into `replay/`, and draws into `figures/`:

| file | what |
|---|---|
| `profile_shared.png`, `profile_regular.png` | normalised speed profiles (stacked bars) |
| `lookup_table.csv`, `.md`, `.tex` | the density → speed lookup table |
| `sanity.png` | box height vs range, the fit, accepted and rejected matches |
| `overlay.png` | a camera frame with the projected points of each validated cluster |
| `timeline_shared.png`, `timeline_regular.png` | the output over a shared, a regular stretch |
| `histogram.png` | final − driver per road type, one curve per scale |
| `binding.png` | which layer set the final speed, per road type and scale |
| `pedestrians_eval.png` | 3D precision and recall against range (synthetic drives only) |
| `tune.png`, `tune.md`, `tuned.toml` | `csc tune`'s figure, table and config (if it ran) |
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from csc.atomic import write_csv, write_text
from csc.config import Config
from csc.controller.plot import histogram_figure, timeline_figure
from csc.controller.replay import ReplayInputs, ReplayResult, load_inputs, replay, write_replay
from csc.figures.findings import (
    findings_markdown,
    layers_summary,
    profile_against_paper,
    sweep_summary,
)
from csc.figures.plots import binding_figure, evaluation_figure
from csc.figures.tables import lookup_table, to_latex, to_markdown
from csc.profile.plot import profile_figure
from csc.profile.store import ProfileError, group_name, load_samples, profile_for, write_profile
from csc.profile.table import Profile
from csc.roads import PAPER_GROUPS
from csc.sanity.plot import sanity_figure
from csc.segments import Segments
from csc.style import save
from csc.tables import OVERLAY, PEDESTRIANS, count_rows, extracted_drives, has_table
from csc.workspace import Workspace, sealed_mtime

DEFAULT_SCALES = (1.0, 2.0, 3.0, 5.0, 8.0)
TIMELINE_SCALE = 3.0
WINDOW_PAD_S = 8.0
WINDOW_MAX_S = 90.0


@dataclass(frozen=True)
class Rebuilt:
    """What `rebuild` made: each group's profile (label, profile), the number of drives
    sampled, the replay's inputs (with the sanity check) and its result."""

    profiles: tuple[tuple[str, Profile], ...]
    n_drives: int
    inputs: ReplayInputs
    result: ReplayResult


def rebuild(
    ws: Workspace,
    segments: Segments,
    config: Config,
    *,
    camera: str | None = None,
    scales: Sequence[float] = DEFAULT_SCALES,
    say: Callable[[str], None] = lambda _m: None,
) -> Rebuilt:
    """`csc figures`' chain before the figures: from `ws.data`, the profiles of
    PAPER_GROUPS and the sanity fit into `ws.profiles`, the replay over SCALES into
    `ws.replay`. CAMERA is the front camera (None: the config's)."""
    front = camera if camera is not None else config.topics.front_camera
    samples = load_samples(ws.data, segments, front)
    profiles = []
    for label, roads in PAPER_GROUPS.items():
        try:
            prof = profile_for(samples, roads, config, ws.data)
        except ProfileError as err:
            say(f"no {label} profile: {err}")
            continue
        write_profile(prof, ws.profiles)
        profiles.append((label, prof))
    # one read of the drives: the sanity fit over their matches is saved, then applied
    inputs = load_inputs(ws.data, ws.profiles, segments, config, camera=front, refit=True)
    ks = ", ".join(f"{k:g}" for k in scales)
    say(f"replaying {len(inputs.drives)} drive(s) at k = {ks}")
    result = replay(inputs, config, scales)
    write_replay(result, ws.replay)
    for note in result.notes:
        say(note)
    return Rebuilt(tuple(profiles), int(samples["drive"].nunique()), inputs, result)


def build_figures(
    ws: Workspace,
    segments: Segments,
    config: Config,
    *,
    camera: str | None = None,
    scales: Sequence[float] = DEFAULT_SCALES,
    pdf: bool = False,
    evaluation: Path | None = None,
    tune: bool = True,
    say: Callable[[str], None] = lambda _m: None,
) -> list[Path]:
    """`rebuild`, then every figure and table; returns the files written under `ws.figures`.

    CAMERA is the front camera (None: the config's; csc.settings resolves it from the
    drives' manifests). EVALUATION, if given, is `bench.pedestrians`' `per_bin.csv` (3D
    precision and recall against range on synthetic ground truth), drawn as
    `pedestrians_eval.png`. TUNE: include `csc tune`'s output from `ws.tune`, if there.
    """
    out = ws.figures
    built = rebuild(ws, segments, config, camera=camera, scales=scales, say=say)
    written: list[Path] = []
    tables: dict[str, pd.DataFrame] = {}
    for label, prof in built.profiles:
        tables[prof.road_type] = prof.table
        roads = PAPER_GROUPS[label]
        title = f"Speed profile: {' + '.join(roads)} ({built.n_drives} drives)"
        written.append(save(profile_figure(prof, title), out / f"profile_{label}.png", pdf=pdf))
    if tables:
        lut = lookup_table(tables)
        written += [
            write_csv(out / "lookup_table.csv", lut),
            write_text(out / "lookup_table.md", to_markdown(lut)),
            write_text(
                out / "lookup_table.tex",
                to_latex(lut, "density (persons in view) -> mean speed (km/h) per road type"),
            ),
        ]
    check = built.inputs.sanity
    if check.fit is not None:
        written.append(save(sanity_figure(check.matches, check.fit), out / "sanity.png", pdf=pdf))
    else:
        say("no 3D matches in the drives: no sanity-check figure")
    result = built.result
    timelines = result.all_timelines()
    written += timeline_windows(timelines, scales, out, pdf=pdf, say=say)
    written.append(save(histogram_figure(timelines, scales), out / "histogram.png", pdf=pdf))
    written.append(save(binding_figure(result.metrics), out / "binding.png", pdf=pdf))
    shared = tables.get(group_name(PAPER_GROUPS["shared"]))
    findings = findings_markdown(
        profile_against_paper(shared) if shared is not None else None,
        sweep_summary(result.metrics),
        layers_summary(result.layers),
    )
    written.append(write_text(out / "findings.md", findings))
    if evaluation is not None:
        figure = evaluation_figure(_read_evaluation(evaluation))
        written.append(save(figure, out / "pedestrians_eval.png", pdf=pdf))
    overlay = best_overlay(ws.data)
    if overlay is not None:
        written.append(_jpeg_to_png(overlay, out / "overlay.png"))
    if tune:
        written += include_tune(ws.tune, ws.data, out, say=say)
    return written


def include_tune(
    tune_dir: Path, data: Path, out: Path, *, say: Callable[[str], None] = lambda _m: None
) -> list[Path]:
    """`csc tune`'s figure, table and config from TUNE_DIR copied into OUT (none there:
    nothing); a tuning older than a drive of DATA is copied with a note to rerun it."""
    from csc.atomic import write_bytes  # noqa: PLC0415
    from csc.tune.report import TUNE_MD, TUNE_PNG, TUNED_TOML  # noqa: PLC0415

    files = [tune_dir / name for name in (TUNE_PNG, TUNE_MD, TUNED_TOML)]
    if not all(f.is_file() for f in files):
        return []
    tuned = min(f.stat().st_mtime for f in files)
    sealed = [sealed_mtime(d) for d in extracted_drives(data)]
    if any(t is not None and t > tuned for t in sealed):
        say(f"{tune_dir} is older than the drives of {data}: rerun csc tune to update it")
    return [write_bytes(out / f.name, f.read_bytes()) for f in files]


def longest_run(road: np.ndarray, kind: str) -> tuple[int, int]:
    """[start, end) of the longest run of KIND in ROAD (0, 0 if absent)."""
    hit = np.concatenate(([False], road == kind, [False]))
    edges = np.flatnonzero(np.diff(hit.astype(np.int8)))
    if edges.size == 0:
        return 0, 0
    starts, ends = edges[::2], edges[1::2]
    k = int(np.argmax(ends - starts))
    return int(starts[k]), int(ends[k])


def timeline_windows(
    timelines: pd.DataFrame,
    scales: Sequence[float],
    out: Path,
    *,
    pdf: bool,
    say: Callable[[str], None],
) -> list[Path]:
    """The timeline over the longest shared (incl. semi-shared) and regular stretch."""
    scale = TIMELINE_SCALE if TIMELINE_SCALE in scales else float(scales[0])
    tl = timelines[timelines["scale"] == scale]
    written = []
    for label, kinds in PAPER_GROUPS.items():
        best: tuple[int, str, int, int] | None = None
        for drive, part in tl.groupby("drive", sort=True):
            road = np.where(part["road_type"].astype(str).isin(kinds), label, "")
            a, b = longest_run(road, label)
            if best is None or b - a > best[0]:
                best = (b - a, str(drive), a, b)
        if best is None or best[0] == 0:
            say(f"no {label} stretch in the replays: no timeline_{label}.png")
            continue
        _, drive, a, b = best
        part = tl[tl["drive"] == drive]
        t = part["t"].to_numpy()
        t0 = t[0]
        lo = max(0.0, t[a] - t0 - WINDOW_PAD_S)
        hi = min(t[-1] - t0, t[b - 1] - t0 + WINDOW_PAD_S, lo + WINDOW_MAX_S)
        fig = timeline_figure(part.drop(columns="drive"), drive, window_s=(lo, hi))
        written.append(save(fig, out / f"timeline_{label}.png", pdf=pdf))
    return written


def best_overlay(data: Path) -> Path | None:
    """The drive overlay with the most 3D matches in its pedestrians table."""
    best: tuple[int, Path] | None = None
    for folder in extracted_drives(data):
        jpg = folder / OVERLAY
        if jpg.is_file() and has_table(folder, PEDESTRIANS):
            n = count_rows(folder / PEDESTRIANS)
            if best is None or n > best[0]:
                best = (n, jpg)
    return best[1] if best else None


def _jpeg_to_png(src: Path, dest: Path) -> Path:
    import cv2  # noqa: PLC0415  (only when drawing)

    from csc.atomic import atomic_path  # noqa: PLC0415

    image = cv2.imread(str(src))
    if image is None:
        shutil.copyfile(src, dest.with_suffix(".jpg"))
        return dest.with_suffix(".jpg")
    with atomic_path(dest) as tmp:
        ok, data = cv2.imencode(".png", image)
        if ok:
            tmp.write_bytes(data.tobytes())
    return dest


def _read_evaluation(path: Path) -> pd.DataFrame:
    from csc.errors import CscError  # noqa: PLC0415

    try:
        table = pd.read_csv(path)
    except (OSError, ValueError) as err:
        raise CscError(f"{path}: unreadable evaluation table ({err})") from None
    needed = {"range_low_m", "range_high_m", "recall", "precision"}
    if not needed <= set(table.columns):
        raise CscError(
            f"{path}: not an evaluation table (needs {', '.join(sorted(needed))}); "
            "it is written by `python -m bench pedestrians`"
        )
    return table
