"""The rigid-fit inlier share: 1 for the truth however it is placed in the window, less for a bent map."""

from __future__ import annotations

import numpy as np
import pytest

from mapping import GridMismatchError, GridSpec, OccupancyGrid, Pose2, resample_onto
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


def _seen_from(truth: OccupancyGrid, pose: Pose2) -> OccupancyGrid:
    """The truth as a robot whose map frame sits at ``pose`` in the truth's frame would map it."""
    spec = GridSpec((320, 320), truth.resolution_m, Pose2(-8.0, -8.0, 0.0))
    return resample_onto(truth, spec, pose.inverse())


def test_a_turned_frame_fits_at_its_true_pose(truth):
    pose = Pose2(3.0, 2.0, np.radians(30.0))
    seen = _seen_from(truth, pose)
    assert seen.occupied.sum() > 500
    assert rigid_fit_inlier_share(truth, seen, pose) > 0.95
    # Searched from a prior 0.8 m and 5 degrees off, the fit is found again.
    assert rigid_fit_inlier_share(truth, seen, pose.compose(Pose2(0.5, -0.6, np.radians(5.0)))) > 0.95
    # The mirror-image turn is no fit at all.
    assert rigid_fit_inlier_share(truth, seen, Pose2(3.0, 2.0, np.radians(-30.0))) < 0.5


@pytest.fixture(scope="module")
def irregular() -> OccupancyGrid:
    """Rooms with walls at no common spacing, so that no shift but the true one fits."""
    r, c = np.indices((200, 240))
    walls = (r == 0) | (r == 199) | (c == 0) | (c == 239) | (r == 37) | (c == 53)
    walls |= ((r == 140) & (c > 30) & (c < 90)) | ((c == 170) & (r > 60)) | ((r == 95) & (c > 120))
    return OccupancyGrid.from_trinary(np.where(walls, 100, 0), 0.05)


def test_the_default_windows_bound_the_search(truth, irregular):
    # Just beyond the default windows (1.5 m, 10 degrees) the walls are not found again.
    assert rigid_fit_inlier_share(irregular, irregular, Pose2(0.0, 1.3, 0.0)) > 0.95
    assert rigid_fit_inlier_share(irregular, irregular, Pose2(0.0, 2.2, 0.0)) < 0.6
    off = Pose2(0.0, 0.0, np.radians(11.5))
    assert rigid_fit_inlier_share(irregular, irregular, off) < 0.7
    assert rigid_fit_inlier_share(irregular, irregular, off, turn_window_deg=14.0) > 0.95


def test_tolerance_counts_walls_within_it(truth):
    # No search (windows of zero): a copy displaced by 2 cells is within the default tolerance of
    # 2 cells (inclusive), one displaced by 3 cells is not, unless the tolerance says so.
    two = Pose2(0.0, 2 * 0.05, 0.0)
    three = Pose2(0.0, 3 * 0.05, 0.0)
    kw = {"xy_window_m": 0.0, "turn_window_deg": 0.0}
    assert rigid_fit_inlier_share(truth, truth, two, **kw) == pytest.approx(1.0, abs=0.01)
    assert rigid_fit_inlier_share(truth, truth, three, **kw) < 0.5
    assert rigid_fit_inlier_share(truth, truth, three, tolerance_cells=3.0, **kw) == pytest.approx(
        1.0, abs=0.01
    )


def test_nothing_to_fit_scores_zero_and_a_turned_truth_grid_is_refused(truth):
    empty = truth.with_logodds(np.zeros(truth.shape, np.float32))
    assert rigid_fit_inlier_share(truth, empty, Pose2(0.0, 0.0, 0.0)) == 0.0
    assert rigid_fit_inlier_share(empty, truth, Pose2(0.0, 0.0, 0.0)) == 0.0
    turned = OccupancyGrid(truth.logodds, truth.resolution_m, Pose2(0.0, 0.0, 0.1))
    with pytest.raises(GridMismatchError, match=r"axis-aligned, got origin \(0\.0, 0\.0, 0\.1\)"):
        rigid_fit_inlier_share(turned, truth, Pose2(0.0, 0.0, 0.0))
