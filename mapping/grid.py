"""The occupancy grid value type and the project's only world<->cell conversion.

An :class:`OccupancyGrid` is immutable: float32 log-odds (0 = unknown) on a
regular grid with the ROS ``nav_msgs/OccupancyGrid`` layout (row 0 at the
origin, rows grow with +y), plus the resolution and the world pose of the
corner of cell (0, 0). Everything else (probabilities, class masks) is derived.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from mapping.errors import MapValueError

#: ROS map_server defaults: p > OCCUPIED_THRESH is occupied, p < FREE_THRESH is free.
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
#: Log-odds saturation. Trinary maps are stored at +-LOGODDS_LIMIT (p ~ 0.9933).
LOGODDS_LIMIT = 5.0
#: Default cap on the number of cells a map may have (overridable everywhere).
DEFAULT_MAX_CELLS = 100_000_000


class Pose2(NamedTuple):
    """A planar pose: metres and radians, yaw counter-clockwise from +x."""

    x: float
    y: float
    yaw: float

    def compose(self, other: Pose2) -> Pose2:
        """``self ∘ other``: ``other`` expressed in ``self``'s parent frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_angle(self.yaw + other.yaw),
        )

    def inverse(self) -> Pose2:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2(-c * self.x - s * self.y, s * self.x - c * self.y, wrap_angle(-self.yaw))

    def matrix(self) -> np.ndarray:
        """The 3x3 homogeneous transform (float64)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi).

    >>> round(wrap_angle(3 * math.pi / 2), 6)
    -1.570796
    """
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


def logit(prob: np.ndarray) -> np.ndarray:
    """Log-odds of a probability, saturated at +-LOGODDS_LIMIT."""
    p = np.clip(np.asarray(prob, dtype=np.float64), 1e-9, 1 - 1e-9)
    return np.clip(np.log(p / (1 - p)), -LOGODDS_LIMIT, LOGODDS_LIMIT).astype(np.float32)


