"""Evaluation of the 3D pedestrians on a synthetic drive's ground truth (issue 7, item 7).

`python -m bench pedestrians [--minutes 3] [--seed 7] [--no-detector]` synthesizes (or
reuses, under `.bench/pedestrians/`) a drive and fuses its lidar scans three ways:

* **true boxes, every frame**: each scan with the true boxes of the synchronous camera
  frame (the synth's 10 Hz), what fusion can do with perfect boxes and timing;
* **true boxes, as extraction**: the frames extraction keeps (`[detector] camera_hz`,
  5 Hz by default), so every other scan is fused with a frame 0.1 s away: the figure
  the targets are about;
* **detector**: `csc.extract.extract_drives` with YOLOv3-tiny, scored from its
  `pedestrians.parquet`.

The true-box runs read the drive with `csc.bags.open_drive` and put it through
extraction's own serial core (`csc.extract.core.ExtractionCore`: which frames, which frame
per scan, within `[fusion] max_camera_offset_s`) and `FusionStage` (the fusion), with the
true boxes in place of the detector. Each run is
scored raw and after the sanity check (fitted over the run's matches, as `csc profile`
does) with `csc.fusion.evaluate`. A true pedestrian should be found in a scan when it has a
true box in the frame fused with that scan and the lidar puts `[fusion] min_box_points`
returns or more on it.

Printed: per range bin recall, precision and median position error, the pooled figures
within 15 m and beyond, the detector's own 2D recall (true boxes with a detection at
IoU >= 0.5) and the targets' verdict. Written: `.bench/pedestrians/per_bin.csv` (one
row per run, check and range bin) and `.bench/pedestrians/summary.csv` (one row per run and
check), for the figures.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.bags import open_drive
from csc.bags.records import ImageRecord
from csc.config import Config
from csc.extract.core import ExtractionCore
from csc.extract.pedestrians import FusionStage
from csc.extract.scans import FrameBoxes, measurement_time
from csc.fusion.evaluate import RANGE_BINS_M, median_error_m, pair, per_bin, summary
from csc.sanity import SanityError, fit_matches, keep_sane
from csc.tables import DETECTIONS, FRAMES, PEDESTRIANS, read_table

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / ".bench" / "pedestrians"
WITHIN_M = 15.0
TARGET_RECALL, TARGET_PRECISION, TARGET_ERROR_M = 0.9, 0.95, 0.3
SYNTH_HZ = 10.0
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Truth:
    """The ground truth of one synthetic drive (csc.synth.truth)."""

    frames: pd.DataFrame
    persons: pd.DataFrame
    scans: pd.DataFrame

    @classmethod
    def read(cls, bag: Path) -> Truth:
        stem = bag.with_suffix("")

        def table(kind: str) -> pd.DataFrame:
            return pd.read_parquet(stem.with_name(f"{stem.name}.truth.{kind}.parquet"))

        return cls(table("frames"), table("persons"), table("scans"))

    def frame_index_at(self, t: F64) -> npt.NDArray[np.int64]:
        """The truth frame index of each camera frame time (-1 where none is within 1 ms)."""
        ft = self.frames["t"].to_numpy(np.float64)
        order = np.argsort(ft)
        pick = nearest(ft[order], t)
        if pick is None:
            return np.full(len(t), -1, dtype=np.int64)
        index = self.frames["frame_index"].to_numpy(np.int64)[order][pick]
        return np.where(np.abs(ft[order][pick] - t) <= 1e-3, index, -1)

    def boxes(self, frame_index: int) -> npt.NDArray[np.float32]:
        rows = self.persons[self.persons["frame_index"] == frame_index]
        return rows[["x1", "y1", "x2", "y2"]].to_numpy(np.float32).reshape(-1, 4)


def nearest(sorted_t: F64, t: F64) -> npt.NDArray[np.intp] | None:
    """Per time in T, the position of the nearest time in SORTED_T (None if it is empty)."""
    n = len(sorted_t)
    if n == 0:
        return None
    j = np.searchsorted(sorted_t, t)
    lo, hi = np.clip(j - 1, 0, n - 1), np.clip(j, 0, n - 1)
    return np.where(np.abs(sorted_t[lo] - t) <= np.abs(sorted_t[hi] - t), lo, hi)


# -- the drive ----------------------------------------------------------------------------
def synth_drive(minutes: float, seed: int, folder: Path = CACHE) -> Path:
    """The bag of a cached synthetic drive (USyd layout), synthesized on first use."""
    from csc.synth.cache import synthesized  # noqa: PLC0415

    out = folder / f"synth-{minutes:g}min-seed{seed}"
    got = synthesized(
        out, minutes=minutes, seed=seed, layout="usyd", say=lambda m: print(m, flush=True)
    )
    return got.result.bag


# -- fusion with the true boxes --------------------------------------------------------------
def fuse_true_boxes(
    bag: Path, truth: Truth, config: Config, *, camera_hz: float
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(pedestrians, frames): extraction's fusion of the drive with the true boxes.

    The drive goes through extraction's own serial core (`ExtractionCore`) with the true
    boxes as its detector; the frames are those it keeps at CAMERA_HZ (`t`, `camera`,
    `frame_index`).
    """
    stage = FusionStage(config)
    at_hz = replace(config, detector=replace(config.detector, camera_hz=camera_hz))

    def true_boxes(r: ImageRecord) -> FrameBoxes:
        t = measurement_time(r.stamp_s, r.t_s)
        boxes = truth.boxes(int(truth.frame_index_at(np.array([t]))[0]))
        model = stage.calibrated.camera(r.camera)
        width, height = (model.width, model.height) if model is not None else (0, 0)
        scores = np.ones(len(boxes), dtype=np.float32)
        return FrameBoxes(r.camera, t, r.frame_index, width, height, boxes, scores)

    with open_drive(bag, config) as drive:
        core = ExtractionCore(
            at_hz, [c.camera for c in drive.plan.cameras], detecting=True, stage=stage
        )
        core.run(drive.records(), true_boxes)
    rows = stage.rows.table().to_pandas() if stage.rows.rows else _no_matches()
    frames = core.frames_table().select(["t", "camera", "frame_index"]).to_pandas()
    return rows, frames


