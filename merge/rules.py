"""The merge rules: pure functions from aligned grids (and their region quality) to one grid.

Every rule sees N maps already on one canvas, plus, for the quality rules, one
region-quality array per map (P(good) in [0, 1], NaN where no fragment covers
a cell). Cells between ROS's free and occupied thresholds count as unknown in
every rule, so unknown never overrides known. A cell known to one map only
is copied from it (the seed's first guideline), except by ``prune``. Where
several maps know a cell, the rules differ:

* ``naive``: the log-odds **sum** of the maps that know it (independent
  evidence, as Bayesian fusion assumes), saturated at ``LOGODDS_LIMIT``.
  Merging a map with itself doubles its log-odds (saturated); classes are kept.
* ``max``: ROS ``multirobot_map_merge``'s rule, occupied > free > unknown:
  the largest log-odds among the maps that know the cell. Commutative.
* ``weighted``: the seed's second guideline, the weight follows the
  difference in region quality. For the maps that know a cell,
  ``w_i = exp(k q_i) / sum_j exp(k q_j)`` (a softmax of the qualities with
  sharpness ``k``, :attr:`RuleParams.sharpness`); for two maps it is the
  logistic ``w_A = 1 / (1 + exp(-k (q_A - q_B)))`` of the quality
  difference, so only the difference matters, as the seed asks. The maps
  then vote with these weights: the cell is occupied when the maps calling
  it occupied hold at least :attr:`RuleParams.occupied_share` of the weight,
  free otherwise, and its log-odds is the weighted mean over the maps of the
  winning class (a map merged with itself comes back unchanged). Walls get
  the lower bar because they are thin and rarely seen: a plain weighted mean
  of log-odds let a confident free reading of a poor map erase a good map's
  lightly observed wall, and lost to ``max`` for it.
* ``reject``: as ``weighted``, but a map's cell is dropped where its quality
  is below :attr:`RuleParams.reject_below` and another map knows the cell at
  higher quality. The best map at a cell is never dropped.
* ``prune``: as ``weighted``, after dropping every map's cells where its
  quality is below :attr:`RuleParams.reject_below`, even where no other map
  knows them (the cell is then unknown): a region the network is fairly sure
  is poor does more harm than good, also alone. This breaks the seed's first
  guideline on purpose; merging a map with itself gives it back without those
  regions.
* ``oracle``: ``weighted`` fed the true local quality instead of the CNN's
  (chosen by the caller; see :func:`merge.pipeline.merge_maps`).

N maps are fused jointly, cell by cell, so the result does not depend on the
order of the maps (except which of several equal maximal values ``max``
credits in :attr:`Fusion.weights`). Where a quality array is NaN on a known
cell, the map's mean quality over its known cells stands in (0.5 if it has
none): a map's unscored margin is judged like the rest of it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mapping import LOGODDS_LIMIT, ConfigError, GridMismatchError, OccupancyGrid
from merge.plugins import RULE_GROUP, load_plugin


@dataclass(frozen=True)
class RuleParams:
    """Parameters of the quality rules.

    ``sharpness`` is ``k`` of the weight softmax: with ``k = 10`` a quality
    difference of 0.1 gives weights 0.73 / 0.27 and a difference of 0.3 gives
    0.95 / 0.05. ``occupied_share`` is the share of the weight that must call a
    cell occupied for the vote to make it occupied: with ``k = 10`` and 0.15, a
    map's wall survives against a map calling the cell free unless the free
    map's quality is higher by more than 0.17. Both were chosen on simulated
    pairs from training-side seeds (below 1,000,000), never the benchmark's.
    ``reject_below`` is the quality under which a map's region is dropped,
    where another map knows it better (``reject``) or everywhere (``prune``):
    0.2, where the network is fairly sure the region is poor. The seed's 0.5
    between poor and good dropped too much of the better map once scores came
    from turned views (``quality.score``), which run lower: on ``--noise
    0.1,0.9`` office pairs of seeds 6-16, mean masked psi 8.60 cells at 0.2
    against 8.65 at 0.5 (weighted 8.55, max 8.94). For ``prune``, 0.2 also gave
    the largest summed gain over ``max`` of 0.1-0.35 in ``gridmerge eval rules
    --seed 1`` and ``--seed 3`` (training-side seeds; docs/merge.md).
    """

    sharpness: float = 10.0
    occupied_share: float = 0.15
    reject_below: float = 0.2

    def __post_init__(self) -> None:
        if not (np.isfinite(self.sharpness) and self.sharpness >= 0):
            raise ConfigError(f"sharpness must be >= 0, got sharpness={self.sharpness!r}")
        if not 0.0 < self.occupied_share <= 1.0:
            raise ConfigError(
                f"occupied_share must lie in (0, 1], got occupied_share={self.occupied_share!r}"
            )
        if not 0.0 <= self.reject_below <= 1.0:
            raise ConfigError(f"reject_below must lie in [0, 1], got reject_below={self.reject_below!r}")


DEFAULT_PARAMS = RuleParams()


@dataclass(frozen=True)
class Fusion:
    """What a rule returns: the merged log-odds and each map's per-cell weight.

    ``weights[i]`` is map i's share of each cell (they sum to 1 where the rule
    kept some map's reading, 0 elsewhere).
    """

    logodds: np.ndarray
    weights: np.ndarray

    def shares(self) -> list[float]:
        """Each map's share of the cells that any map knows (sums to 1; zeros when none is known)."""
        known_any = self.weights.sum(axis=0) > 0
        n = int(known_any.sum())
        if n == 0:
            return [0.0] * len(self.weights)
        return [float(w[known_any].sum(dtype=np.float64) / n) for w in self.weights]


