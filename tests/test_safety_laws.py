"""The safety measures' tables and summary that safety.py's docstrings state, with known
answers (what `make mutate` found unpinned): truth scans as a tracks table, the summary's
thresholds."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from csc.controller.safety import Safety, truth_tracks
from csc.track.tracker import TRACK_COLUMNS


def test_truth_scans_become_a_tracks_table_in_the_odometry_frame() -> None:
    # the car drives +x at 1 m/s; person 3 seen at 1, 2, 3 s, person 1 at 2 s (and at 20 s,
    # outside the odometry: dropped); rows in no particular order
    odometry = pd.DataFrame(
        {"t": [0.0, 10.0], "x": [0.0, 10.0], "y": [0.0, 0.0], "yaw": [0.0, 0.0]}
    )
    scans = pd.DataFrame(
        {
            "t": [2.0, 20.0, 3.0, 1.0, 2.0],
            "person_id": [3, 1, 3, 3, 1],
            "x": [5.0, 9.0, 5.0, 5.0, 8.0],
            "y": [2.0, 9.0, 4.0, 1.0, -1.0],
        }
    )
    got = truth_tracks(scans, odometry)
    assert list(got.columns) == list(TRACK_COLUMNS)
    assert got["t"].tolist() == [1.0, 2.0, 2.0, 3.0]
    assert got["track_id"].tolist() == [3, 1, 3, 3]
    assert got["x"].tolist() == pytest.approx([6.0, 10.0, 7.0, 8.0])
    assert got["y"].tolist() == pytest.approx([1.0, -1.0, 2.0, 4.0])
    # central differences per person, one-sided at the ends; one sighting: standing
    assert got["vx_mps"].tolist() == pytest.approx([1.0, 0.0, 1.0, 1.0])
    assert got["vy_mps"].tolist() == pytest.approx([1.0, 0.0, 1.5, 2.0])
    assert got["speed_mps"].tolist() == pytest.approx(
        [math.sqrt(2), 0.0, math.hypot(1, 1.5), math.sqrt(5)]
    )
    assert (got["pos_std_m"] == 0).all() and (got["vel_std_mps"] == 0).all()
    assert np.isinf(got["age_s"]).all() and got["confirmed"].all() and got["measured"].all()
    assert got["hits"].tolist() == [1] * 4 and got["misses"].tolist() == [0] * 4
    assert got["hits"].dtype == np.int64 and got["track_id"].dtype == np.int64
    assert got.index.tolist() == [0, 1, 2, 3]


def test_safety_summary_known_answer() -> None:
    s = Safety(np.array([0.0, 1.0, 4.0, 3.35]), np.array([np.inf, 2.0, 0.5, 1.0]))
    assert s.summary() == {
        "max_drac_mps2": 4.0,
        "steps_drac_serious": 1,  # above 3.35 m/s², not at it
        "min_ttc_s": 0.5,
        "steps_in_path": 3,
    }
    none = Safety(np.zeros(0), np.zeros(0)).summary()
    assert none == {
        "max_drac_mps2": 0.0,
        "steps_drac_serious": 0,
        "min_ttc_s": np.inf,
        "steps_in_path": 0,
    }