def _no_matches() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype="float64") for c in ("t", "x", "y", "range")})


def truth_rows(truth: Truth, frame_t: F64, config: Config) -> pd.DataFrame:
    """truth.scans with `should_find`: visible in the frame fused with the scan, and hit.

    FRAME_T are the times of the frames the run fused (one camera); each scan takes the
    nearest within `[fusion] max_camera_offset_s`, as extraction's `NearestFrames` does.
    """
    scans = truth.scans.copy()
    st = scans["t"].to_numpy(np.float64)
    ft = np.sort(np.asarray(frame_t, dtype=np.float64))
    pick = nearest(ft, st)
    index = np.full(len(st), -1, dtype=np.int64)
    if pick is not None:
        near = ft[pick]
        ok = np.abs(near - st) <= config.fusion.max_camera_offset_s
        index = np.where(ok, truth.frame_index_at(near), -1)
    scans["frame_index"] = index
    seen = truth.persons[["frame_index", "person_id"]].drop_duplicates().assign(visible=True)
    scans = scans.merge(seen, on=["frame_index", "person_id"], how="left")
    scans["visible"] = scans["visible"].astype("boolean").fillna(False).astype(bool)
    scans["should_find"] = scans["visible"] & (scans["n_points"] >= config.fusion.min_box_points)
    return scans


# -- the detector's run ----------------------------------------------------------------------
def detector_run(bag: Path, config: Config) -> tuple[pd.DataFrame, pd.DataFrame] | None:
    """(pedestrians, frames) of `csc extract` on the drive (its manifest caches it)."""
    from csc.extract import extract_drives  # noqa: PLC0415

    out = CACHE / "extract"
    results = extract_drives([bag], out=out, config=config)
    if not results or results[0].status not in ("done", "skipped"):
        print(f"  extraction failed: {results[0].error if results else 'no drive'}")
        return None
    folder = out / results[0].drive
    return read_table(folder / PEDESTRIANS, (), None), read_table(folder / FRAMES, (), None)