def _stack(grids: Sequence[OccupancyGrid]) -> tuple[np.ndarray, np.ndarray]:
    if not grids:
        raise GridMismatchError("merging needs at least one map")
    spec = grids[0].spec
    for i, g in enumerate(grids[1:], start=1):
        if g.spec != spec:
            raise GridMismatchError(f"map {i} is on {g.spec}, not on map 0's {spec}: align them first")
    known = np.stack([g.known for g in grids])
    return np.where(known, np.stack([g.logodds for g in grids]), np.float32(0.0)), known


def _normalise(raw: np.ndarray) -> np.ndarray:
    total = raw.sum(axis=0)
    return np.divide(raw, total, out=np.zeros_like(raw), where=total > 0).astype(np.float32)


def fuse_naive(logodds: np.ndarray, known: np.ndarray) -> Fusion:
    """Log-odds sum of the maps that know each cell, saturated.

    >>> lo = np.array([[[2.0, 0.0]], [[2.0, -3.0]]], np.float32)
    >>> fuse_naive(lo, lo != 0).logodds.tolist()
    [[4.0, -3.0]]
    """
    fused = np.clip(logodds.sum(axis=0), -LOGODDS_LIMIT, LOGODDS_LIMIT).astype(np.float32)
    return Fusion(fused, _normalise(known.astype(np.float32)))


def fuse_max(logodds: np.ndarray, known: np.ndarray) -> Fusion:
    """Occupied > free > unknown: the largest log-odds among the maps that know the cell.

    >>> lo = np.array([[[3.0, -3.0, 0.0]], [[-3.0, -1.0, -2.0]]], np.float32)
    >>> fuse_max(lo, lo != 0).logodds.tolist()
    [[3.0, -1.0, -2.0]]
    """
    key = np.where(known, logodds, -np.inf)
    idx = key.argmax(axis=0)
    any_known = known.any(axis=0)
    fused = np.where(any_known, np.take_along_axis(logodds, idx[None], axis=0)[0], 0.0).astype(np.float32)
    weights = (np.arange(len(logodds))[:, None, None] == idx[None]) & any_known[None]
    return Fusion(fused, weights.astype(np.float32))


