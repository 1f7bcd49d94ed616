"""The search: each layer fitted per road type, leave-one-drive-out, safety a hard limit.

* the paper's layer has one parameter, k: a log-spaced grid over `[tune] k_min..k_max`,
  then `scipy.optimize.minimize_scalar` (bounded Brent, in log k) between the grid
  neighbours of the best safe point;
* the path layer has two, its lateral slow-down reach `lateral_margin_m` and its conflict
  margin in time `time_margin_s`: a scrambled Sobol design (`scipy.stats.qmc`) of
  `[tune] path_points` points over `[0, lateral_margin_max_m] x [0, time_margin_max_s]`,
  plus the config's own values. Every point costs one replay of every drive, and the folds
  and road types all share them.

The loss is the 1-Wasserstein distance between the final and the driver's speeds on the
steps with pedestrians; a point is *feasible* when, on the drives fitted, no step is above
the DRAC limit and no braking event the driver made for a person in the path goes
unanswered. The best feasible point wins; none feasible is a TuneError.

Leave-one-drive-out: for each drive, the fit on all the others is scored on it (held out).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import minimize_scalar
from scipy.stats import qmc

from csc.config import Config
from csc.errors import CscError
from csc.roads import PROFILE_ROADS
from csc.tune.evaluate import LAYERS, Candidate, Tally, evaluate
from csc.tune.inputs import TuneDrive

PAPER_BASELINE_K = 3.0  # the paper's middle value, the held-out target's yardstick
UNSAFE = 1e9  # the loss Brent sees at an infeasible point (it is never chosen)
ALL = "all"


class TuneError(CscError):
    """Nothing to tune, or no safe parameter set."""


class Evaluations:
    """Every candidate's tallies per drive, computed once and shared by folds and roads."""

    def __init__(
        self,
        drives: Sequence[TuneDrive],
        config: Config,
        progress: Callable[[Candidate], None] = lambda _c: None,
    ) -> None:
        self.drives = tuple(drives)
        self.config = config
        self.progress = progress
        self.cache: dict[Candidate, list[dict[str, Tally]]] = {}

    def tallies(self, candidate: Candidate) -> list[dict[str, Tally]]:
        """CANDIDATE over every drive (computed on first use)."""
        if candidate not in self.cache:
            self.cache[candidate] = [evaluate(d, candidate, self.config) for d in self.drives]
            self.progress(candidate)
        return self.cache[candidate]

    def pooled(self, candidate: Candidate, road: str, drives: Sequence[int]) -> Tally:
        """CANDIDATE's tally on ROAD over the drives numbered DRIVES."""
        per_drive = self.tallies(candidate)
        total = Tally.empty()
        for i in drives:
            total = total + per_drive[i][road]
        return total


def paper_grid(config: Config) -> list[Candidate]:
    """The paper layer's k grid (log-spaced)."""
    tc = config.tune
    ks = np.geomspace(tc.k_min, tc.k_max, tc.k_points)
    return [Candidate.paper(float(k)) for k in ks]


def path_design(config: Config) -> list[Candidate]:
    """The path layer's Sobol design over its two margins, and the config's own values."""
    tc = config.tune
    sobol = qmc.Sobol(d=2, scramble=True, seed=tc.seed)
    unit = sobol.random_base2(int(math.log2(tc.path_points)))
    lat = unit[:, 0] * tc.lateral_margin_max_m
    tim = unit[:, 1] * tc.time_margin_max_s
    own = Candidate.path(config.path.lateral_margin_m, config.path.time_margin_s)
    design = [Candidate.path(round(a, 3), round(b, 3)) for a, b in zip(lat, tim, strict=True)]
    return [own, *design]


def baseline(layer: str, config: Config) -> Candidate:
    """What a tuned point is compared with: k = 3, or the path layer's configured margins."""
    if layer == "paper":
        return Candidate.paper(PAPER_BASELINE_K)
    return Candidate.path(config.path.lateral_margin_m, config.path.time_margin_s)


def space(layer: str, config: Config) -> list[Candidate]:
    """LAYER's search points before any refinement."""
    return paper_grid(config) if layer == "paper" else path_design(config)