@dataclass(frozen=True)
class GridSpec:
    """The geometry of a grid without its contents: shape, resolution, origin."""

    shape: tuple[int, int]
    resolution_m: float
    origin: Pose2 = Pose2(0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise MapValueError(f"resolution_m must be > 0, got resolution_m={self.resolution_m!r}")
        h, w = self.shape
        if h < 1 or w < 1:
            raise MapValueError(f"grid shape must be at least 1x1, got shape={self.shape!r}")
        object.__setattr__(self, "shape", (int(h), int(w)))
        object.__setattr__(self, "origin", Pose2(*map(float, self.origin)))
        if not all(math.isfinite(v) for v in self.origin):
            raise MapValueError(f"origin must be finite, got origin={tuple(self.origin)!r}")

    def world_to_cell(self, xy_m: np.ndarray) -> np.ndarray:
        """Continuous (row, col) cell coordinates of world points ``(..., 2)``.

        Cell (r, c) covers ``[c, c+1) x [r, r+1)`` in these coordinates, so
        ``np.floor`` gives the integer index.

        >>> spec = GridSpec((10, 20), 0.5, Pose2(-1.0, 2.0, 0.0))
        >>> spec.world_to_cell(np.array([0.25, 2.75])).tolist()
        [1.5, 2.5]
        """
        return np.stack(self.world_to_rows_cols(xy_m), axis=-1)

    def world_to_rows_cols(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`world_to_cell` as separate row and column arrays, for hot loops that need them so."""
        xy = np.asarray(xy_m, dtype=np.float64)
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = xy[..., 0] - ox, xy[..., 1] - oy
        col = (c * dx + s * dy) / self.resolution_m
        row = (-s * dx + c * dy) / self.resolution_m
        return row, col

    def cell_to_world(self, rc: np.ndarray) -> np.ndarray:
        """World ``(x, y)`` of continuous cell coordinates ``(..., 2)`` as (row, col).

        Pass ``index + 0.5`` for cell centres.

        >>> spec = GridSpec((10, 20), 0.5, Pose2(-1.0, 2.0, 0.0))
        >>> spec.cell_to_world(np.array([1.5, 2.5])).tolist()
        [0.25, 2.75]
        """
        rc = np.asarray(rc, dtype=np.float64)
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        u, v = rc[..., 1] * self.resolution_m, rc[..., 0] * self.resolution_m
        return np.stack([ox + c * u - s * v, oy + s * u + c * v], axis=-1)

    def cell_affine(self) -> np.ndarray:
        """2x3 affine taking homogeneous (col, row) cell coordinates to world (x, y)."""
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        r = self.resolution_m
        return np.array([[c * r, -s * r, ox], [s * r, c * r, oy]])

    @property
    def size_m(self) -> tuple[float, float]:
        """Extent as (width_m, height_m)."""
        return self.shape[1] * self.resolution_m, self.shape[0] * self.resolution_m


def known_cells(logodds: np.ndarray) -> np.ndarray:
    """The known mask of raw log-odds (:attr:`OccupancyGrid.known`), for live arrays not worth a grid."""
    return (logodds > _LOGIT_OCC) | (logodds < _LOGIT_FREE)


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """An immutable log-odds occupancy grid.

    Contract: ``logodds`` is a read-only float32 ``(H, W)`` array of finite
    values, 0 meaning unknown; ``origin`` is the world pose of the corner of
    cell (0, 0) as in ROS YAML; row 0 is the bottom row (ROS convention).

    >>> g = OccupancyGrid.from_trinary(np.array([[-1, 0], [100, 0]]), 0.05)
    >>> g.occupied.tolist(), g.free.tolist()
    ([[False, False], [True, False]], [[False, True], [False, True]])
    """

    logodds: np.ndarray
    resolution_m: float
    origin: Pose2 = field(default=Pose2(0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        lo = np.asarray(self.logodds)
        if lo.ndim != 2:
            raise MapValueError(f"logodds must be 2-D, got shape {lo.shape}")
        lo = np.array(lo, dtype=np.float32, copy=True)
        if not np.isfinite(lo).all():
            bad = np.argwhere(~np.isfinite(lo))[0]
            raise MapValueError(
                f"map has {int((~np.isfinite(lo)).sum())} non-finite cells "
                f"(first at row={bad[0]}, col={bad[1]})"
            )
        lo.setflags(write=False)
        object.__setattr__(self, "logodds", lo)
        spec = GridSpec(lo.shape, float(self.resolution_m), self.origin)
        object.__setattr__(self, "resolution_m", spec.resolution_m)
        object.__setattr__(self, "origin", spec.origin)

    # -- constructors -----------------------------------------------------------------
    @classmethod
    def from_prob(cls, prob: np.ndarray, resolution_m: float, origin=Pose2(0.0, 0.0, 0.0)):
        """From occupancy probabilities in [0, 1]; exactly 0.5 is unknown."""
        p = np.asarray(prob, dtype=np.float64)
        if p.size and not np.isfinite(p).all():
            raise MapValueError(f"probabilities contain {int((~np.isfinite(p)).sum())} NaN/inf")
        if p.size and (p.min() < 0 or p.max() > 1):
            raise MapValueError(f"probabilities must lie in [0, 1], got [{p.min()}, {p.max()}]")
        return cls(logit(p), resolution_m, Pose2(*origin))

    @classmethod
    def from_trinary(cls, data: np.ndarray, resolution_m: float, origin=Pose2(0.0, 0.0, 0.0)):
        """From ROS ``OccupancyGrid.data`` values: -1 unknown, 0 free, 100 occupied.

        Values 1..99 are read as probabilities (value / 100), as ROS does.
        """
        d = np.asarray(data)
        if d.size and (d.min() < -1 or d.max() > 100):
            raise MapValueError(f"trinary values must lie in [-1, 100], got [{d.min()}, {d.max()}]")
        prob = np.where(d < 0, 0.5, d / 100.0)
        return cls.from_prob(prob, resolution_m, origin)

    @classmethod
    def unknown(cls, spec: GridSpec) -> OccupancyGrid:
        return cls(np.zeros(spec.shape, np.float32), spec.resolution_m, spec.origin)

    def with_logodds(self, logodds: np.ndarray) -> OccupancyGrid:
        """The same geometry with other contents."""
        return OccupancyGrid(logodds, self.resolution_m, self.origin)

    # -- geometry ---------------------------------------------------------------------
    @property
    def spec(self) -> GridSpec:
        return GridSpec(self.logodds.shape, self.resolution_m, self.origin)

    @property
    def shape(self) -> tuple[int, int]:
        return self.logodds.shape  # type: ignore[return-value]

    def world_to_cell(self, xy_m: np.ndarray) -> np.ndarray:
        """See :meth:`GridSpec.world_to_cell`."""
        return self.spec.world_to_cell(xy_m)

    def cell_to_world(self, rc: np.ndarray) -> np.ndarray:
        """See :meth:`GridSpec.cell_to_world`."""
        return self.spec.cell_to_world(rc)

    # -- derived views ----------------------------------------------------------------
    @property
    def prob(self) -> np.ndarray:
        """Occupancy probability: 0 free, 1 occupied, 0.5 unknown (the CNN input)."""
        x = self.logodds.astype(np.float64)  # 1 / (1 + exp(-l)) in place: the same values, fewer copies
        np.negative(x, out=x)
        np.exp(x, out=x)
        x += 1.0
        np.divide(1.0, x, out=x)
        return x.astype(np.float32)

    @property
    def occupied(self) -> np.ndarray:
        return self.logodds > _LOGIT_OCC

    @property
    def free(self) -> np.ndarray:
        return self.logodds < _LOGIT_FREE

    @property
    def known(self) -> np.ndarray:
        """Cells ROS would publish as 0 or 100 (between the thresholds is unknown)."""
        return known_cells(self.logodds)

    def trinary(self) -> np.ndarray:
        """ROS ``data`` values in {-1, 0, 100} as int8."""
        out = np.full(self.shape, -1, np.int8)
        out[self.free] = 0
        out[self.occupied] = 100
        return out

    def fractions(self) -> dict[str, float]:
        """Known, occupied and free shares of all cells."""
        n = float(self.logodds.size)
        return {
            "known": float(self.known.sum()) / n,
            "occupied": float(self.occupied.sum()) / n,
            "free": float(self.free.sum()) / n,
        }

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, OccupancyGrid):
            return NotImplemented
        return self.spec == other.spec and np.array_equal(self.logodds, other.logodds)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        h, w = self.shape
        return f"OccupancyGrid({h}x{w}, resolution_m={self.resolution_m}, origin={tuple(self.origin)})"


_LOGIT_OCC = float(np.log(OCCUPIED_THRESH / (1 - OCCUPIED_THRESH)))
_LOGIT_FREE = float(np.log(FREE_THRESH / (1 - FREE_THRESH)))


def check_cell_limit(shape: tuple[int, int], max_cells: int, *, path=None) -> None:
    """Refuse maps larger than ``max_cells`` before anything is allocated."""
    n = int(shape[0]) * int(shape[1])
    if n > max_cells:
        raise MapValueError(
            f"map is {shape[1]}x{shape[0]} = {n:,} cells, over the limit of {max_cells:,} "
            "(raise it with --max-cells)",
            path=path,
        )
