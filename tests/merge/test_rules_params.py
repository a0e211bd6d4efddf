"""The merge rules' parameters and edge cases: sharpness, the occupied bar, rejection, fills, the registry."""

from __future__ import annotations

import numpy as np
import pytest

from mapping import LOGODDS_LIMIT, ConfigError, GridMismatchError, OccupancyGrid
from merge import RuleParams, get_rule, merge_aligned
from merge.rules import (
    DEFAULT_PARAMS,
    RULES,
    Fusion,
    fuse_max,
    fuse_naive,
    fuse_prune,
    fuse_reject,
    fuse_weighted,
)


def cells(*maps):
    """(N, 1, C) log-odds of N maps over C cells, and which are known (0 = unknown)."""
    lo = np.array([[m] for m in maps], np.float32)
    return lo, lo != 0


def quality(*maps):
    return np.array([[m] for m in maps], np.float64)


def logistic(x):
    return 1.0 / (1.0 + np.exp(-x))


def test_default_parameters_are_the_documented_choice():
    """RuleParams' docstring: k = 10 and an occupied bar of 0.15 were chosen on training-side pairs,
    reject_below 0.2 measured against the seed's 0.5 (office pairs, seeds 6-16)."""
    assert (DEFAULT_PARAMS.sharpness, DEFAULT_PARAMS.occupied_share, DEFAULT_PARAMS.reject_below) == (
        10.0,
        0.15,
        0.2,
    )
    assert RuleParams() == DEFAULT_PARAMS
    # The docstring's figures: with k = 10, differences of 0.1 and 0.3 give 0.73 and 0.95.
    lo, known = cells([-2.0], [-4.0])
    for diff, w_a in ((0.1, 0.73), (0.3, 0.95)):
        w = fuse_weighted(lo, known, quality([0.5 + diff], [0.5])).weights[0, 0, 0]
        assert w == pytest.approx(w_a, abs=0.005)


@pytest.mark.parametrize("k", [0.0, 1.0, 4.0, 10.0, 30.0])
def test_sharpness_sets_the_weights_of_a_two_map_merge(k):
    """Both maps call the cell free: its log-odds is the logistic-weighted mean (module docstring)."""
    lo, known = cells([-2.0], [-4.0])
    q = quality([0.7], [0.5])
    fused = fuse_weighted(lo, known, q, RuleParams(sharpness=k))
    w = logistic(k * 0.2)
    assert fused.weights[0, 0, 0] == pytest.approx(w, rel=1e-6)
    assert fused.logodds[0, 0] == pytest.approx(-2.0 * w - 4.0 * (1 - w), rel=1e-6)


def test_a_sharper_softmax_moves_the_merge_towards_the_better_map():
    lo, known = cells([-2.0], [-4.0])
    q = quality([0.7], [0.5])
    merged = [
        float(fuse_weighted(lo, known, q, RuleParams(sharpness=k)).logodds[0, 0]) for k in (0, 2, 5, 10, 40)
    ]
    assert merged[0] == pytest.approx(-3.0)  # k = 0: equal weights whatever the qualities
    assert all(a < b for a, b in zip(merged, merged[1:], strict=False))  # towards A's -2 as k grows
    assert merged[-1] == pytest.approx(-2.0, abs=1e-3)


def test_sharpness_decides_a_disagreement():
    """Wall (A, quality 0.3) against free (B, 0.5): w_A = logistic(-0.2 k) meets the 0.15 bar for small k"""
    lo, known = cells([4.0], [-4.0])
    q = quality([0.3], [0.5])
    got = [
        float(fuse_weighted(lo, known, q, RuleParams(sharpness=k)).logodds[0, 0])
        for k in (1.0, 8.0, 9.0, 20.0)
    ]
    # logistic(-0.2) = 0.45, logistic(-1.6) = 0.168 >= 0.15, logistic(-1.8) = 0.142 < 0.15,
    # logistic(-4) = 0.018.
    assert got == [4.0, 4.0, -4.0, -4.0]


