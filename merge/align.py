"""Alignment of two maps from their contents alone, with a confidence that every estimate carries.

The answer is always the pose of map B's frame in map A's frame (the frames
of the YAML origins). The estimators:

* ``orb-v0`` / ``sift-v0``: the baseline of ROS ``multirobot_map_merge``:
  OpenCV features on the map images, ratio-tested matches and RANSAC with
  ``estimateAffinePartial2D``; the scale is dropped (maps share a metric).
* ``sweep-v0``: an exhaustive, coarse-to-fine search. At a coarse
  resolution every rotation (1 degree apart) is tried and, for each, every
  translation at once by FFT cross-correlation of the class masks (occupied
  on occupied agrees, occupied on free conflicts). The best rotation peaks,
  plus the feature baseline's answer, are refined down a resolution pyramid
  by minimising a symmetric robust chamfer cost between the two maps'
  occupied cells. Unlike features, walls drawn at slightly different
  thickness or with different noise by different SLAM systems still
  correlate, which is where feature matching fails.
* ``sweep-v1``: the same search made several times faster
  (:data:`SWEEPS` says how), chiefly by sweeping only the rotations that the
  walls' orientations allow.
* ``sweep-v2``: ``sweep-v1`` that keeps several translations per rotation, so
  that the true shift survives among repeated structure, ranks its candidates
  with conflicting walls weighing more than agreeing ones, and counts its
  answer slid along the walls as a rival.
* ``sweep-v3`` (the default): ``sweep-v2`` with a faster refinement, and a
  confidence (``confidence-v2``) in which a rival that explains the maps nearly
  as well as the answer vetoes it however long the overlap, and walls agree
  within 3 cells, as a slightly bent SLAM map's do: on the labelled set it
  accepts no wrong alignment (docs/merge.md).

Whatever found the pose, :func:`verify` judges it the same way: how many of
the walls in the overlap agree, how much of the maps the overlap holds, how
well the walls pin the pose down, and how well another, different pose
explains the maps. The ``confidence`` is a logistic model of those, fitted on
a labelled set of map pairs (:class:`ConfidenceModel`, one version per
estimator: :data:`ESTIMATOR_CONFIDENCE`); below the model's threshold
:func:`check_confidence` raises :class:`AlignmentRefused` (exit code 3),
because a silently wrong merge is the worst outcome.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from mapping import (
    ConfigError,
    GridmergeError,
    GridSpec,
    MapValueError,
    OccupancyGrid,
    Pose2,
    crop_unknown,
    resample,
    resample_onto,
    union_canvas,
    wrap_angle,
)
from merge.plugins import ESTIMATOR_GROUP, load_plugin

#: The estimator ``gridmerge align`` and ``merge --estimate`` use unless told otherwise.
DEFAULT_ESTIMATOR = "sweep-v3"
#: Maps with fewer occupied cells than this are refused: too little wall to align on.
MIN_WALL_CELLS = 20
#: Occupied cells within this distance (cells) of the other map's walls are inliers: in the sweeps'
#: ranking, and in a confidence model unless it says otherwise (:class:`ConfidenceModel`).
INLIER_RADIUS_CELLS = 2.0
#: What the confidence is a function of, in this order (see :func:`confidence_features`).
CONFIDENCE_FEATURES = (
    "inlier_logit",
    "log_overlap_share",
    "ambiguity",
    "log_overlap_cells",
    "log_constraint",
)
#: The sign each feature's weight may take: more agreement, overlap and constraint can only raise the
#: confidence, more ambiguity only lower it, however the calibration cases happen to fall.
CONFIDENCE_SIGNS = (1, 1, -1, 1, 1)


@dataclass(frozen=True)
class ConfidenceModel:
    """P(an alignment is right | its verification's figures): a logistic regression.

    Fitted on the calibration part of the labelled set by ``gridmerge eval
    align``, which reports it beside the shipped one; a hand-set formula would
    say nothing about how often an accepted alignment is wrong. ``threshold``:
    the smallest confidence that accepts no wrong alignment of the calibration
    part, below which alignments are refused by default. ``inlier_prior``: the
    pseudo-count of agreeing and of disagreeing walls the inlier ratio starts
    from; ``log_ambiguity``: the ambiguity enters as ``-log(1 - ambiguity)``,
    not as itself (:func:`confidence_features`); ``inlier_radius_cells``: how
    near the other map's walls a wall agrees (:func:`overlap_agreement`).
    """

    intercept: float
    weights: tuple[float, ...]
    threshold: float
    inlier_prior: float = 0.0
    log_ambiguity: bool = False
    inlier_radius_cells: float = INLIER_RADIUS_CELLS

    def __post_init__(self) -> None:
        if len(self.weights) != len(CONFIDENCE_FEATURES):
            raise ValueError(f"{len(CONFIDENCE_FEATURES)} weights needed, got {self.weights!r}")

    def __call__(self, features: np.ndarray) -> np.ndarray:
        z = self.intercept + np.asarray(features, np.float64) @ np.asarray(self.weights)
        return 1.0 / (1.0 + np.exp(-np.clip(z, -50.0, 50.0)))

    def features(self, figures: dict) -> np.ndarray:
        """The features of one verification's figures, as this model reads them."""
        return confidence_features(figures, self.inlier_prior, self.log_ambiguity)


#: The shipped confidence models by version (see :class:`ConfidenceModel`). Each estimator pins one
#: (:data:`ESTIMATOR_CONFIDENCE`), so that a model fitted for a new estimator leaves the answers of
#: the earlier ones as they were: ``confidence-v0`` was fitted on sweep-v1, sweep-v0 and orb-v0,
#: ``confidence-v1`` on sweep-v2 (``gridmerge eval align``, docs/merge.md).
CONFIDENCE_MODELS = {
    "confidence-v0": ConfidenceModel(-4.795, (1.954, 0.0, -0.473, 0.0, 0.117), threshold=0.72),
    "confidence-v1": ConfidenceModel(
        -9.946, (1.738, 0.0, -2.857, 0.858, 0.087), threshold=0.8, inlier_prior=5.0
    ),
    "confidence-v2": ConfidenceModel(
        -11.229,
        (1.844, 0.0, -2.982, 0.983, 0.026),
        threshold=0.78,
        inlier_prior=5.0,
        log_ambiguity=True,
        inlier_radius_cells=3.0,
    ),
}
#: The confidence model each built-in estimator pins.
ESTIMATOR_CONFIDENCE = {
    "sweep-v0": "confidence-v0",
    "sweep-v1": "confidence-v0",
    "sweep-v2": "confidence-v1",
    "sweep-v3": "confidence-v2",
    "orb-v0": "confidence-v0",
    "sift-v0": "confidence-v0",
}


def confidence_model(estimator: str) -> ConfidenceModel:
    """The confidence model of a built-in estimator; for a plug-in, the default estimator's."""
    return CONFIDENCE_MODELS[ESTIMATOR_CONFIDENCE.get(estimator, ESTIMATOR_CONFIDENCE[DEFAULT_ESTIMATOR])]


def min_confidence_for(estimator: str) -> float:
    """The threshold alignments of ``estimator`` are refused below unless told otherwise."""
    return confidence_model(estimator).threshold


#: The default estimator's confidence model, and its threshold.
CONFIDENCE_MODEL = confidence_model(DEFAULT_ESTIMATOR)
DEFAULT_MIN_CONFIDENCE = CONFIDENCE_MODEL.threshold
#: The coarsest level of the sweep has at most this many cells on its longer side.
COARSE_MAX_SIDE = 160
#: Rotation peaks of the sweep that are refined (besides the feature baseline's estimate).
SWEEP_CANDIDATES = 6
#: How many clearly different poses an estimate reports beside its answer.
ALTERNATIVES = 3
#: Refinement uses at most this many occupied cells of each map per pyramid level (sweep-v0).
MAX_POINTS = 12_000


@dataclass(frozen=True)
class SweepConfig:
    """What tells one version of the sweep from another (a version pins its answers).

    ``step_rad``: the coarse rotation step; ``coarse_side``: the coarse level's
    longer side (cells); ``coarse_once``: B is brought to the coarse resolution
    once and each turned copy drawn from that, instead of from the full map for
    every rotation; ``fused``: the correlation's five products folded into three
    transforms of B (the same sum, rounded differently); ``preselect``: only the
    rotations near the peaks of the wall orientations' correlation are swept,
    when it has clear peaks (:func:`_rotation_candidates`); ``max_points``: walls
    used per map and level in the refinement, and ``xtol`` and ``ftol`` its
    tolerances (cells, and the turn that moves B's walls by that much; the
    cost's relative change); ``kept``: candidates refined
    beyond the coarsest level (None: all), the others dropped by their agreement there;
    ``translations``: the correlation's peaks per rotation peak that become
    candidates (more than one finds the true shift among repeated structure,
    where a larger overlap at a wrong shift correlates better);
    ``conflict_weight``: what a wall on the other map's free space costs in the
    candidates' ranking, against one agreeing wall (:func:`_score`);
    ``slide``: the answer moved both ways along the direction its agreeing walls
    pin least (:func:`_weakest_direction`), by twice the distance that makes
    poses clearly different, counts as a clearly different pose: two maps that
    only touch along a wall, or share one long aisle, explain each other as
    well slid along it, which the ambiguity then says; ``fused_refine``: the
    refinement's points reach the distance fields through one float32 affine
    (:func:`_refiner`).
    The confidence model a version pins is in :data:`ESTIMATOR_CONFIDENCE`.
    """

    id: str
    step_rad: float
    coarse_side: int
    coarse_once: bool
    fused: bool
    preselect: bool
    max_points: int
    xtol: float
    ftol: float
    kept: int | None
    translations: int = 1
    conflict_weight: float = 1.0
    slide: bool = False
    fused_refine: bool = False


_SWEEP_V0 = SweepConfig(
    "sweep-v0",
    step_rad=math.radians(1.0),
    coarse_side=COARSE_MAX_SIDE,
    coarse_once=False,
    fused=False,
    preselect=False,
    max_points=MAX_POINTS,
    xtol=1e-3,
    ftol=1e-7,
    kept=None,
)
# Several times faster on a 1000 x 1000 pair (benchmarks/perf/align.py); the refinement closes
# the coarser step, as the labelled set shows (docs/merge.md).
_SWEEP_V1 = SweepConfig(
    "sweep-v1",
    step_rad=math.radians(2.0),
    coarse_side=128,
    coarse_once=True,
    fused=True,
    preselect=True,
    max_points=3000,
    xtol=1e-2,
    ftol=1e-5,
    kept=3,
)
# Finds the true shift among repeated structure, and the truth among a point-symmetric world's
# twins; how its settings were chosen is in docs/merge.md.
_SWEEP_V2 = dataclasses.replace(
    _SWEEP_V1, id="sweep-v2", kept=5, translations=3, conflict_weight=5.0, slide=True
)
SWEEPS = {
    cfg.id: cfg
    for cfg in (
        _SWEEP_V0,
        _SWEEP_V1,
        _SWEEP_V2,
        # sweep-v2 with a faster refinement, and confidence-v2: an ambiguity that can veto, and a
        # wider inlier radius.
        dataclasses.replace(_SWEEP_V2, id="sweep-v3", fused_refine=True),
    )
}

_IDENTITY = Pose2(0.0, 0.0, 0.0)


class AlignmentRefused(GridmergeError):
    """An estimated alignment too uncertain to merge on: nothing is written (exit code 3)."""

    exit_code = 3


@dataclass(frozen=True)
class Alignment:
    """An estimate of the pose of map B's frame in map A's frame.

    ``confidence`` in [0, 1] comes from :func:`verify` whatever the
    estimator; ``details`` holds its parts and estimator-specific figures.
    """

    pose: Pose2
    confidence: float
    estimator: str
    details: dict = field(default_factory=dict)


# -- verification ----------------------------------------------------------------------
def _distance_to(mask: np.ndarray) -> np.ndarray:
    """Euclidean distance (cells) from every cell to the nearest True cell of ``mask``."""
    if not mask.any():
        return np.full(mask.shape, np.inf, np.float32)
    return cv2.distanceTransform(np.where(mask, 0, 1).astype(np.uint8), cv2.DIST_L2, 5)


def overlap_agreement(
    a: OccupancyGrid, b: OccupancyGrid, pose: Pose2, inlier_radius_cells: float = INLIER_RADIUS_CELLS
) -> dict:
    """Counts of agreeing and conflicting walls when B is placed on A's grid at ``pose``.

    Returns a dict with ``inliers`` (occupied cells of either map, inside the
    other's known area, within ``inlier_radius_cells`` of its walls),
    ``overlap_occupied`` (occupied cells of either map inside the other's known
    area), ``conflicts`` (occupied cells lying on the other map's free space,
    away from its walls), and ``occupied_total`` (both maps' occupied cells).
    Isolated occupied cells (noise specks, not walls) are left out everywhere.
    Both grids must have the same resolution.
    """
    return _agreement(_Walls(a), b, pose, inlier_radius_cells)


def _agreement(a: _Walls, b: OccupancyGrid, pose: Pose2, inlier_radius_cells: float) -> dict:
    w = _placed_walls(a, b, pose, inlier_radius_cells)
    b_normals = _normal_directions(w.b_occ)
    return {
        "inliers": w.inliers,
        "overlap_occupied": int((w.b_occ & a.grid.known).sum() + (a.occ & w.bw.known).sum()),
        "conflicts": w.conflicts(),
        "occupied_total": int(a.occ.sum() + _structure(b.occupied).sum()),
        "constraint": _constraint(b_normals, w.near_a) + _constraint(a.normals, w.near_b),
    }


@dataclass(frozen=True, eq=False)
class _Walls:
    """Map A's walls and what depends on them alone (their distance field and normals): computed
    once per estimate, however many poses of B are tried against them."""

    grid: OccupancyGrid

    @functools.cached_property
    def occ(self) -> np.ndarray:
        return _structure(self.grid.occupied)

    @functools.cached_property
    def dist(self) -> np.ndarray:
        return _distance_to(self.occ)

    @functools.cached_property
    def normals(self) -> np.ndarray:
        return _normal_directions(self.occ)


@dataclass(frozen=True)
class _PlacedWalls:
    """B placed on A's grid (``bw``), both maps' walls, their distance fields, and the walls of
    each map that lie in the other's known area within ``radius`` cells of its walls (``near_a``:
    B's, ``near_b``: A's)."""

    a: _Walls
    bw: OccupancyGrid
    b_occ: np.ndarray
    d_b: np.ndarray
    near_a: np.ndarray
    near_b: np.ndarray
    radius: float

    @property
    def inliers(self) -> int:
        return int(self.near_a.sum() + self.near_b.sum())

    def conflicts(self) -> int:
        """Walls of either map on the other's free space, away from its walls."""
        return int(
            (self.b_occ & self.a.grid.free & (self.a.dist > self.radius)).sum()
            + (self.a.occ & self.bw.free & (self.d_b > self.radius)).sum()
        )


def _placed_walls(
    a: _Walls, b: OccupancyGrid, pose: Pose2, radius: float = INLIER_RADIUS_CELLS
) -> _PlacedWalls:
    bw = resample_onto(b, a.grid.spec, pose)
    b_occ = _structure(bw.occupied)
    d_b = _distance_to(b_occ)
    near_a = b_occ & a.grid.known & (a.dist <= radius)
    near_b = a.occ & bw.known & (d_b <= radius)
    return _PlacedWalls(a, bw, b_occ, d_b, near_a, near_b, radius)


def _weakest_direction(a: _Walls, b: OccupancyGrid, pose: Pose2) -> np.ndarray:
    """The unit direction (A's frame) along which the agreeing walls pin B's position least: along
    the walls, where they all run one way (:func:`_constraint`)."""
    w = _placed_walls(a, b, pose)
    m = _normal_matrix(_normal_directions(w.b_occ), w.near_a) + _normal_matrix(a.normals, w.near_b)
    vx, vy = np.linalg.eigh(m)[1][:, 0]  # grid axes: columns, then rows (row 0 at the bottom)
    c, s = math.cos(a.grid.origin.yaw), math.sin(a.grid.origin.yaw)
    return np.array([c * vx - s * vy, s * vx + c * vy])


def _normal_directions(walls: np.ndarray) -> np.ndarray:
    """Per cell, the direction (radians, modulo pi) of the walls' normal, from the structure tensor:
    unlike the gradient itself, it is right on a one-cell wall's ridge too."""
    w = walls.astype(np.float32)
    gx, gy = cv2.Sobel(w, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(w, cv2.CV_32F, 0, 1, ksize=3)
    jxx, jyy, jxy = (cv2.GaussianBlur(v, (7, 7), 1.5) for v in (gx * gx, gy * gy, gx * gy))
    return 0.5 * np.arctan2(2 * jxy, jxx - jyy)


def _constraint(normals: np.ndarray, where: np.ndarray) -> float:
    """How well the walls at ``where`` pin a translation down: the smaller eigenvalue of the sum of
    their unit normals' outer products (about the count of walls across the weakest direction;
    ``normals``: :func:`_normal_directions` of the walls).

    Walls that all run one way (a corridor) pin nothing along them, however many
    agree: the degeneracy that ICP analyses by the same matrix.
    """
    return max(0.0, float(np.linalg.eigvalsh(_normal_matrix(normals, where))[0]))


def _normal_matrix(normals: np.ndarray, where: np.ndarray) -> np.ndarray:
    """The sum of the outer products of the unit normals at ``where`` (grid axes)."""
    if not where.any():
        return np.zeros((2, 2))
    theta = normals[where]
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c @ c, c @ s], [c @ s, s @ s]], np.float64)