def detector_recall(folder: Path, truth: Truth) -> dict[str, float]:
    """The detector in 2D: the share of true boxes (in the detected frames) with a detection
    centred inside them, and the median height of such detections over the true box's.

    The centre rather than IoU: on the synth's small sprites YOLOv3-tiny's boxes are
    centred on the person but much smaller than the person (OpenCV's Darknet gives the
    same), so IoU >= 0.5 would call nearly all of them misses.
    """
    det = read_table(folder / DETECTIONS, ("t", "x1", "y1", "x2", "y2"))
    frames = read_table(folder / FRAMES, ("t",))
    index = truth.frame_index_at(frames["t"].to_numpy(np.float64))
    persons = truth.persons[truth.persons["frame_index"].isin(index[index >= 0])]
    det_frame = truth.frame_index_at(det["t"].to_numpy(np.float64))
    det_box = det[["x1", "y1", "x2", "y2"]].to_numpy(np.float64)
    p_frame = persons["frame_index"].to_numpy(np.int64)
    p_box = persons[["x1", "y1", "x2", "y2"]].to_numpy(np.float64)
    ratio = np.full(len(persons), np.nan)
    for k in np.unique(p_frame):  # one pass per frame
        rows, found = np.flatnonzero(p_frame == k), det_box[det_frame == k]
        if not len(found):
            continue
        cu, cv = (found[:, 0] + found[:, 2]) / 2, (found[:, 1] + found[:, 3]) / 2
        t = p_box[rows]
        inside = (cu >= t[:, :1]) & (cu <= t[:, 2:3]) & (cv >= t[:, 1:2]) & (cv <= t[:, 3:4])
        h = np.where(inside, (found[:, 3] - found[:, 1])[None, :], -np.inf).max(axis=1)
        ratio[rows] = np.where(inside.any(axis=1), h / (t[:, 3] - t[:, 1]), np.nan)
    hit = np.isfinite(ratio)
    near = persons["range_m"].to_numpy() < WITHIN_M
    out = {}
    for name, sel in ((f"within {WITHIN_M:g} m", near), (f"beyond {WITHIN_M:g} m", ~near)):
        out[f"2D recall {name}"] = float(hit[sel].mean()) if sel.any() else np.nan
        both = sel & hit
        out[f"box height ratio {name}"] = float(np.median(ratio[both])) if both.any() else np.nan
    return out


# -- scoring ---------------------------------------------------------------------------------
def score(matches: pd.DataFrame, truth: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, float]]:
    """The per-bin table and the pooled figures (within WITHIN_M and beyond) of one run."""
    pairing = pair(matches, truth)
    table = per_bin(matches, truth, pairing, RANGE_BINS_M)
    pooled = summary(table, WITHIN_M)
    pooled[f"median error within {WITHIN_M:g} m"] = median_error_m(matches, pairing, 0, WITHIN_M)
    pooled[f"median error beyond {WITHIN_M:g} m"] = median_error_m(
        matches, pairing, WITHIN_M, RANGE_BINS_M[-1]
    )
    return table, pooled


def sane_only(matches: pd.DataFrame, config: Config) -> pd.DataFrame:
    """The matches the sanity check keeps, fitted over these matches (as `csc profile`)."""
    try:
        fit = fit_matches(matches, config)
    except SanityError:
        fit = None
    if fit is None:
        return matches.iloc[:0]
    return keep_sane(matches, fit)


def print_table(table: pd.DataFrame, pooled: dict[str, float], title: str) -> None:
    print(f"\n{title}")
    print("  range       true  found  recall   matches  correct  precision  median error")
    for r in table.itertuples():
        print(
            f"  {r.range_bin:<10} {r.n_true:5d}  {r.n_found:5d}  {_f(r.recall):>6}   "
            f"{r.n_matches:7d}  {r.n_correct:7d}  {_f(r.precision):>9}  {_f(r.median_error_m, 'm')}"
        )
    for part in ("within", "beyond"):
        key = f"{part} {WITHIN_M:g} m"
        print(
            f"  {key:<11} recall {_f(pooled[f'recall {key}'])}  precision "
            f"{_f(pooled[f'precision {key}'])}  median error "
            f"{_f(pooled[f'median error {key}'], 'm')}"
        )