def fit(ev: Evaluations, layer: str, road: str, drives: Sequence[int]) -> Candidate | None:
    """LAYER's best feasible point on ROAD over DRIVES (None: no point is feasible)."""
    points = space(layer, ev.config)
    scored = [(ev.pooled(c, road, drives), c) for c in points]
    safe = [(t.wasserstein_kph, c) for t, c in scored if t.feasible]
    if not safe:
        return None
    best_w, best = min(safe, key=lambda wc: (wc[0], wc[1]))
    if layer != "paper":
        return best
    i = points.index(best)
    lo, hi = (points[j].k or math.nan for j in (max(i - 1, 0), min(i + 1, len(points) - 1)))

    def loss(log_k: float) -> float:
        t = ev.pooled(Candidate.paper(round(math.exp(log_k), 4)), road, drives)
        return t.wasserstein_kph if t.feasible else UNSAFE

    if hi > lo:
        res = minimize_scalar(
            loss, bounds=(math.log(lo), math.log(hi)), method="bounded", options={"xatol": 5e-3}
        )
        refined = Candidate.paper(round(math.exp(float(res.x)), 4))
        t = ev.pooled(refined, road, drives)
        if t.feasible and t.wasserstein_kph < best_w:
            return refined
    return best


@dataclass(frozen=True)
class Fold:
    """One held-out drive: the point fitted on the others, its score there (`train`) and on
    the held-out drive (`held`), and the baseline's score on the held-out drive."""

    held_out: str
    fitted: Candidate | None
    train: Tally | None
    held: Tally | None
    baseline_held: Tally


@dataclass(frozen=True)
class RoadFit:
    """One layer on one road type: tuned on every drive, and its folds."""

    road: str
    layer: str
    tuned: Candidate
    in_sample: Tally
    baseline: Candidate
    baseline_in: Tally
    folds: tuple[Fold, ...]


@dataclass(frozen=True)
class TuneResult:
    """Everything `csc tune` found (no files)."""

    drives: tuple[str, ...]
    references: dict[str, str]  # drive -> "truth" | "tracks"
    fits: tuple[RoadFit, ...]
    skipped: dict[str, str]  # road type -> why it was not fitted
    points: pd.DataFrame  # every evaluated point, scored on every fit set (tune.csv)
    step_s: float
    n_evaluations: int


def _enough(t: Tally, config: Config) -> bool:
    return t.n_present * config.controller.step_s >= config.tune.min_seconds


def check_space(config: Config) -> None:
    """A search space that cannot be searched is a TuneError naming the key."""
    tc = config.tune
    if tc.k_max <= tc.k_min:
        raise TuneError(f"[tune] k_max = {tc.k_max:g} must be above k_min = {tc.k_min:g}")


def tune(
    drives: Sequence[TuneDrive],
    config: Config,
    *,
    progress: Callable[[Candidate], None] = lambda _c: None,
    say: Callable[[str], None] = lambda _m: None,
) -> TuneResult:
    """Fit both layers per road type on DRIVES, leave-one-drive-out (no files)."""
    check_space(config)
    if not drives or not any(d.present.any() for d in drives):
        raise TuneError(
            "no drive has steps with pedestrians in view: nothing to fit the controller to "
            "(csc tune needs drives with a camera count or 3D pedestrians)"
        )
    ev = Evaluations(drives, config, progress)
    every = list(range(len(drives)))
    names = tuple(d.name for d in drives)
    fits: list[RoadFit] = []
    skipped: dict[str, str] = {}
    for road in PROFILE_ROADS:
        have = ev.pooled(baseline("paper", config), road, every)
        if have.n_present == 0:
            continue  # not driven with pedestrians: nothing to say
        if not _enough(have, config):
            seconds = have.n_present * config.controller.step_s
            skipped[road] = (
                f"{seconds:.0f} s with pedestrians, fewer than [tune] min_seconds = "
                f"{config.tune.min_seconds:g}"
            )
            say(f"{road}: skipped ({skipped[road]})")
            continue
        for layer in LAYERS:
            say(f"{road}: fitting the {layer} layer on {len(drives)} drive(s)")
            fits.append(_fit_road(ev, layer, road, every, names))
    if not fits:
        raise TuneError(
            "no road type has enough time with pedestrians to fit: "
            + "; ".join(f"{r}: {why}" for r, why in skipped.items())
        )
    return TuneResult(
        drives=names,
        references={d.name: d.reference for d in drives},
        fits=tuple(fits),
        skipped=skipped,
        points=points_table(ev, names, fits),
        step_s=config.controller.step_s,
        n_evaluations=len(ev.cache),
    )


