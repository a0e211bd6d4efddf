"""The rigid-fit inlier share: 1 for the truth however it is placed in the window, less for a bent map."""

from __future__ import annotations

import numpy as np
import pytest

from mapping import OccupancyGrid, Pose2, resample_onto
from quality.metrics import rigid_fit_inlier_share


@pytest.fixture(scope="module")
def truth() -> OccupancyGrid:
    r, c = np.indices((200, 240))
    rooms = np.where((r % 50 == 0) | (c % 60 == 0) | ((r == 120) & (c > 30) & (c < 90)), 100, 0)
    return OccupancyGrid.from_trinary(rooms, 0.05)


def test_the_truth_fits_itself_and_a_displaced_copy_is_found(truth):
    assert rigid_fit_inlier_share(truth, truth, Pose2(0.0, 0.0, 0.0)) == pytest.approx(1.0)
    # Given a pose off by 0.9 m and 6 degrees, within the window: the fit is found again.
    off = Pose2(0.7, -0.6, np.radians(6.0))
    assert rigid_fit_inlier_share(truth, truth, off) > 0.95
    # Beyond the window it is not.
    assert rigid_fit_inlier_share(truth, truth, off, xy_window_m=0.2, turn_window_deg=1.0) < 0.6


def test_a_map_of_two_pieces_turned_apart_has_no_rigid_fit(truth):
    half = truth.logodds.copy()
    half[:, 120:] = 0.0
    other = truth.logodds.copy()
    other[:, :120] = 0.0
    left = truth.with_logodds(half)
    turned_right = resample_onto(truth.with_logodds(other), truth.spec, Pose2(2.0, -1.5, np.radians(9.0)))
    bent = truth.with_logodds(np.where(left.known, left.logodds, turned_right.logodds))
    share = rigid_fit_inlier_share(truth, bent, Pose2(0.0, 0.0, 0.0))
    assert 0.3 < share < 0.85