def _f(value: object, unit: str = "") -> str:
    v = float(value)  # type: ignore[arg-type]
    return f"{v:.3f} {unit}".rstrip() if np.isfinite(v) else "-"


def verdict(pooled: dict[str, float], title: str) -> str:
    key = f"within {WITHIN_M:g} m"
    recall, precision = pooled[f"recall {key}"], pooled[f"precision {key}"]
    error = pooled[f"median error {key}"]
    ok = recall >= TARGET_RECALL and precision >= TARGET_PRECISION and error <= TARGET_ERROR_M
    return (
        f"targets within {WITHIN_M:g} m (recall >= {TARGET_RECALL}, precision >= "
        f"{TARGET_PRECISION}, median error <= {TARGET_ERROR_M} m), {title}: "
        f"{'met' if ok else 'NOT MET'} (recall {recall:.3f}, precision {precision:.3f}, "
        f"median error {error:.3f} m)"
    )


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench pedestrians", description=__doc__)
    parser.add_argument("--minutes", type=float, default=3.0, help="drive length (default 3)")
    parser.add_argument("--seed", type=int, default=7, help="synth seed (default 7)")
    parser.add_argument("--no-detector", action="store_true", help="skip the detector's run")
    args = parser.parse_args(list(argv))
    CACHE.mkdir(parents=True, exist_ok=True)
    config = Config()
    bag = synth_drive(args.minutes, args.seed)
    truth = Truth.read(bag)
    print(f"drive {bag} ({args.minutes:g} min, seed {args.seed})")
    runs: list[tuple[str, pd.DataFrame, pd.DataFrame]] = []
    for name, hz in (
        (f"true boxes, every frame ({SYNTH_HZ:g} Hz)", SYNTH_HZ),
        (
            f"true boxes, as extraction ({config.detector.camera_hz:g} Hz)",
            config.detector.camera_hz,
        ),
    ):
        start = time.perf_counter()
        matches, frames = fuse_true_boxes(bag, truth, config, camera_hz=hz)
        print(f"fused {name}: {len(matches)} matches in {time.perf_counter() - start:.1f} s")
        runs.append((name, matches, frames))
    recall_2d: dict[str, float] = {}
    if not args.no_detector:
        start = time.perf_counter()
        found = detector_run(bag, config)
        if found is not None:
            print(f"extracted with the detector in {time.perf_counter() - start:.1f} s")
            runs.append(("detector (YOLOv3-tiny)", *found))
            recall_2d = detector_recall(CACHE / "extract" / bag.stem, truth)
    tables, pooled_rows, verdicts = [], [], []
    for name, matches, frames in runs:
        rows = truth_rows(truth, frames["t"].to_numpy(np.float64), config)
        for check, m in (("raw", matches), ("after the sanity check", sane_only(matches, config))):
            table, pooled = score(m, rows)
            print_table(table, pooled, f"{name} ({check})")
            tables.append(table.assign(run=name, check=check))
            pooled_rows.append({"run": name, "check": check, **pooled})
            if name.startswith("true boxes") and check == "raw":
                verdicts.append(verdict(pooled, f"{name}, {check}"))
    if recall_2d:
        print("\ndetector, 2D: " + ", ".join(f"{k} {v:.3f}" for k, v in recall_2d.items()))
    print()
    print("\n".join(verdicts))
    per_bin_csv, summary_csv = CACHE / "per_bin.csv", CACHE / "summary.csv"
    pd.concat(tables, ignore_index=True).to_csv(per_bin_csv, index=False)
    pd.DataFrame(pooled_rows).to_csv(summary_csv, index=False)
    print(f"tables: {per_bin_csv.relative_to(ROOT)}, {summary_csv.relative_to(ROOT)}")
    return 0
