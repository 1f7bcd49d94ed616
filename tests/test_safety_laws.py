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
    # the car drives +x at 1 m/s; person 0 seen at 1, 1.5, 2 s, person 1 at 1.5 s (and at
    # 20 s, outside the odometry: dropped); rows in no particular order
    odometry = pd.DataFrame(
        {"t": [0.0, 10.0], "x": [0.0, 10.0], "y": [0.0, 0.0], "yaw": [0.0, 0.0]}
    )
    scans = pd.DataFrame(
        {
            "t": [1.5, 20.0, 2.0, 1.0, 1.5],
            "person_id": [0, 1, 0, 0, 1],
            "x": [5.0, 9.0, 5.0, 5.0, 8.0],
            "y": [2.0, 9.0, 4.0, 1.0, -1.0],
        }
    )
    got = truth_tracks(scans, odometry)
    assert list(got.columns) == list(TRACK_COLUMNS)
    assert got["t"].tolist() == [1.0, 1.5, 1.5, 2.0]
    assert got["track_id"].tolist() == [0, 0, 1, 0]
    assert got["x"].tolist() == pytest.approx([6.0, 6.5, 9.5, 7.0])
    assert got["y"].tolist() == pytest.approx([1.0, 2.0, -1.0, 4.0])
    # central differences per person, one-sided at the ends; one sighting: standing
    assert got["vx_mps"].tolist() == pytest.approx([1.0, 1.0, 0.0, 1.0])
    assert got["vy_mps"].tolist() == pytest.approx([2.0, 3.0, 0.0, 4.0])
    assert got["speed_mps"].tolist() == pytest.approx(
        [math.sqrt(5), math.sqrt(10), 0.0, math.sqrt(17)]
    )
    assert (got["pos_std_m"] == 0).all() and (got["vel_std_mps"] == 0).all()
    assert np.isinf(got["age_s"]).all()
    assert got["confirmed"].tolist() == [True] * 4 and got["measured"].tolist() == [True] * 4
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


def test_ttc_of_a_person_walking_toward_the_car_counts_both_speeds() -> None:
    # car at 5 m/s, a person 13.5 m ahead of base_link (10 m from the bumper) walking at it
    # at 1 m/s: TTC = 10 / (5 + 1) s; DRAC needs only the car's own 5 m/s stopped: 25 / 20
    from csc.config import Config
    from csc.controller.safety import safety_of
    from csc.units import MPS_TO_KPH
    from tests.test_path_layer import _track_for, _truth, straight_paths

    paths, arc = straight_paths(1, 5.0)
    truth = _truth(np.array([0.0, 0.1]), np.array([13.5, 13.4]), np.zeros(2))
    got = safety_of(np.array([5.0 * MPS_TO_KPH]), _track_for(paths, arc, 1), truth, Config())
    np.testing.assert_allclose(got.ttc_s, [10.0 / 6.0])
    np.testing.assert_allclose(got.drac_mps2, [1.25])