def _fit_road(
    ev: Evaluations, layer: str, road: str, every: list[int], names: tuple[str, ...]
) -> RoadFit:
    tuned = fit(ev, layer, road, every)
    base = baseline(layer, ev.config)
    if tuned is None:
        worst = min(
            (ev.pooled(c, road, every) for c in space(layer, ev.config)),
            key=lambda t: (t.n_missed, t.n_drac_over),
        )
        raise TuneError(
            f"{road}: no {layer}-layer setting in the search space is safe on these drives "
            f"(the safest: {worst.why_infeasible()}); widen [tune] (k_min, or the margins' "
            f"ranges) or check the drives' braking events and reference"
        )
    folds = []
    for i in every if len(every) > 1 else []:
        rest = [j for j in every if j != i]
        held_base = ev.pooled(base, road, [i])
        train_have = ev.pooled(base, road, rest)
        got = fit(ev, layer, road, rest) if _enough(train_have, ev.config) else None
        if held_base.n_present == 0:
            continue  # the held-out drive has no pedestrians on this road type
        folds.append(
            Fold(
                held_out=names[i],
                fitted=got,
                train=ev.pooled(got, road, rest) if got is not None else None,
                held=ev.pooled(got, road, [i]) if got is not None else None,
                baseline_held=held_base,
            )
        )
    return RoadFit(
        road=road,
        layer=layer,
        tuned=tuned,
        in_sample=ev.pooled(tuned, road, every),
        baseline=base,
        baseline_in=ev.pooled(base, road, every),
        folds=tuple(folds),
    )


POINT_COLUMNS = (
    "layer",
    "road_type",
    "drives",
    "k",
    "lateral_margin_m",
    "time_margin_s",
    "wasserstein_kph",
    "mean_abs_diff_kph",
    "share_slower_2kph",
    "min_ttc_s",
    "seconds_ttc_below_3s",
    "max_drac_mps2",
    "steps_drac_over",
    "events_in_path",
    "events_missed",
    "feasible",
    "seconds_with_pedestrians",
    "chosen",
)


def tally_row(t: Tally, step_s: float) -> dict[str, object]:
    """A tally's scores as a row of tune.csv (and of tune.md's tables)."""
    return {
        "wasserstein_kph": t.wasserstein_kph,
        "mean_abs_diff_kph": t.mean_abs_diff_kph,
        "share_slower_2kph": t.share_slower,
        "min_ttc_s": t.min_ttc_s,
        "seconds_ttc_below_3s": t.n_ttc_short * step_s,
        "max_drac_mps2": t.max_drac_mps2,
        "steps_drac_over": t.n_drac_over,
        "events_in_path": t.n_events,
        "events_missed": t.n_missed,
        "feasible": t.feasible,
        "seconds_with_pedestrians": t.n_present * step_s,
    }


def points_table(ev: Evaluations, names: tuple[str, ...], fits: Sequence[RoadFit]) -> pd.DataFrame:
    """Every evaluated point on every fitted road type, scored on every drive set: all
    drives (`all`), all but one (`without D`: a fold's fit) and one (`D`: held out)."""
    sets: list[tuple[str, list[int]]] = [(ALL, list(range(len(names))))]
    if len(names) > 1:
        for i, n in enumerate(names):
            sets += [(f"without {n}", [j for j in range(len(names)) if j != i]), (n, [i])]
    chosen: set[tuple[str, str, str, Candidate | None]] = {
        (f.road, f.layer, ALL, f.tuned) for f in fits
    }
    chosen |= {
        (f.road, f.layer, f"without {fo.held_out}", fo.fitted) for f in fits for fo in f.folds
    }
    rows = []
    roads = list(dict.fromkeys(f.road for f in fits))
    for cand in sorted(ev.cache):
        for road in roads:
            for label, idx in sets:
                t = ev.pooled(cand, road, idx)
                rows.append(
                    {
                        "layer": cand.layer,
                        "road_type": road,
                        "drives": label,
                        "k": cand.k,
                        "lateral_margin_m": cand.lateral_margin_m,
                        "time_margin_s": cand.time_margin_s,
                        **tally_row(t, ev.config.controller.step_s),
                        "chosen": (road, cand.layer, label, cand) in chosen,
                    }
                )
    return pd.DataFrame(rows, columns=list(POINT_COLUMNS))
