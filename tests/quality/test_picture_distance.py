"""The ψ yardstick: a hand-computed example, properties, and an independent check."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from benchmarks.perf.psi import psi_scipy
from mapping import GridMismatchError, OccupancyGrid, Pose2
from quality.metrics import acceptance_index, picture_distance


def test_hand_computed_example():
    """3x3 maps, free everywhere but one occupied cell: (0,0) in truth, (2,2) in test.

    occupied true->test: |0-2| + |0-2| = 4 (one cell, mean 4); test->true: 4.
    free true->test: truth's free cell (2,2) is occupied in test; its nearest
    test-free cell is (1,2) at distance 1; the 7 other cells are 0: mean 1/8.
    free test->true: symmetric, 1/8. ψ = 4 + 4 + 1/8 + 1/8 = 8.25 cells,
    and 0.825 m at 0.1 m per cell.
    """
    t = np.zeros((3, 3))
    t[0, 0] = 100
    m = np.zeros((3, 3))
    m[2, 2] = 100
    psi = picture_distance(OccupancyGrid.from_trinary(t, 0.1), OccupancyGrid.from_trinary(m, 0.1))
    assert psi.psi_cells == pytest.approx(8.25)
    assert psi.psi_m == pytest.approx(0.825)
    assert psi.terms["occupied_true_to_test"] == 4.0
    assert psi.terms["free_test_to_true"] == pytest.approx(0.125)


def test_absent_class_costs_h_plus_w():
    t = OccupancyGrid.from_trinary(np.zeros((4, 6)), 0.1)  # all free
    m = OccupancyGrid.from_trinary(np.full((4, 6), -1), 0.1)  # all unknown
    psi = picture_distance(t, m)
    assert psi.terms["free_true_to_test"] == 10 and psi.terms["free_test_to_true"] == 10
    assert psi.terms["occupied_true_to_test"] == 0  # absent in both


def test_mask_restricts_the_truth():
    t = np.zeros((5, 5))
    t[:, 4] = 100
    m = np.full((5, 5), -1)
    m[:, :3] = 0
    mask = np.zeros((5, 5), bool)
    mask[:, :3] = True
    g_t, g_m = OccupancyGrid.from_trinary(t, 0.1), OccupancyGrid.from_trinary(m, 0.1)
    assert picture_distance(g_t, g_m, mask=mask).psi_cells == 0.0
    assert picture_distance(g_t, g_m).psi_cells > 0.0


def test_shape_mismatch_is_an_error():
    with pytest.raises(GridMismatchError):
        picture_distance(
            OccupancyGrid.from_trinary(np.zeros((2, 2)), 0.1),
            OccupancyGrid.from_trinary(np.zeros((3, 2)), 0.1),
        )


trinary = arrays(
    np.int8, st.tuples(st.integers(1, 12), st.integers(1, 12)), elements=st.sampled_from([-1, 0, 100])
)


@given(trinary, st.data())
def test_properties(a, data):
    b = data.draw(arrays(np.int8, a.shape, elements=st.sampled_from([-1, 0, 100])))
    ga, gb = OccupancyGrid.from_trinary(a, 0.05), OccupancyGrid.from_trinary(b, 0.05)
    ab, ba = picture_distance(ga, gb).psi_cells, picture_distance(gb, ga).psi_cells
    assert ab >= 0
    assert ab == pytest.approx(ba)
    same = np.array_equal(ga.occupied, gb.occupied) and np.array_equal(ga.free, gb.free)
    assert (ab == 0) == same
    assert picture_distance(ga, ga).psi_cells == 0


@given(
    arrays(np.int8, st.tuples(st.integers(2, 12), st.integers(2, 12)), elements=st.sampled_from([0, 100])),
    st.data(),
)
def test_matches_independent_distance_transform(a, data):
    b = data.draw(arrays(np.int8, a.shape, elements=st.sampled_from([0, 100])))
    a[0, 0], b[0, 0], a[-1, -1], b[-1, -1] = 0, 0, 100, 100  # both classes present in both maps
    ga, gb = OccupancyGrid.from_trinary(a, 0.05), OccupancyGrid.from_trinary(b, 0.05)
    assert picture_distance(ga, gb).psi_cells == pytest.approx(psi_scipy(ga, gb))


def test_acceptance_index_is_one_for_identical_maps():
    g = OccupancyGrid.from_trinary(np.array([[0, 100, -1]]), 0.1)
    assert acceptance_index(g, g) == 1.0


@pytest.mark.parametrize("shift_m", [0.5, 1e-6])
def test_grids_with_different_origins_are_refused(shift_m):
    lo = np.zeros((20, 20), np.float32)
    lo[5] = 5.0
    a = OccupancyGrid(lo, 0.05)
    b = OccupancyGrid(lo, 0.05, Pose2(shift_m, 0.0, 0.0))
    with pytest.raises(GridMismatchError, match="share one grid"):
        picture_distance(a, b)
    assert picture_distance(a, OccupancyGrid(lo, 0.05)).psi_cells == 0.0