def _structure(occupied: np.ndarray) -> np.ndarray:
    """Occupied cells with at least one occupied 8-neighbour: walls, not isolated noise specks."""
    counts = cv2.filter2D(
        occupied.astype(np.uint8), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT
    )
    return occupied & (counts >= 2)


def _score(a: _Walls, b: OccupancyGrid, pose: Pose2, conflict_weight: float = 1.0) -> float:
    """The figure candidates are ranked by: agreeing walls minus ``conflict_weight`` per conflicting
    one (:func:`overlap_agreement`'s counts, without the constraint it costs most to compute)."""
    w = _placed_walls(a, b, pose)
    return float(w.inliers - conflict_weight * w.conflicts())


def confidence_features(figures: dict, inlier_prior: float = 0.0, log_ambiguity: bool = False) -> np.ndarray:
    """The :data:`CONFIDENCE_FEATURES` of one verification's figures (see :func:`verify`).

    The inlier ratio enters as a logit and the overlap as logarithms, so that
    the model sees a ratio of 0.99 as far better than 0.95. With an
    ``inlier_prior`` of k the ratio is (inliers + k) / (overlap + 2k), and 0
    without any overlap: every wall agreeing over a short overlap (two maps
    that only touch along a wall) is weaker evidence than nearly every wall
    over a long one. With ``log_ambiguity`` the ambiguity a enters as
    ``-log(1 - a)``: a rival explaining the maps nearly as well as the answer
    (a near 1) then outweighs any amount of agreement, as it should, which a
    linear term cannot do against a long overlap's large logarithm.
    """
    n = figures["overlap_occupied"]
    k = inlier_prior
    ratio = min(max((figures["inliers"] + k) / (n + 2 * k) if n else 0.0, 1e-3), 1 - 1e-3)
    share = max(n / figures["occupied_total"] if figures["occupied_total"] else 0.0, 1e-3)
    ambiguity = figures.get("ambiguity", 0.0)
    return np.array(
        [
            math.log(ratio / (1 - ratio)),
            math.log(share),
            -math.log1p(-min(ambiguity, 1 - 1e-3)) if log_ambiguity else ambiguity,
            math.log1p(n),
            math.log1p(figures.get("constraint", 0.0)),
        ]
    )