def _filled_quality(quality: np.ndarray, known: np.ndarray) -> np.ndarray:
    """NaN qualities on known cells replaced by the map's mean quality over its known cells."""
    q = np.asarray(quality, dtype=np.float64)
    if q.shape != known.shape:
        raise GridMismatchError(f"quality arrays have shape {q.shape}, the maps {known.shape}")
    out = q.copy()
    for i in range(len(q)):
        scored = known[i] & np.isfinite(q[i])
        fill = float(q[i][scored].mean()) if scored.any() else 0.5
        out[i] = np.where(np.isfinite(q[i]), q[i], fill)
    return np.clip(out, 0.0, 1.0)


def _softmax_weights(q: np.ndarray, known: np.ndarray, sharpness: float) -> np.ndarray:
    z = np.where(known, sharpness * q, -np.inf)
    top = z.max(axis=0)
    raw = np.where(known, np.exp(z - np.where(np.isfinite(top), top, 0.0)), 0.0)
    return _normalise(raw)


def _vote(logodds: np.ndarray, known: np.ndarray, w: np.ndarray, occupied_share: float) -> Fusion:
    """Weighted class vote with a lower bar for occupied; log-odds averaged within the winning class."""
    occ = known & (logodds > 0)
    w_occ = (w * occ).sum(axis=0)
    w_all = (w * known).sum(axis=0)
    is_occ = (w_occ > 0) & (w_occ >= occupied_share * w_all)
    winners = np.where(is_occ[None], occ, known & (logodds < 0))
    ww = _normalise(w * winners)
    return Fusion((ww * logodds).sum(axis=0).astype(np.float32), ww)


def fuse_weighted(
    logodds: np.ndarray, known: np.ndarray, quality: np.ndarray, params: RuleParams = DEFAULT_PARAMS
) -> Fusion:
    """Quality-weighted vote, weights a softmax of region quality (see the module docstring).

    The better map wins a disagreement; a wall needs only ``occupied_share`` of the weight:

    >>> lo = np.array([[[4.0, -4.0, 2.0]], [[-4.0, 4.0, -4.0]]], np.float32)
    >>> q = np.array([[[0.9, 0.9, 0.45]], [[0.2, 0.2, 0.55]]])
    >>> fuse_weighted(lo, lo != 0, q).logodds.tolist()
    [[4.0, -4.0, 2.0]]
    """
    w = _softmax_weights(_filled_quality(quality, known), known, params.sharpness)
    return _vote(logodds, known, w, params.occupied_share)


def fuse_reject(
    logodds: np.ndarray, known: np.ndarray, quality: np.ndarray, params: RuleParams = DEFAULT_PARAMS
) -> Fusion:
    """``weighted`` after dropping cells of maps below ``reject_below`` that another map knows better.

    >>> lo = np.array([[[4.0]], [[-4.0]]], np.float32)
    >>> q = np.array([[[0.6]], [[0.1]]])
    >>> fuse_reject(lo, lo != 0, q).logodds.tolist()
    [[4.0]]
    """
    q = _filled_quality(quality, known)
    qk = np.where(known, q, -np.inf)
    if len(qk) > 1:
        order = np.sort(qk, axis=0)
        top1, top2 = order[-1], order[-2]
        best_other = np.where(qk >= top1[None], top2[None], top1[None])
    else:
        best_other = np.full_like(qk, -np.inf)
    keep = known & ~((q < params.reject_below) & (best_other > q))
    return _vote(logodds, keep, _softmax_weights(q, keep, params.sharpness), params.occupied_share)


def fuse_prune(
    logodds: np.ndarray, known: np.ndarray, quality: np.ndarray, params: RuleParams = DEFAULT_PARAMS
) -> Fusion:
    """``weighted`` after dropping every map's cells below ``reject_below``, also where no other knows them.

    >>> lo = np.array([[[4.0, -4.0]], [[-4.0, 0.0]]], np.float32)
    >>> q = np.array([[[0.1, 0.1]], [[0.6, 0.6]]])
    >>> fuse_prune(lo, lo != 0, q).logodds.tolist()  # map 0 is poor in both cells: the second is lost
    [[-4.0, 0.0]]
    """
    q = _filled_quality(quality, known)
    keep = known & (q >= params.reject_below)
    return _vote(logodds, keep, _softmax_weights(q, keep, params.sharpness), params.occupied_share)


