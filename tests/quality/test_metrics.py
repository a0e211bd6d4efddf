"""ψ and ω beyond the hand example: the grid checks, the mask, the terms and the acceptance index."""

import numpy as np
import pytest

from mapping import GridMismatchError, OccupancyGrid
from quality.metrics import (
    PictureDistance,
    acceptance_index,
    balanced_accuracy,
    l1_distance_to,
    mean_class_distance,
    picture_distance,
)


def tri(rows, res=0.1):
    return OccupancyGrid.from_trinary(np.array(rows), res)


def test_different_resolutions_are_refused_even_on_equal_shapes():
    a, b = tri([[100, 0, 0]], 0.1), tri([[100, 0, 0]], 0.05)
    with pytest.raises(GridMismatchError, match="share one grid"):
        picture_distance(a, b)
    with pytest.raises(GridMismatchError, match="share one grid"):
        acceptance_index(a, b)


def test_a_mask_of_the_wrong_shape_is_refused():
    t = tri([[100, 0, 0]])
    with pytest.raises(GridMismatchError, match="mask shape"):
        picture_distance(t, t, mask=np.ones((1, 2), bool))


def test_mask_keeps_the_truth_inside_it_only():
    """Truth: wall at col 0, free elsewhere; test: all free. Masking col 0 away removes the wall terms."""
    t, m = tri([[100, 0, 0, 0]]), tri([[0, 0, 0, 0]])
    full = picture_distance(t, m)
    assert full.terms["occupied_true_to_test"] == 5.0  # absent from the test map: H + W = 1 + 4
    masked = picture_distance(t, m, mask=np.array([[False, True, True, True]]))
    assert masked.terms["occupied_true_to_test"] == 0.0 and masked.terms["occupied_test_to_true"] == 0.0
    # The unmasked test cell at col 0 is 1 cell from the masked truth's nearest free cell.
    assert masked.terms["free_test_to_true"] == pytest.approx(0.25)
    assert masked.psi_cells == pytest.approx(0.25) and masked.psi_m == pytest.approx(0.025)


def test_terms_are_directed_and_named():
    """Truth walls at cols 0 and 4; the test map has only the one at col 0 (col 4 is free there)."""
    t, m = tri([[100, 0, 0, 0, 100]]), tri([[100, 0, 0, 0, 0]])
    d = picture_distance(t, m)
    assert set(d.terms) == {
        "occupied_true_to_test",
        "occupied_test_to_true",
        "free_true_to_test",
        "free_test_to_true",
    }
    assert d.terms["occupied_true_to_test"] == pytest.approx(2.0)  # (0 + 4) / 2: the missing wall
    assert d.terms["occupied_test_to_true"] == 0.0  # every test wall is a true wall
    assert d.terms["free_true_to_test"] == 0.0
    assert d.terms["free_test_to_true"] == pytest.approx(0.25)  # test-free col 4 is 1 from col 3
    assert d.psi_cells == pytest.approx(2.25)
    assert d.as_dict() == {"psi_cells": d.psi_cells, "psi_m": d.psi_m, **d.terms}
    assert isinstance(d, PictureDistance) and d.psi_m == pytest.approx(0.225)


def test_l1_distance_is_manhattan_to_the_nearest_true_cell():
    mask = np.zeros((3, 4), bool)
    mask[0, 0] = True
    want = np.add.outer(np.arange(3), np.arange(4)).astype(np.float32)
    np.testing.assert_array_equal(l1_distance_to(mask), want)


def test_mean_class_distance_conventions():
    empty, one = np.zeros((2, 3), bool), np.zeros((2, 3), bool)
    one[1, 2] = True
    assert mean_class_distance(empty, empty) == 0.0
    assert mean_class_distance(one, empty) == 5.0 and mean_class_distance(empty, one) == 5.0  # H + W
    two = one.copy()
    two[0, 0] = True
    assert mean_class_distance(two, one) == pytest.approx(1.5)  # (0 + 3) / 2
    assert mean_class_distance(one, two) == 0.0


def test_acceptance_index_counts_agreements_and_disagreements():
    a = tri([[100, 100, 0, 0, -1, 0]])
    b = tri([[100, 0, 0, 100, 0, -1]])
    # Both known: cols 0-3; agree at 0 (occupied) and 2 (free), disagree at 1 and 3.
    assert acceptance_index(a, b) == pytest.approx(0.5)
    assert acceptance_index(a, b) == acceptance_index(b, a)
    c = tri([[0, 0, 0, 0, -1, 0]])
    assert acceptance_index(a, c) == pytest.approx(3 / 5)  # occupied vs free counts as a disagreement
    assert acceptance_index(tri([[100, -1]]), tri([[-1, 0]])) == 0.0  # no commonly known cell


def test_a_mask_of_zeros_and_ones_is_read_as_booleans():
    t, m = tri([[100, 0, 0, 0]]), tri([[0, 0, 0, 0]])
    as_bool = picture_distance(t, m, mask=np.array([[False, True, True, True]]))
    as_int = picture_distance(t, m, mask=np.array([[0, 1, 1, 1]]))
    assert as_int == as_bool


def test_balanced_accuracy_is_the_mean_recall():
    assert balanced_accuracy([[8, 2], [0, 90]]) == pytest.approx(0.9)  # recalls 0.8 and 1.0
    assert balanced_accuracy([[1, 0], [0, 1]]) == 1.0
    assert balanced_accuracy([[3, 1], [2, 2]]) == pytest.approx((0.75 + 0.5) / 2)
    assert balanced_accuracy([[0, 0], [5, 5]]) == pytest.approx(0.25)  # a class without fragments counts 0
    assert balanced_accuracy(np.array([[2, 2], [1, 3]], np.int64)) == pytest.approx((0.5 + 0.75) / 2)


def test_grids_with_other_origins_are_refused_not_compared_cell_by_cell():
    # The same cells 5 m apart are different maps: ψ must not call them equal (it did: 0).
    from mapping import GridMismatchError, OccupancyGrid, Pose2
    from quality.metrics import picture_distance

    cells = np.zeros((20, 20))
    cells[5, :] = 100
    a = OccupancyGrid.from_trinary(cells, 0.05)
    b = OccupancyGrid.from_trinary(cells, 0.05, Pose2(5.0, 0.0, 0.0))
    with pytest.raises(GridMismatchError, match=r"origin \(5.0, 0.0, 0.0\)"):
        picture_distance(a, b)
