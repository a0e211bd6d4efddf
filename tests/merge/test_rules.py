"""Properties of the merge rules on random aligned grids, with explicit quality arrays."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapping import LOGODDS_LIMIT, ConfigError, GridMismatchError, OccupancyGrid
from merge import METHODS, RuleParams, get_rule, merge_aligned
from merge.rules import DEFAULT_PARAMS

RULES_WITH_QUALITY = ("weighted", "reject", "prune", "oracle")


def random_grid(rng: np.random.Generator, shape=(24, 30), unknown=0.4) -> OccupancyGrid:
    lo = rng.uniform(-LOGODDS_LIMIT, LOGODDS_LIMIT, shape).astype(np.float32)
    lo[rng.random(shape) < unknown] = 0.0
    return OccupancyGrid(lo, 0.05)


def random_quality(rng: np.random.Generator, shape=(24, 30)) -> np.ndarray:
    q = rng.random(shape).astype(np.float32)
    q[rng.random(shape) < 0.1] = np.nan
    return q


def merge(method, grids, qualities):
    return merge_aligned(grids, method, quality=qualities if get_rule(method).quality else None)


seeds = st.integers(0, 2**32 - 1)


def kept(method: str, grid: OccupancyGrid, q: np.ndarray) -> np.ndarray:
    """The cells of ``grid`` a rule keeps: all it knows, but for ``prune`` those of quality under the bar.

    NaN quality counts as the map's mean quality over its known cells, as the rules fill it.
    """
    if method != "prune":
        return grid.known
    filled = np.where(np.isfinite(q), q, np.nanmean(np.where(grid.known, q, np.nan)))
    return grid.known & (filled >= DEFAULT_PARAMS.reject_below)


@settings(max_examples=25, deadline=None)
@given(seed=seeds)
@pytest.mark.parametrize("method", METHODS)
def test_self_merge_gives_the_map_back(method, seed):
    """Every rule gives a map merged with itself back; ``prune`` without its poor regions."""
    rng = np.random.default_rng(seed)
    g, q = random_grid(rng), random_quality(rng)
    out, _ = merge(method, [g, g], [q, q])
    known = kept(method, g, q)
    assert np.array_equal(out.known, known)
    assert method != "prune" or not known.all() and known.any()  # the random qualities prune some
    expected = np.clip(2 * g.logodds, -LOGODDS_LIMIT, LOGODDS_LIMIT) if method == "naive" else g.logodds
    np.testing.assert_allclose(out.logodds[known], expected[known], rtol=1e-6, atol=1e-6)
    assert np.array_equal(out.occupied, g.occupied & known) and np.array_equal(out.free, g.free & known)


@settings(max_examples=25, deadline=None)
@given(seed=seeds)
@pytest.mark.parametrize("method", METHODS)
def test_unknown_never_overrides_known(method, seed):
    """Where one map alone knows a cell, every rule copies it (``prune`` only where it is not poor)."""
    rng = np.random.default_rng(seed)
    a = random_grid(rng)
    b_lo = random_grid(rng).logodds.copy()
    b_lo[a.known] = 0.0  # B knows nothing where A knows something
    b = a.with_logodds(b_lo)
    qa, qb = random_quality(rng), random_quality(rng)
    out, fusion = merge(method, [a, b], [qa, qb])
    ka, kb = kept(method, a, qa), kept(method, b, qb)
    np.testing.assert_array_equal(out.logodds[ka], a.logodds[ka])
    np.testing.assert_array_equal(out.logodds[kb], b.logodds[kb])  # one-map regions are copied
    assert np.all(out.logodds[~(ka | kb)] == 0)
    assert sum(fusion.shares()) == pytest.approx(1.0)


@settings(max_examples=40, deadline=None)
@given(seed=seeds)
def test_max_is_commutative(seed):
    rng = np.random.default_rng(seed)
    a, b, c = random_grid(rng), random_grid(rng), random_grid(rng)
    ref = merge_aligned([a, b, c], "max")[0]
    for order in ([b, a, c], [c, b, a]):
        assert merge_aligned(order, "max")[0] == ref


def test_max_prefers_occupied_over_free_over_unknown():
    a = OccupancyGrid.from_trinary(np.array([[100, 0, -1, 0]]), 0.1)
    b = OccupancyGrid.from_trinary(np.array([[0, 100, 0, -1]]), 0.1)
    assert merge_aligned([a, b], "max")[0].trinary().tolist() == [[100, 100, 0, 0]]


@pytest.mark.parametrize("k", [4.0, 10.0, 25.0])
def test_weighted_follows_the_quality_difference(k):
    """A says occupied, B free: the documented weights decide the vote; walls need only 15 %.

    w_A = 1 / (1 + exp(-k (qa - qb))) = 0.15 at qa - qb = -ln(1 / 0.15 - 1) / k, so the difference
    at which A's wall gives way scales with 1 / k: a sharper softmax lets a smaller gap decide.
    """
    a = OccupancyGrid(np.full((1, 5), 4.0, np.float32), 0.1)
    b = OccupancyGrid(np.full((1, 5), -4.0, np.float32), 0.1)
    edge = -np.log(1 / 0.15 - 1) / k
    qa = np.array([[0.9, 0.5, 0.1, 0.5 + 0.97 * edge, 0.5 + 1.03 * edge]], np.float32)
    qb = np.array([[0.1, 0.5, 0.9, 0.5, 0.5]], np.float32)
    out, fusion = merge_aligned([a, b], "weighted", quality=[qa, qb], params=RuleParams(sharpness=k))
    assert out.logodds[0].tolist() == [4.0, 4.0, -4.0, 4.0, -4.0]
    np.testing.assert_allclose(fusion.weights[0, 0], [1, 1, 0, 1, 0])  # the winning class holds the cell
    # The same qualities under another sharpness move the edge: at 2 k the fourth cell flips to free.
    out2, _ = merge_aligned([a, b], "weighted", quality=[qa, qb], params=RuleParams(sharpness=2 * k))
    assert out2.logodds[0, 3] == -4.0


def test_weighted_averages_within_the_winning_class():
    a = OccupancyGrid(np.full((1, 2), -2.0, np.float32), 0.1)
    b = OccupancyGrid(np.array([[-4.0, 3.0]], np.float32), 0.1)
    qa, qb = np.full((1, 2), 0.6, np.float32), np.full((1, 2), 0.5, np.float32)
    out, fusion = merge_aligned([a, b], "weighted", quality=[qa, qb], params=RuleParams(sharpness=10.0))
    w = 1 / (1 + np.exp(-1.0))
    np.testing.assert_allclose(out.logodds[0], [-2 * w - 4 * (1 - w), 3.0], rtol=1e-6)
    # Only the difference of the qualities matters, not their level.
    out2, _ = merge_aligned([a, b], "weighted", quality=[qa * 0.5, qb * 0.5], params=RuleParams(5.0))
    out3, _ = merge_aligned(
        [a, b], "weighted", quality=[qa * 0.5 + 0.3, qb * 0.5 + 0.3], params=RuleParams(5.0)
    )
    np.testing.assert_allclose(out2.logodds, out3.logodds, rtol=1e-5, atol=1e-6)


def test_reject_drops_the_poorer_map_only_below_the_threshold():
    a = OccupancyGrid(np.full((1, 3), -2.0, np.float32), 0.1)
    b = OccupancyGrid(np.full((1, 3), -4.0, np.float32), 0.1)
    t = DEFAULT_PARAMS.reject_below
    qa = np.array([[t - 0.05, t + 0.2, t - 0.05]], np.float32)
    qb = np.array([[t - 0.10, t + 0.1, t - 0.05]], np.float32)
    out, fusion = merge_aligned([a, b], "reject", quality=[qa, qb])
    assert fusion.weights[1, 0, 0] == 0 and out.logodds[0, 0] == -2.0  # B below t and A better: dropped
    w = 1 / (1 + np.exp(-1.0))
    assert out.logodds[0, 1] == pytest.approx(-2 * w - 4 * (1 - w))  # both above the threshold: weighted
    assert fusion.weights[0, 0, 2] == pytest.approx(0.5)  # equal qualities: nobody is dropped


def test_nan_quality_falls_back_to_the_maps_mean():
    a = OccupancyGrid(np.full((1, 2), 4.0, np.float32), 0.1)
    b = OccupancyGrid(np.full((1, 2), -4.0, np.float32), 0.1)
    _, fusion = merge_aligned([a, b], "weighted", quality=[np.array([[0.9, np.nan]]), np.array([[0.1, 0.1]])])
    assert fusion.weights[0, 0, 1] == pytest.approx(fusion.weights[0, 0, 0])


def test_n_maps_are_fused_jointly_order_free():
    rng = np.random.default_rng(3)
    grids = [random_grid(rng) for _ in range(4)]
    quals = [random_quality(rng) for _ in range(4)]
    for method in ("naive", "weighted", "reject", "prune"):
        ref = merge(method, grids, quals)[0]
        perm = [2, 0, 3, 1]
        got = merge(method, [grids[i] for i in perm], [quals[i] for i in perm])[0]
        np.testing.assert_allclose(got.logodds, ref.logodds, rtol=1e-5, atol=1e-5)


def test_bad_inputs():
    g = OccupancyGrid(np.zeros((2, 2), np.float32), 0.1)
    with pytest.raises(ConfigError, match="valid: naive"):
        get_rule("wieghted")
    with pytest.raises(GridMismatchError):
        merge_aligned([g, OccupancyGrid(np.zeros((2, 3), np.float32), 0.1)], "max")
    with pytest.raises(ConfigError, match="region-quality"):
        merge_aligned([g, g], "weighted")
    with pytest.raises(ConfigError):
        RuleParams(sharpness=-1.0)


def test_cli_defaults_are_the_rule_defaults():
    """`gridmerge merge` spells its defaults out (to keep --help free of torch); they must match."""
    import inspect

    from benchmarks.cli.merge import merge

    params = inspect.signature(merge).parameters
    for name in ("sharpness", "occupied_share", "reject_below"):
        assert params[name].default == getattr(DEFAULT_PARAMS, name), name