def verify(
    a: OccupancyGrid,
    b: OccupancyGrid,
    pose: Pose2,
    *,
    ambiguity: float = 0.0,
    model: ConfidenceModel = CONFIDENCE_MODEL,
) -> dict:
    """The confidence of ``pose`` (B's frame in A's frame) and the figures it comes from.

    The figures: ``inlier_ratio``, the share of the overlap's occupied cells near
    the other map's walls; ``overlap_share``, the share of both maps' occupied
    cells that lie in the overlap (two maps that only touch along one wall have
    a small one); ``ambiguity``, how well the best clearly different candidate
    pose explains the maps relative to the chosen one (0 when unknown); and the
    counts of :func:`overlap_agreement`. The confidence is ``model`` of them
    (by default the default estimator's). The grids are brought to the finer resolution.

    >>> g = OccupancyGrid.from_trinary(np.pad(np.eye(20, dtype=int) * 100, 5), 0.1)
    >>> verify(g, g, Pose2(0.0, 0.0, 0.0))["inlier_ratio"]
    1.0
    """
    a, b = _common_resolution(a, b)
    return _verify(_Walls(a), b, pose, ambiguity, model)


def _verify(a: _Walls, b: OccupancyGrid, pose: Pose2, ambiguity: float, model: ConfidenceModel) -> dict:
    """:func:`verify` of grids of one resolution, A's walls computed once for many poses."""
    agr = _agreement(a, b, pose, model.inlier_radius_cells) | {"ambiguity": float(ambiguity)}
    n = agr["overlap_occupied"]
    return {
        "confidence": round(float(model(model.features(agr))), 6),
        "inlier_ratio": float(agr["inliers"] / n if n else 0.0),
        "overlap_share": float(n / agr["occupied_total"] if agr["occupied_total"] else 0.0),
        **agr,
    }