def test_the_occupied_bar_is_inclusive_and_follows_occupied_share():
    lo, known = cells([4.0], [-4.0])
    q = quality([0.5], [0.5])  # equal weights: the wall holds exactly half
    assert fuse_weighted(lo, known, q, RuleParams(occupied_share=0.5)).logodds[0, 0] == 4.0
    assert fuse_weighted(lo, known, q, RuleParams(occupied_share=0.51)).logodds[0, 0] == -4.0
    assert fuse_weighted(lo, known, q, RuleParams(occupied_share=1.0)).logodds[0, 0] == -4.0


def test_the_vote_averages_only_the_winners_and_weights_sum_to_one():
    lo, known = cells([3.0, -2.0, 0.0], [5.0, 0.0, 0.0], [-4.0, -3.0, 0.0])
    q = quality([0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [0.5, 0.5, 0.5])
    f = fuse_weighted(lo, known, q)
    assert f.logodds[0].tolist() == pytest.approx([4.0, -2.5, 0.0])  # occupied wins with 2/3 of the weight
    np.testing.assert_allclose(f.weights[:, 0, 0], [0.5, 0.5, 0.0])
    np.testing.assert_allclose(f.weights[:, 0, 1], [0.5, 0.0, 0.5])
    np.testing.assert_array_equal(f.weights[:, 0, 2], [0.0, 0.0, 0.0])  # nobody knows the cell
    assert f.weights.dtype == np.float32 and f.logodds.dtype == np.float32


def test_nan_quality_fill_is_the_maps_mean_and_an_unscored_map_is_half():
    lo, known = cells([4.0, 4.0, 4.0], [-4.0, -4.0, -4.0])
    # A: scored 0.9 and 0.3 on two known cells (mean 0.6) and NaN on the third; B: all NaN -> 0.5.
    q = quality([0.9, 0.3, np.nan], [np.nan, np.nan, np.nan])
    w = fuse_weighted(lo, known, q, RuleParams(sharpness=10.0, occupied_share=1.0)).weights
    # occupied_share 1 makes the free map win; its weight shows the qualities used.
    free_w = w[1, 0]
    np.testing.assert_allclose(free_w, [1.0, 1.0, 1.0])
    f = fuse_weighted(cells([-2.0] * 3, [-4.0] * 3)[0], known, q)
    np.testing.assert_allclose(
        f.weights[0, 0], [logistic(10 * 0.4), logistic(10 * -0.2), logistic(10 * 0.1)], rtol=1e-6
    )


def test_qualities_outside_zero_one_are_clipped():
    lo, known = cells([-2.0], [-4.0])
    a = fuse_weighted(lo, known, quality([1.7], [-0.4])).logodds
    b = fuse_weighted(lo, known, quality([1.0], [0.0])).logodds
    np.testing.assert_array_equal(a, b)


def test_quality_of_the_wrong_shape_is_refused():
    lo, known = cells([-2.0], [-4.0])
    with pytest.raises(GridMismatchError, match="quality arrays"):
        fuse_weighted(lo, known, np.zeros((2, 1, 2)))


def test_reject_keeps_the_best_map_and_drops_only_below_the_bar():
    t = DEFAULT_PARAMS.reject_below
    lo, known = cells([-2.0, -2.0, -2.0, -2.0], [-4.0, -4.0, -4.0, -4.0])
    q = quality([t + 0.3, t, t - 0.05, 0.05], [t - 0.01, t + 0.3, t + 0.3, 0.1])
    f = fuse_reject(lo, known, q)
    assert f.weights[1, 0, 0] == 0.0 and f.logodds[0, 0] == -2.0  # B under the bar, A better
    w = logistic(-10 * 0.3)
    assert f.weights[0, 0, 1] == pytest.approx(
        w, rel=1e-5
    )  # A exactly at the bar is kept, though B is better
    assert f.weights[0, 0, 2] == 0.0 and f.logodds[0, 2] == -4.0  # now A is the poor one
    # Both under the bar: the better (B) is kept, the poorer dropped.
    assert f.weights[0, 0, 3] == 0.0 and f.logodds[0, 3] == -4.0
    # reject_below 0 drops nothing: plain weighted.
    none = fuse_reject(lo, known, q, RuleParams(reject_below=0.0))
    np.testing.assert_array_equal(none.logodds, fuse_weighted(lo, known, q).logodds)


def test_reject_with_equal_poor_qualities_or_one_map_drops_nothing():
    lo, known = cells([-2.0], [-4.0])
    f = fuse_reject(lo, known, quality([0.05], [0.05]))
    np.testing.assert_allclose(f.weights[:, 0, 0], [0.5, 0.5])
    one = fuse_reject(*cells([-2.0, 3.0]), quality([0.01, 0.01]))
    assert one.logodds[0].tolist() == [-2.0, 3.0]


def test_reject_of_three_maps_compares_with_the_best_other():
    lo, known = cells([-2.0], [-4.0], [-3.0])
    f = fuse_reject(lo, known, quality([0.1], [0.15], [0.9]))
    np.testing.assert_array_equal(f.weights[:, 0, 0], [0.0, 0.0, 1.0])  # both poor maps dropped
    assert f.logodds[0, 0] == -3.0


def test_prune_drops_every_poor_cell_even_where_no_other_map_knows_it():
    t = DEFAULT_PARAMS.reject_below
    lo, known = cells([-2.0, 3.0, -2.0, 3.0], [-4.0, 0.0, -4.0, -4.0])
    q = quality([t - 0.01, t - 0.01, t, 0.9], [t - 0.1, 0.9, t + 0.3, t - 0.05])
    f = fuse_prune(lo, known, q)
    assert f.logodds[0, 0] == 0.0 and not f.weights[:, 0, 0].any()  # both poor: the cell is unknown
    assert f.logodds[0, 1] == 0.0  # A alone knows it, poorly: dropped, unlike every other rule
    assert fuse_reject(lo, known, q).logodds[0, 1] == 3.0
    assert f.weights[0, 0, 2] > 0  # exactly at the bar is kept
    assert f.logodds[0, 3] == 3.0 and f.weights[1, 0, 3] == 0.0  # B poor, A good: A alone
    # Nothing under the bar: plain weighted; a bar of 0 drops nothing.
    np.testing.assert_array_equal(
        fuse_prune(lo, known, q, RuleParams(reject_below=0.0)).logodds, fuse_weighted(lo, known, q).logodds
    )
    high = quality([0.8, 0.8, 0.8, 0.8], [0.7, 0.7, 0.7, 0.7])
    np.testing.assert_array_equal(fuse_prune(lo, known, high).logodds, fuse_weighted(lo, known, high).logodds)


def test_naive_sums_and_saturates_with_equal_weights():
    lo, known = cells([4.0, -3.0, 2.0, 0.0], [3.0, -4.0, 0.0, 0.0])
    f = fuse_naive(lo, known)
    assert f.logodds.dtype == f.weights.dtype == np.float32
    assert f.logodds[0].tolist() == [LOGODDS_LIMIT, -LOGODDS_LIMIT, 2.0, 0.0]
    np.testing.assert_allclose(f.weights[:, 0], [[0.5, 0.5, 1.0, 0.0], [0.5, 0.5, 0.0, 0.0]])


def test_max_credits_the_map_it_took():
    lo, known = cells([4.0, -3.0, 0.0], [3.0, -2.0, 0.0])
    f = fuse_max(lo, known)
    assert f.logodds.dtype == f.weights.dtype == np.float32
    assert f.logodds[0].tolist() == [4.0, -2.0, 0.0]
    np.testing.assert_array_equal(f.weights[:, 0], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def test_shares_are_each_maps_mean_weight_over_known_cells():
    w = np.array([[[1.0, 0.25, 0.0]], [[0.0, 0.75, 0.0]]], np.float32)
    assert Fusion(np.zeros((1, 3), np.float32), w).shares() == pytest.approx([0.625, 0.375])
    assert Fusion(np.zeros((1, 3), np.float32), np.zeros_like(w)).shares() == [0.0, 0.0]


def test_rule_registry_and_versions():
    assert {r.id for r in RULES.values()} == set(RULES)
    for name in ("naive", "max", "weighted", "reject", "oracle"):
        assert get_rule(name) is RULES[f"{name}-v0"] and get_rule(f"{name}-v0") is RULES[f"{name}-v0"]
    assert get_rule("oracle").fuse is fuse_weighted and get_rule("oracle").quality == "true"
    assert get_rule("reject").quality == "estimated" and get_rule("naive").quality is None
    with pytest.raises(ConfigError, match=r"did you mean 'reject'\?"):
        get_rule("rejekt")
    with pytest.raises(ConfigError) as exc:
        get_rule("zzzz")
    assert "did you mean" not in str(exc.value) and "valid: naive, max" in str(exc.value)


def test_merge_aligned_needs_one_quality_per_map_and_passes_params():
    a = OccupancyGrid(np.full((1, 1), 4.0, np.float32), 0.1)
    b = OccupancyGrid(np.full((1, 1), -4.0, np.float32), 0.1)
    with pytest.raises(ConfigError, match="one region-quality array per map"):
        merge_aligned([a, b], "weighted", quality=[np.zeros((1, 1))])
    q = [np.full((1, 1), 0.5), np.full((1, 1), 0.5)]
    assert (
        merge_aligned([a, b], "weighted", quality=q, params=RuleParams(occupied_share=0.6))[0].occupied.sum()
        == 0
    )
    assert merge_aligned([a, b], "weighted", quality=q)[0].occupied.sum() == 1
    with pytest.raises(GridMismatchError, match="at least one map"):
        merge_aligned([], "max")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(sharpness=float("nan")), "sharpness"),
        (dict(sharpness=-0.1), "sharpness"),
        (dict(occupied_share=0.0), "occupied_share"),
        (dict(occupied_share=1.01), "occupied_share"),
        (dict(reject_below=-0.01), "reject_below"),
        (dict(reject_below=1.01), "reject_below"),
    ],
)
def test_bad_params_are_refused(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        RuleParams(**kwargs)


def test_boundary_params_are_accepted():
    RuleParams(sharpness=0.0, occupied_share=1.0, reject_below=0.0)
    RuleParams(reject_below=1.0, occupied_share=1e-6)


def test_a_very_sharp_softmax_is_a_hard_choice_without_overflow():
    """k = 1000: exp(k q) overflows a float64 unless each cell is shifted by its own maximum."""
    lo = np.array([[[-2.0, -2.0]], [[-4.0, -4.0]], [[0.0, -3.0]]], np.float32)  # map 2 knows cell 1 only
    q = np.array(
        [[[0.9, 0.01]], [[0.8, 0.05]], [[0.95, 0.1]]]
    )  # the cells' best differ by 0.8: exp(-800) = 0
    f = fuse_weighted(lo, lo != 0, q, RuleParams(sharpness=1000.0))
    assert np.isfinite(f.weights).all() and np.isfinite(f.logodds).all()
    np.testing.assert_allclose(f.weights[:, 0, 0], [1.0, 0.0, 0.0], atol=1e-12)  # map 2 is unknown there
    np.testing.assert_allclose(f.weights[:, 0, 1], [0.0, 0.0, 1.0], atol=1e-12)  # poor everywhere, yet chosen
    assert f.logodds[0].tolist() == [-2.0, -3.0]


def test_a_weakly_occupied_cell_never_joins_the_free_vote():
    """A calls the cell occupied with log-odds 0.8 (just above ROS's 0.62); B, far better, calls it free."""
    lo, known = cells([0.8], [-4.0])
    assert known.all()
    f = fuse_weighted(lo, known, quality([0.1], [0.9]))
    assert f.logodds[0, 0] == -4.0 and f.weights[0, 0, 0] == 0.0


def test_a_map_off_the_canvas_is_named_and_one_map_merges_to_itself():
    a = OccupancyGrid(np.full((2, 2), 4.0, np.float32), 0.1)
    other = OccupancyGrid(np.zeros((2, 3), np.float32), 0.1)
    with pytest.raises(GridMismatchError, match=r"^map 2 is on .*, not on map 0's .*: align them first$"):
        merge_aligned([a, a, other], "max")
    with pytest.raises(GridMismatchError, match=r"^merging needs at least one map$"):
        merge_aligned([], "naive")
    for method in ("naive", "max"):
        out, fusion = merge_aligned([a], method)
        assert out == a and fusion.weights.tolist() == [[[1.0, 1.0], [1.0, 1.0]]]


def test_unknown_method_message_names_the_kind():
    with pytest.raises(
        ConfigError, match=r"^unknown merge method 'rejekt'; did you mean 'reject'\? valid: naive"
    ):
        get_rule("rejekt")