@dataclass(frozen=True)
class MergeRule:
    """A registered rule: its id, the function, and which quality it needs.

    ``quality`` is None (no quality), ``"estimated"`` (``quality.score``) or
    ``"true"`` (``quality.true_region_quality``, needs the true map).
    """

    id: str
    fuse: Callable[..., Fusion]
    quality: str | None


#: Where a rule's region quality comes from: none, the CNN (``quality.score``) or the truth.
QUALITY_SOURCES = (None, "estimated", "true")
#: The rules by versioned id; the unversioned names (``naive``, …) mean the latest version.
RULES: dict[str, MergeRule] = {
    r.id: r
    for r in (
        MergeRule("naive-v0", fuse_naive, None),
        MergeRule("max-v0", fuse_max, None),
        MergeRule("weighted-v0", fuse_weighted, "estimated"),
        MergeRule("reject-v0", fuse_reject, "estimated"),
        MergeRule("prune-v0", fuse_prune, "estimated"),
        MergeRule("oracle-v0", fuse_weighted, "true"),
    )
}
METHODS = ("naive", "max", "weighted", "reject", "prune", "oracle")
#: The seed's rule: fuse where both maps know a cell, weighted by their region quality.
DEFAULT_METHOD = "weighted"


def get_rule(name: str) -> MergeRule:
    """The rule for a versioned id or a plain method name (its latest version).

    >>> get_rule("max").id
    'max-v0'
    """
    if name in RULES:
        return RULES[name]
    versions = sorted(k for k in RULES if k.rsplit("-v", 1)[0] == name)
    if versions:
        return RULES[versions[-1]]
    rule = load_plugin(name, RULE_GROUP, "merge method", [*METHODS, *RULES])
    if not (isinstance(rule, MergeRule) and rule.quality in QUALITY_SOURCES and callable(rule.fuse)):
        raise ConfigError(
            f"merge method plug-in {name!r} must be a merge.rules.MergeRule with quality None, "
            f"'estimated' or 'true', got {rule!r:.120}"
        )
    return rule


def merge_aligned(
    grids: Sequence[OccupancyGrid],
    method: str | MergeRule,
    *,
    quality: Sequence[np.ndarray] | None = None,
    params: RuleParams = DEFAULT_PARAMS,
) -> tuple[OccupancyGrid, Fusion]:
    """Merge grids that already share one grid with a registered rule.

    ``quality[i]`` is map i's region quality on that grid (estimated or true,
    as the rule needs); rules without quality ignore it.

    >>> a = OccupancyGrid.from_trinary(np.array([[100, -1], [0, -1]]), 0.1)
    >>> b = OccupancyGrid.from_trinary(np.array([[-1, 0], [100, -1]]), 0.1)
    >>> merge_aligned([a, b], "max")[0].trinary().tolist()
    [[100, 0], [100, -1]]
    """
    rule = method if isinstance(method, MergeRule) else get_rule(method)
    logodds, known = _stack(grids)
    if rule.quality is None:
        fusion = rule.fuse(logodds, known)
    else:
        if quality is None or len(quality) != len(grids):
            raise ConfigError(f"merge method {method!r} needs one region-quality array per map")
        fusion = rule.fuse(logodds, known, np.stack([np.asarray(q, np.float64) for q in quality]), params)
    if not (
        isinstance(fusion, Fusion)
        and np.shape(fusion.logodds) == logodds.shape[1:]
        and np.shape(fusion.weights) == logodds.shape
    ):  # a plug-in's contract, checked here once for all rules
        raise ConfigError(
            f"merge method {rule.id!r} must return a Fusion with logodds of shape {logodds.shape[1:]} "
            f"and weights of shape {logodds.shape}, got {type(fusion).__name__}"
        )
    return grids[0].with_logodds(np.asarray(fusion.logodds, np.float32)), fusion