def check_confidence(alignment: Alignment, min_confidence: float | None = None, *, what="") -> None:
    """Raise :class:`AlignmentRefused` when ``alignment`` is below ``min_confidence``
    (None: its estimator's threshold, :func:`min_confidence_for`)."""
    if min_confidence is None:
        min_confidence = min_confidence_for(alignment.estimator)
    if alignment.confidence < min_confidence:
        d = alignment.details
        raise AlignmentRefused(
            f"alignment{' of ' + what if what else ''} refused: confidence {alignment.confidence:.3f} < "
            f"{min_confidence:g} ({alignment.estimator}: inlier ratio {d.get('inlier_ratio', 0):.2f}, "
            f"overlap share {d.get('overlap_share', 0):.2f}, ambiguity {d.get('ambiguity', 0):.2f}); "
            "the maps may not overlap: give --transform instead"
        )


# -- shared preparation ----------------------------------------------------------------
def _common_resolution(a: OccupancyGrid, b: OccupancyGrid) -> tuple[OccupancyGrid, OccupancyGrid]:
    res = min(a.resolution_m, b.resolution_m)
    return tuple(g if math.isclose(g.resolution_m, res) else resample(g, res) for g in (a, b))  # type: ignore[return-value]


def _prepare(a: OccupancyGrid, b: OccupancyGrid) -> tuple[OccupancyGrid, OccupancyGrid]:
    """Both maps at the finer resolution, cropped to what they know (frames unchanged)."""
    for name, g in (("A", a), ("B", b)):
        if not g.occupied.any():
            raise MapValueError(f"map {name} has no occupied cell: nothing to align on")
        if int(g.occupied.sum()) < MIN_WALL_CELLS:
            raise AlignmentRefused(
                f"map {name} has only {int(g.occupied.sum())} occupied cells; at least {MIN_WALL_CELLS} "
                "are needed to estimate an alignment (give --transform)"
            )
    a, b = _common_resolution(a, b)
    return crop_unknown(a, 2), crop_unknown(b, 2)


