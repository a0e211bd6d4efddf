"""Merging maps end to end: place them (given poses or estimated ones), judge their regions, fuse.

:func:`merge_maps` is what ``gridmerge merge`` and the benchmark call. Poses
are those of each map's frame in the first map's frame (A's); the output lies
in A's frame. When every input already shares one grid and no pose moves it
(the ``robot_K.world.yaml`` maps of ``gridmerge simulate``) the output uses
that grid; otherwise it is the axis-aligned union of the placed maps at the
finest input resolution, and coarser inputs are resampled to it (nearest
cell), which :attr:`MergeOutput.resampled` reports.

Region quality is judged on each map in its own frame and grid (as the map
was made, so that resampling does not change the judgement), then carried onto
the canvas with the map's pose. With ``estimate``, maps after the second are
aligned one by one against the ``max`` merge of those already placed, so a map
that overlaps any earlier map, not only A, can be placed; the rules then fuse
all maps jointly (:mod:`merge.rules`), so the merge itself is order-free.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import quality
from mapping import (
    DEFAULT_MAX_CELLS,
    GridSpec,
    MapFormatError,
    MapValueError,
    OccupancyGrid,
    Pose2,
    resample_onto,
    warp_values,
)
from merge.align import (
    DEFAULT_ESTIMATOR,
    Alignment,
    AlignmentRefused,
    canvas_for,
    check_confidence,
    estimate,
    min_confidence_for,
)
from merge.consistency import Placement, place_consistently
from merge.rules import DEFAULT_METHOD, DEFAULT_PARAMS, Fusion, MergeRule, RuleParams, get_rule, merge_aligned

_IDENTITY = Pose2(0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class MergeOutput:
    """The merged map and how it was made.

    ``poses[i]``: map i's frame in map 0's frame (``poses[0]`` is the
    identity). ``alignments[i]``: the estimate behind ``poses[i]`` (None when
    given). ``input_scores[i]``: map i's overall quality (``quality.score``;
    None when the rule uses none or no fragment qualified). ``shares[i]``: map
    i's share of the merged map's known-to-some-input cells (see
    :meth:`merge.rules.Fusion.shares`). ``resampled[i]``: whether map i was
    resampled to another resolution (``resolution_m``, the finest input's).
    ``regions[i]``: map i's region quality on the output grid (None without).
    """

    grid: OccupancyGrid
    method: str
    poses: list[Pose2]
    alignments: list[Alignment | None]
    input_scores: list[float | None]
    shares: list[float]
    resampled: list[bool]
    aligned: list[OccupancyGrid] = field(repr=False)
    regions: list[np.ndarray | None] = field(repr=False)
    fusion: Fusion = field(repr=False)
    #: How the maps were placed when their poses were estimated (:mod:`merge.consistency`).
    placement: Placement | None = field(default=None, repr=False)

    @property
    def resolution_m(self) -> float:
        return self.grid.resolution_m

    @property
    def confidence(self) -> float | None:
        """The lowest confidence among the estimated alignments (None when all were given)."""
        conf = [a.confidence for a in self.alignments if a is not None]
        return min(conf) if conf else None


def warp_field(values: np.ndarray, src: GridSpec, target: GridSpec, pose: Pose2 = _IDENTITY) -> np.ndarray:
    """Carry a per-cell field (NaN = none) onto ``target`` with the nearest cell; NaN outside ``src``.

    ``target`` must not be coarser than ``src`` (nearest cell keeps the values).
    """
    if target.resolution_m > src.resolution_m * (1 + 1e-9):
        raise MapValueError(f"warp_field needs a target at least as fine as {src.resolution_m} m")
    return warp_values(np.asarray(values, np.float32), src, target, pose, fill=np.nan)


def read_transforms(path: str | Path, map_names: Sequence[str]) -> list[Pose2]:
    """The poses of maps 1.. in map 0's frame, from a transform file.

    The file is either ``{"x", "y", "yaw"}`` (two maps: B in A's frame), a
    list of such objects (one per map after the first), or a ``run.json`` of
    ``gridmerge simulate``; there, each input is matched by file name to a
    robot's ``map`` (its own frame, at ``map_to_world``) or ``map_world`` (on
    the world grid), and map i's pose in A's frame is
    ``inverse(map_to_world_A) ∘ map_to_world_i``.
    """
    path = Path(path)
    doc = _read_json(path)
    if is_run_document(doc):
        to_world = run_map_to_world(path, map_names)
        return [to_world[0].inverse().compose(w) for w in to_world[1:]]
    items = doc if isinstance(doc, list) else [doc]
    if len(items) != len(map_names) - 1:
        raise MapFormatError(
            f"transform file holds {len(items)} pose(s) for {len(map_names)} maps; "
            f"give one {{x, y, yaw}} per map after the first",
            path=path,
        )
    return [_pose(item, path) for item in items]


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MapFormatError("transform file not found", path=path) from None
    except (OSError, ValueError) as exc:  # ValueError: JSONDecodeError, UnicodeDecodeError, a 5000-digit int
        raise MapFormatError(f"transform file is not valid JSON: {exc}", path=path) from None
    except RecursionError:
        raise MapFormatError("transform file is not valid JSON: nested too deeply", path=path) from None


def is_run_document(doc) -> bool:
    """Whether a parsed transform file is a ``run.json`` of ``gridmerge simulate``."""
    return isinstance(doc, dict) and "robots" in doc


def run_map_to_world(path: str | Path, map_names: Sequence[str]) -> list[Pose2]:
    """Each named map's frame in the world of a ``run.json`` (identity for ``robot_K.world.yaml``)."""
    path = Path(path)
    doc = _read_json(path)
    if not is_run_document(doc):
        raise MapFormatError("not a run.json of gridmerge simulate (no 'robots')", path=path)
    return [_world_pose(doc["robots"], Path(n).name, path) for n in map_names]


def _pose(item, path: Path) -> Pose2:
    if isinstance(item, (list, tuple)) and len(item) == 3:
        item = dict(zip(("x", "y", "yaw"), item, strict=True))
    if not isinstance(item, dict) or set(item) != {"x", "y", "yaw"}:
        got = sorted(item) if isinstance(item, dict) else type(item).__name__
        raise MapFormatError(f'a pose must be {{"x": ..., "y": ..., "yaw": ...}}, got {got}', path=path)
    try:
        if any(isinstance(item[k], bool | str) for k in ("x", "y", "yaw")):
            raise TypeError
        vals = [float(item[k]) for k in ("x", "y", "yaw")]
    except (TypeError, ValueError):
        raise MapFormatError(f"pose values must be numbers, got {item!r}", path=path) from None
    except OverflowError:  # an integer beyond float's range
        raise MapFormatError(f"pose values must be finite, got {item!r}", path=path) from None
    if not all(math.isfinite(v) for v in vals):
        raise MapFormatError(f"pose values must be finite, got {item!r}", path=path)
    return Pose2(*vals)


def _world_pose(robots, name: str, path: Path) -> Pose2:
    if not isinstance(robots, list):
        raise MapFormatError("run.json 'robots' must be a list", path=path)
    for r in robots:
        if not isinstance(r, dict):
            continue
        if r.get("map") == name:
            return _pose(r.get("map_to_world"), path)
        if r.get("map_world") == name:
            return _IDENTITY
    listed = [r.get(k) for r in robots if isinstance(r, dict) for k in ("map", "map_world")]
    raise MapFormatError(
        f"map {name!r} is not one of this run's maps: {', '.join(map(str, listed))}", path=path
    )


class CanvasTooLargeError(MapValueError):
    """The poses put the maps so far apart that their canvas is over the cell limit."""


def place(
    grids: Sequence[OccupancyGrid], poses: Sequence[Pose2], *, max_cells: int = DEFAULT_MAX_CELLS
) -> tuple[GridSpec, list[OccupancyGrid], list[bool]]:
    """The output grid, every map on it, and which maps changed resolution.

    A canvas over ``max_cells`` is refused before anything is allocated: it
    means the poses put the maps far apart, which is almost always a wrong transform.
    """
    canvas = canvas_for(list(grids), list(poses))
    h, w = canvas.shape
    if h * w > max_cells:
        width_m, height_m = canvas.size_m
        raise CanvasTooLargeError(
            f"the merged map would be {w:,} x {h:,} = {h * w:,} cells ({width_m:,.0f} x {height_m:,.0f} m), "
            f"over the limit of {max_cells:,}: do the transforms put the maps that far apart? "
            "(raise it with --max-cells)"
        )
    aligned = [
        g if g.spec == canvas else resample_onto(g, canvas, p) for g, p in zip(grids, poses, strict=True)
    ]
    resampled = [not math.isclose(g.resolution_m, canvas.resolution_m) for g in grids]
    return canvas, aligned, resampled


#: The overlay's colours (RGB) for maps 1, 2, ...; map 0 is drawn in grey beneath them.
OVERLAY_COLOURS = ((230, 60, 50), (40, 120, 230), (40, 170, 70), (230, 160, 20), (150, 70, 200))


def overlay_rgb(
    grids: Sequence[OccupancyGrid], poses: Sequence[Pose2], *, max_cells: int = DEFAULT_MAX_CELLS
) -> np.ndarray:
    """``(H, W, 3)`` uint8 image (row 0 at the top) of the maps placed by ``poses`` in map 0's frame.

    Map 0's free space is light grey and its walls dark grey; each other map's
    walls are drawn over them in its colour, so that a wrong alignment shows as
    walls of two colours side by side, and a right one as walls on walls.
    """
    _, placed, _ = place(grids, poses, max_cells=max_cells)
    img = np.full((*placed[0].shape, 3), 255, np.uint8)
    img[placed[0].free] = (225, 225, 225)
    img[placed[0].occupied] = (90, 90, 90)
    for k, g in enumerate(placed[1:]):
        img[g.occupied] = OVERLAY_COLOURS[k % len(OVERLAY_COLOURS)]
    return img[::-1].copy()


def estimate_poses(
    grids: Sequence[OccupancyGrid],
    *,
    estimator: str = DEFAULT_ESTIMATOR,
    min_confidence: float | None = None,
    names: Sequence[str] | None = None,
) -> tuple[list[Pose2], list[Alignment | None]]:
    """Align maps 1.. into map 0's frame, each against the ``max`` merge of those placed before it.

    Raises :class:`merge.align.AlignmentRefused` (exit code 3) at the first
    alignment below ``min_confidence`` (None: the estimator's threshold).
    """
    if min_confidence is None:
        min_confidence = min_confidence_for(estimator)
    names = list(names) if names is not None else [f"map {i}" for i in range(len(grids))]
    poses: list[Pose2] = [_IDENTITY]
    alignments: list[Alignment | None] = [None]
    for i in range(1, len(grids)):
        if i == 1:
            reference = grids[0]
        else:
            _, placed, _ = place(grids[:i], poses)
            reference = merge_aligned(placed, "max")[0]
        al = estimate(reference, grids[i], estimator)
        check_confidence(al, min_confidence, what=f"{names[i]} onto {' + '.join(names[:i])}")
        poses.append(al.pose)
        alignments.append(al)
    return poses, alignments


@dataclass(frozen=True, eq=False)
class RegionQuality:
    """Each map's region quality on its own grid (P(good), NaN where unjudged), and its overall score.

    Made by :func:`region_qualities`; a caller that has judged the maps already
    (the benchmark scores each map once for every rule) hands it to :func:`merge_maps`.
    """

    regions: list[np.ndarray]
    scores: list[float | None]


def region_qualities(
    grids: Sequence[OccupancyGrid],
    source: str,
    *,
    truth: OccupancyGrid | None = None,
    truth_poses: Sequence[Pose2] | None = None,
    model=None,
) -> RegionQuality:
    """Each map's region quality on its own grid, and its overall score.

    ``source`` is ``"estimated"`` (``quality.score`` with ``model``, default
    the shipped one) or ``"true"`` (``quality.true_region_quality`` against
    ``truth``; ``truth_poses[i]`` is the truth's frame in map i's frame, the
    identity by default). The overall score of a true region map is its mean.
    """
    regions, scores = [], []
    for i, g in enumerate(grids):
        if source == "estimated":
            rep = quality.score(g, model=model)
            regions.append(rep.region)
            scores.append(rep.score)
        elif source == "true":
            if truth is None:
                raise MapValueError("the oracle rule needs the true map (--truth)")
            pose = truth_poses[i] if truth_poses is not None else _IDENTITY
            on_grid = (
                truth if truth.spec == g.spec and pose == _IDENTITY else resample_onto(truth, g.spec, pose)
            )
            region = quality.true_region_quality(g, on_grid)
            regions.append(region)
            finite = np.isfinite(region)
            scores.append(float(region[finite].mean()) if finite.any() else None)
        else:
            raise MapValueError(f"quality source must be 'estimated' or 'true', got {source!r}")
    return RegionQuality(regions, scores)


def merge_maps(
    grids: Sequence[OccupancyGrid],
    method: str | MergeRule = DEFAULT_METHOD,
    *,
    poses: Sequence[Pose2] | None = None,
    estimate_alignment: bool = False,
    estimator: str = DEFAULT_ESTIMATOR,
    min_confidence: float | None = None,
    truth: OccupancyGrid | None = None,
    truth_pose: Pose2 = _IDENTITY,
    params: RuleParams = DEFAULT_PARAMS,
    model=None,
    quality: RegionQuality | None = None,
    names: Sequence[str] | None = None,
    max_cells: int = DEFAULT_MAX_CELLS,
) -> MergeOutput:
    """Merge two or more maps with a registered rule (see :mod:`merge.rules`).

    ``poses`` are maps 1..'s frames in map 0's frame (all identity when None:
    placed by their YAML origins); ``estimate_alignment`` estimates them
    instead, from every pair made consistent (:func:`merge.consistency.place_consistently`):
    a map that cannot be placed is left out with a warning, and fewer than two placed
    maps is :class:`AlignmentRefused`; the output's lists then hold the placed maps
    only. ``truth`` (in map 0's frame at
    ``truth_pose``) is needed by rules that use the true quality (``oracle``),
    unless ``quality`` is given: the maps' region quality from the rule's own
    source (:attr:`merge.rules.MergeRule.quality`), judged already, so that no
    map is judged twice.
    """
    rule = method if isinstance(method, MergeRule) else get_rule(method)
    if len(grids) < 2:
        raise MapValueError(f"merging needs at least two maps, got {len(grids)}")
    for i, g in enumerate(grids):
        if not g.known.any():
            name = names[i] if names is not None else f"map {i}"
            raise MapValueError(f"{name} has no known cell: nothing to merge")
    if rule.quality == "true" and truth is None and quality is None:
        raise MapValueError(f"merge method {method!r} needs the true map (--truth)")
    if quality is not None and len(quality.regions) != len(grids):
        raise MapValueError(f"got region quality for {len(quality.regions)} maps, not {len(grids)}")
    placement, fuse_order = None, list(range(len(grids)))
    if estimate_alignment:
        if min_confidence is None:
            min_confidence = min_confidence_for(estimator)
        placement = place_consistently(grids, estimator=estimator, min_confidence=min_confidence, names=names)
        keep = _placed_or_refuse(placement, min_confidence, names)
        if len(keep) < len(grids):
            grids = [grids[k] for k in keep]
            names = [names[k] for k in keep] if names is not None else None
            if quality is not None:
                quality = RegionQuality([quality.regions[k] for k in keep], [quality.scores[k] for k in keep])
        all_poses = [placement.poses[k] for k in keep]
        alignments = [None] + [placement.best_pair(k).alignment for k in keep[1:]]
        # Fused in the placement's canonical order, so that the bytes do not depend on the order
        # maps 1.. were given in; each map's weights are handed back in the input order.
        rank = {k: r for r, k in enumerate(placement.order)}
        fuse_order = sorted(range(len(keep)), key=lambda i: rank[keep[i]])
    else:
        if poses is not None and len(poses) != len(grids) - 1:
            raise MapValueError(f"got {len(poses)} poses for {len(grids)} maps (one per map after the first)")
        all_poses = [_IDENTITY, *(poses or [_IDENTITY] * (len(grids) - 1))]
        alignments = [None] * len(grids)
    canvas, aligned, resampled = place(grids, all_poses, max_cells=max_cells)
    regions_c: list[np.ndarray | None] = [None] * len(grids)
    scores: list[float | None] = [None] * len(grids)
    if rule.quality is not None:
        if quality is None:
            truth_poses = [p.inverse().compose(truth_pose) for p in all_poses]
            quality = region_qualities(grids, rule.quality, truth=truth, truth_poses=truth_poses, model=model)
        scores = list(quality.scores)
        regions_c = [
            r if g.spec == canvas else warp_field(r, g.spec, canvas, p)
            for r, g, p in zip(quality.regions, grids, all_poses, strict=True)
        ]
    merged, fusion = merge_aligned(
        [aligned[i] for i in fuse_order],
        rule,
        quality=None if rule.quality is None else [regions_c[i] for i in fuse_order],
        params=params,
    )
    fusion = Fusion(fusion.logodds, fusion.weights[np.argsort(fuse_order)])
    return MergeOutput(
        merged,
        rule.id,
        all_poses,
        alignments,
        scores,
        fusion.shares(),
        resampled,
        aligned,
        regions_c,
        fusion,
        placement,
    )


def _placed_or_refuse(placement: Placement, min_confidence: float, names: Sequence[str] | None) -> list[int]:
    """The maps a merge can use; a warning names each one left out, and too few is a refusal.

    With two maps the refusal is the pair's own (its confidence, or why it could not be estimated).
    """
    label = list(names) if names is not None else [f"map {k}" for k in range(len(placement.poses))]
    keep = placement.placed
    if len(placement.poses) == 2 and len(keep) < 2:
        al = placement.pairs[0].alignment
        if "refusal" in al.details:
            raise AlignmentRefused(al.details["refusal"])
        check_confidence(al, min_confidence, what=f"{label[0]} and {label[1]}")
    if len(keep) < 2:
        raise AlignmentRefused(
            f"alignment refused: no map could be placed in {label[0]}'s frame "
            f"(confidence below {min_confidence:g}, or inconsistent pairs); give --transform instead"
        )
    for k in placement.left_out:
        why = placement.how[k].removeprefix("left out: ")
        warnings.warn(f"{label[k]} left out of the merge: {why}", stacklevel=3)
    return keep