def _occupied_points(g: OccupancyGrid, limit: int = MAX_POINTS) -> np.ndarray:
    """Frame coordinates (metres) of the centres of up to ``limit`` occupied cells (evenly strided)."""
    rc = np.argwhere(g.occupied).astype(np.float64) + 0.5
    if len(rc) > limit:
        rc = rc[np.linspace(0, len(rc) - 1, limit).astype(np.int64)]
    return g.cell_to_world(rc)


def _apply(pose: Pose2, xy: np.ndarray) -> np.ndarray:
    m = pose.matrix()
    return xy @ m[:2, :2].T + m[:2, 2]


# -- baseline: features + RANSAC -------------------------------------------------------
def _map_image(g: OccupancyGrid) -> np.ndarray:
    """The grey image multirobot_map_merge matches on: occupied dark, free light, unknown between."""
    img = np.full(g.shape, 127, np.uint8)
    img[g.free] = 255
    img[g.occupied] = 0
    return img


def estimate_features(a: OccupancyGrid, b: OccupancyGrid, *, detector: str = "orb") -> Alignment:
    """The ``multirobot_map_merge`` baseline: features, ratio test, RANSAC, no scale.

    ``details["feature_confidence"]`` is OpenCV stitching's
    ``inliers / (8 + 0.3 * matches)``, the figure multirobot_map_merge
    thresholds; ``confidence`` comes from :func:`verify` as for every estimator.
    """
    a, b = _prepare(a, b)
    pose, feats = _feature_pose(a, b, detector)
    name = f"{detector}-v0"
    model = confidence_model(name)
    if pose is None:
        return Alignment(
            _IDENTITY, 0.0, name, {**feats, **verify(a, b, _IDENTITY, model=model)} | {"confidence": 0.0}
        )
    ver = verify(a, b, pose, model=model)
    return Alignment(pose, ver["confidence"], name, {**feats, **ver})


def _feature_pose(a: OccupancyGrid, b: OccupancyGrid, detector: str) -> tuple[Pose2 | None, dict]:
    if detector == "orb":
        det, norm = cv2.ORB_create(nfeatures=2000), cv2.NORM_HAMMING
    elif detector == "sift":
        det, norm = cv2.SIFT_create(), cv2.NORM_L2
    else:
        raise MapValueError(f"detector must be 'orb' or 'sift', got {detector!r}")
    kp_a, des_a = det.detectAndCompute(_map_image(a), None)
    kp_b, des_b = det.detectAndCompute(_map_image(b), None)
    info = {"keypoints": [len(kp_a), len(kp_b)], "matches": 0, "ransac_inliers": 0, "feature_confidence": 0.0}
    if des_a is None or des_b is None or len(kp_a) < 2 or len(kp_b) < 2:
        return None, info
    pairs = cv2.BFMatcher(norm).knnMatch(des_b, des_a, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.8 * p[1].distance]
    info["matches"] = len(good)
    if len(good) < 3:
        return None, info
    # Keypoints are at pixel centres; cell coordinates put centres at +0.5; the arrays are row 0 = bottom.
    src = b.cell_to_world(
        np.array([[kp_b[m.queryIdx].pt[1] + 0.5, kp_b[m.queryIdx].pt[0] + 0.5] for m in good])
    )
    dst = a.cell_to_world(
        np.array([[kp_a[m.trainIdx].pt[1] + 0.5, kp_a[m.trainIdx].pt[0] + 0.5] for m in good])
    )
    m, inl = cv2.estimateAffinePartial2D(
        src,
        dst,
        method=cv2.RANSAC,
        ransacReprojThreshold=3.0 * a.resolution_m,
        maxIters=5000,
        confidence=0.999,
    )
    if m is None or inl is None or not inl.any():
        return None, info
    inl = inl.ravel().astype(bool)
    info["ransac_inliers"] = int(inl.sum())
    info["feature_confidence"] = float(inl.sum() / (8 + 0.3 * len(good)))
    yaw = math.atan2(m[1, 0], m[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    t = (dst[inl] - src[inl] @ rot.T).mean(axis=0)  # the unit-scale translation over the inliers
    return Pose2(float(t[0]), float(t[1]), wrap_angle(yaw)), info


# -- default: exhaustive coarse sweep + pyramid refinement ----------------------------------
def _class_channels(g: OccupancyGrid) -> tuple[np.ndarray, ...]:
    """occupied, occupied dilated by one cell, free away from walls, free: float32 masks."""
    occ = g.occupied
    dil = cv2.dilate(occ.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return tuple(m.astype(np.float32) for m in (occ, dil, g.free & ~dil, g.free))


#: Weights of the correlation score: wall on wall (each direction), wall on free, free on free.
_W_OCC, _W_CONFLICT, _W_FREE = 1.0, 1.0, 0.02


#: Rotation preselection: peaks of the orientation correlation kept (each with its turn by 180°),
#: how far around each the sweep looks, and how clear the peaks must be (best over mean: about 4-9
#: in offices and warehouses, 1.1-1.3 in caves, 1.9 for rasterised circles).
PRESELECT_PEAKS, PRESELECT_SPAN_RAD, PRESELECT_CLEAR = 4, math.radians(6.0), 2.5


def _orientations(g: OccupancyGrid) -> np.ndarray:
    """Histogram (1 degree bins over [0, 180)) of the wall normals' directions in g's frame."""
    walls = _structure(g.occupied)
    theta = _normal_directions(walls)[walls] + g.origin.yaw
    hist = np.bincount(np.floor(np.degrees(theta) % 180.0).astype(np.int64) % 180, minlength=180)
    k = np.exp(-0.5 * (np.arange(-3, 4) / 1.0) ** 2)  # a circular Gaussian blur of one bin
    return np.convolve(np.concatenate([hist[-3:], hist, hist[:3]]).astype(np.float64), k, "valid")


def _rotation_candidates(a: OccupancyGrid, b: OccupancyGrid, step_rad: float) -> np.ndarray | None:
    """The sweep's rotations near where the walls' orientations of B, turned, meet A's (None: all).

    A turn of B by ψ moves its orientation histogram by ψ (modulo 180°); the
    circular correlation of the two histograms peaks there, and at ψ + 90° in a
    building of right angles. Every peak stands for ψ and ψ + 180°. Where the
    correlation has no clear peak (a cave's curved walls), every rotation is swept.
    """
    ha, hb = _orientations(a), _orientations(b)
    corr = np.fft.irfft(np.fft.rfft(ha) * np.conj(np.fft.rfft(hb)), n=180)  # corr[k]: B turned by k deg
    if not corr.mean() > 0 or corr.max() < PRESELECT_CLEAR * corr.mean():
        return None
    peaks: list[int] = []
    for k in np.argsort(-corr, kind="stable"):
        if corr[k] < 0.5 * corr.max() or len(peaks) == PRESELECT_PEAKS:
            break
        if all(min(abs(k - j), 180 - abs(k - j)) >= 5 for j in peaks):
            peaks.append(int(k))
    angles = np.arange(0.0, 2 * math.pi, step_rad)
    centres = np.radians([p + half for p in peaks for half in (0.0, 180.0)])
    near = np.abs(np.angle(np.exp(1j * (angles[:, None] - centres[None, :])))) <= PRESELECT_SPAN_RAD
    return angles[near.any(axis=1)]


def _sweep(a: OccupancyGrid, b: OccupancyGrid, res_m: float, cfg: SweepConfig) -> list[tuple[float, Pose2]]:
    """Every rotation at ``res_m``, every translation by FFT; the best poses per rotation peak
    (``cfg.translations`` of them at most), the peaks best first."""
    import scipy.fft  # 0.1-0.2 s to import: only when an alignment is estimated

    ca = resample_onto(a, union_canvas([a.spec], resolution_m=res_m))
    chosen = _rotation_candidates(a, b, cfg.step_rad) if cfg.preselect else None
    if cfg.coarse_once:
        b = resample(b, res_m)
    angles = np.arange(0.0, 2 * math.pi, cfg.step_rad) if chosen is None else chosen
    rots = [Pose2(0.0, 0.0, float(t)) for t in angles]
    specs = [union_canvas([b.spec], [p], resolution_m=res_m) for p in rots]
    hb = max(s.shape[0] for s in specs)
    wb = max(s.shape[1] for s in specs)
    ha, wa = ca.shape
    shape = (scipy.fft.next_fast_len(ha + hb), scipy.fft.next_fast_len(wa + wb))
    a_occ, a_dil, a_free_s, a_free = (scipy.fft.rfft2(m, s=shape) for m in _class_channels(ca))
    a_wall = _W_OCC * a_dil - _W_CONFLICT * a_free_s  # what B's walls meet, for the fused form
    best_score = np.empty(len(angles))
    shifts: list[list[tuple[float, Pose2]]] = []  # per rotation: its translation peaks, best first
    for k in range(0, len(angles), 45):  # chunks keep the FFT buffers small
        chunk = list(range(k, min(k + 45, len(angles))))
        stack = np.zeros((4, len(chunk), hb, wb), np.float32)
        for j, i in enumerate(chunk):
            cb = resample_onto(b, specs[i], rots[i])
            for c, m in enumerate(_class_channels(cb)):
                stack[c, j, : m.shape[0], : m.shape[1]] = m
        if cfg.fused:
            b_wall = _W_OCC * stack[1] - _W_CONFLICT * stack[2]  # what A's walls meet
            b_occ, b_wall, b_free = (
                np.conj(scipy.fft.rfft2(m, s=shape)) for m in (stack[0], b_wall, stack[3])
            )
            spec_sum = a_wall * b_occ + a_occ * b_wall + _W_FREE * a_free * b_free
        else:
            b_occ, b_dil, b_free_s, b_free = (np.conj(scipy.fft.rfft2(stack[c], s=shape)) for c in range(4))
            spec_sum = (
                _W_OCC * (a_dil * b_occ + a_occ * b_dil)
                - _W_CONFLICT * (a_free_s * b_occ + a_occ * b_free_s)
                + _W_FREE * a_free * b_free
            )
        corr = scipy.fft.irfft2(spec_sum, s=shape)  # (chunk, H, W): corr[k] = sum_u A[u + k] B[u]
        for j, i in enumerate(chunk):
            peaks = _translation_peaks(corr[j], cfg.translations)
            best_score[i] = peaks[0][0]
            poses = []
            for _, (kr, kc) in peaks:
                kr = kr if kr < ha else kr - shape[0]
                kc = kc if kc < wa else kc - shape[1]
                # B canvas cell (r, c) lies on A canvas cell (r + kr, c + kc); both canvases are axis-aligned.
                t = np.array(ca.origin[:2]) - np.array(specs[i].origin[:2]) + res_m * np.array([kc, kr])
                poses.append(Pose2(float(t[0]), float(t[1]), float(angles[i])))
            shifts.append([(s, p) for (s, _), p in zip(peaks, poses, strict=True)])
    # Rotation peaks: local maxima of the circular score curve, best first, at least 5 degrees apart.
    order = np.argsort(-best_score, kind="stable")
    picked: list[int] = []
    for i in order:
        if all(abs(wrap_angle(angles[i] - angles[j])) >= math.radians(5.0) - 1e-9 for j in picked):
            picked.append(int(i))
        if len(picked) == SWEEP_CANDIDATES:
            break
    return [sp for i in picked for sp in shifts[i]]


#: Translation peaks of one rotation: at least this far apart (coarse cells), and at least this share
#: of the rotation's best correlation.
PEAK_SEPARATION_CELLS, PEAK_SHARE = 4, 0.5


def _translation_peaks(corr: np.ndarray, count: int) -> list[tuple[float, tuple[int, int]]]:
    """The best ``count`` local maxima of a correlation surface, best first: (value, (row, col)).

    The first is the global maximum (the first in row-major order on a tie);
    the others are maxima of their own neighbourhood that reach
    :data:`PEAK_SHARE` of it.
    """
    flat = corr.reshape(-1)
    top = int(flat.argmax())
    out = [(float(flat[top]), divmod(top, corr.shape[1]))]
    if count == 1 or not flat[top] > 0:
        return out
    side = 2 * PEAK_SEPARATION_CELLS + 1
    surface = corr.astype(np.float32)
    local = surface >= cv2.dilate(surface, np.ones((side, side), np.uint8))
    local.reshape(-1)[top] = False
    idx = np.flatnonzero(local & (surface >= PEAK_SHARE * flat[top]))
    for k in idx[np.argsort(-flat[idx], kind="stable")][: count - 1]:
        out.append((float(flat[k]), divmod(int(k), corr.shape[1])))
    return out


def _refiner(
    a: OccupancyGrid, b: OccupancyGrid, max_points: int = MAX_POINTS, fused: bool = False
) -> Callable[..., Pose2]:
    """``refine(pose, xtol=1e-3, ftol=1e-7)``: the pose minimising a symmetric robust chamfer cost
    over (x, y, yaw), at ``a``'s resolution; the maps' distance fields and points are computed
    once, for every pose refined at this level.

    The cost is the mean over both maps' occupied cells of
    ``d^2 / (d^2 + sigma^2)``, ``d`` the distance (cells) to the other map's
    nearest wall and ``sigma`` 1.5 cells: it pulls walls together yet ignores
    walls that only one map has. ``fused``: each map's points reach the other's
    field through one float32 affine per evaluation (the same cost, rounded
    differently, in fewer array passes).
    """
    import scipy.optimize  # 0.5-0.9 s to import: only when an estimate is refined

    res = a.resolution_m
    pts_a, pts_b = _occupied_points(a, max_points), _occupied_points(b, max_points)
    sigma2 = 1.5**2
    radius = max(float(np.sqrt(((pts_b - pts_b.mean(axis=0)) ** 2).sum(axis=1).mean())) / res, 1.0)

    def robust(dist: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
        d = cv2.remap(
            dist, cols[None], rows[None], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1e3
        )[0]
        return d * d / (d * d + sigma2)

    def sampler(g: OccupancyGrid, pts: np.ndarray) -> Callable[[Pose2], np.ndarray]:
        """The cost's terms of ``pts`` (the other map's frame) placed on ``g``'s walls by a pose."""
        dist = _distance_to(g.occupied).astype(np.float32)
        spec = g.spec
        if fused:  # world -> (col, row) of the field's samples, which sit at cell centres
            to_cells = np.linalg.inv(np.vstack([spec.cell_affine(), [0.0, 0.0, 1.0]]))
            to_cells[:2, 2] -= 0.5
            homogeneous = np.column_stack([pts, np.ones(len(pts))]).astype(np.float32)

            def at(pose: Pose2) -> np.ndarray:
                m = (to_cells @ pose.matrix()).astype(np.float32)
                return robust(dist, homogeneous @ m[0], homogeneous @ m[1])

            return at

        def at_float64(pose: Pose2) -> np.ndarray:
            rows, cols = spec.world_to_rows_cols(_apply(pose, pts))
            return robust(dist, (cols - 0.5).astype(np.float32), (rows - 0.5).astype(np.float32))

        return at_float64

    on_a, on_b = sampler(a, pts_b), sampler(b, pts_a)

    def refine(pose: Pose2, xtol: float = 1e-3, ftol: float = 1e-7) -> Pose2:
        centre = _apply(pose, pts_b).mean(axis=0)
        about = Pose2(float(centre[0]), float(centre[1]), 0.0)

        def pose_of(x: np.ndarray) -> Pose2:
            delta = Pose2(x[0] * res, x[1] * res, x[2] / radius)
            return about.compose(delta).compose(about.inverse()).compose(pose)

        def cost(x: np.ndarray) -> float:
            p = pose_of(x)
            return float(on_a(p).mean() + on_b(p.inverse()).mean())

        res_opt = scipy.optimize.minimize(
            cost, np.zeros(3), method="Powell", options={"xtol": xtol, "ftol": ftol}
        )
        return pose_of(res_opt.x)

    return refine


def _distinct(p: Pose2, q: Pose2, centre: np.ndarray, tol_m: float) -> bool:
    """Whether two poses place the point ``centre`` (B's frame) further apart than ``tol_m`` or 3 degrees."""
    d = np.linalg.norm(_apply(p, centre[None]) - _apply(q, centre[None]))
    return bool(d > tol_m or abs(wrap_angle(p.yaw - q.yaw)) > math.radians(3.0))


def estimate_sweep(a: OccupancyGrid, b: OccupancyGrid, cfg: SweepConfig = SWEEPS["sweep-v0"]) -> Alignment:
    """The sweep (see the module docstring), in the version ``cfg``; deterministic."""
    a, b = _prepare(a, b)
    res = a.resolution_m
    side = max(*a.shape, *b.shape)
    coarse = max(res, res * side / cfg.coarse_side)
    levels = [coarse]
    while levels[-1] / 2 > res * 1.5:
        levels.append(levels[-1] / 2)
    levels.append(res)
    candidates = [p for _, p in _sweep(a, b, coarse, cfg)]
    feat_pose, feats = _feature_pose(a, b, "orb")
    if feat_pose is not None:
        candidates.append(feat_pose)
    swept = len(candidates)
    pyramid = [(resample(a, r), resample(b, r)) for r in levels[:-1]]
    for level, (ga, gb) in enumerate(pyramid):
        refine = _refiner(ga, gb, cfg.max_points, cfg.fused_refine)
        candidates = [refine(pose, cfg.xtol, cfg.ftol) for pose in candidates]
        if level == 0 and cfg.kept is not None:  # the best explained at the coarsest level go on
            walls = _Walls(ga)
            candidates = sorted(candidates, key=lambda p: -_score(walls, gb, p, cfg.conflict_weight))[
                : cfg.kept
            ]
    refine = _refiner(a, b, cfg.max_points, cfg.fused_refine)
    walls = _Walls(a)
    refined = [
        (_score(walls, b, p, cfg.conflict_weight), p)
        for p in (refine(q, cfg.xtol, cfg.ftol) for q in candidates)
    ]
    refined.sort(key=lambda sp: -sp[0])
    best_score, best = refined[0]
    centre = b.cell_to_world(np.array(b.shape, np.float64) / 2)
    tol_m = max(5 * res, 0.02 * max(b.spec.size_m))
    # Ambiguity: how well the best clearly different pose explains the maps (agreeing minus
    # conflicting walls), relative to the best; a figure of the maps alone, so that the
    # confidence model can be fitted on it.
    distinct = [(s, p) for s, p in refined[1:] if _distinct(best, p, centre, tol_m)]
    if cfg.slide:  # the answer slid along the walls, where they pin it least, competes too
        step = 2 * tol_m * _weakest_direction(walls, b, best)
        slid = [Pose2(best.x + k * step[0], best.y + k * step[1], best.yaw) for k in (-1, 1)]
        distinct += [(_score(walls, b, p, cfg.conflict_weight), p) for p in slid]
        distinct.sort(key=lambda sp: -sp[0])
    ambiguity = max(s for s, _ in distinct) / best_score if distinct and best_score > 0 else 0.0
    model = confidence_model(cfg.id)
    ver = _verify(walls, b, best, min(max(ambiguity, 0.0), 1.0), model)
    # The clearly different poses, best explained first: what a user checks when an answer is ambiguous.
    alternatives: list[dict] = []
    for _, p in distinct:
        if all(_distinct(Pose2(q["x"], q["y"], q["yaw"]), p, centre, tol_m) for q in alternatives):
            conf = _verify(walls, b, p, 0.0, model)["confidence"]
            alternatives.append({"x": p.x, "y": p.y, "yaw": p.yaw, "confidence": conf})
        if len(alternatives) == ALTERNATIVES:
            break
    details = {
        **ver,
        "levels_m": levels,
        "candidates": swept,
        "orb": feats,
        "alternatives": alternatives,
    }
    return Alignment(best, ver["confidence"], cfg.id, details)


#: Registered estimators, by versioned id.
ESTIMATORS: dict[str, Callable[[OccupancyGrid, OccupancyGrid], Alignment]] = {
    **{name: functools.partial(estimate_sweep, cfg=cfg) for name, cfg in SWEEPS.items()},
    "orb-v0": lambda a, b: estimate_features(a, b, detector="orb"),
    "sift-v0": lambda a, b: estimate_features(a, b, detector="sift"),
}


def resolve_estimator(name: str) -> Callable[[OccupancyGrid, OccupancyGrid], Alignment]:
    """A built-in estimator by id, or a plug-in (:mod:`merge.plugins`) whose answers are checked."""
    if name in ESTIMATORS:
        return ESTIMATORS[name]
    fn = load_plugin(name, ESTIMATOR_GROUP, "estimator", list(ESTIMATORS))
    if not callable(fn):
        raise ConfigError(f"estimator plug-in {name!r} is not callable: {type(fn).__name__}")

    def checked(a: OccupancyGrid, b: OccupancyGrid) -> Alignment:
        al = fn(a, b)
        ok = (
            isinstance(al, Alignment)
            and isinstance(al.pose, Pose2)
            and all(math.isfinite(v) for v in al.pose)
            and 0.0 <= al.confidence <= 1.0
        )
        if not ok:
            raise ConfigError(
                f"estimator plug-in {name!r} must return an Alignment with a finite pose and a "
                f"confidence in [0, 1], got {al!r:.120}"
            )
        return al

    return checked


def estimate(a: OccupancyGrid, b: OccupancyGrid, estimator: str = DEFAULT_ESTIMATOR) -> Alignment:
    """Estimate the pose of B's frame in A's frame with a registered estimator or a plug-in."""
    return resolve_estimator(estimator)(a, b)


def canvas_for(grids: list[OccupancyGrid], poses: list[Pose2]) -> GridSpec:
    """The output grid: the inputs' common grid when they share one, else their union in A's frame."""
    specs = [g.spec for g in grids]
    res = min(s.resolution_m for s in specs)
    if all(s == specs[0] for s in specs) and all(p == _IDENTITY for p in poses):
        return specs[0]
    return union_canvas(specs, poses, resolution_m=res)
