"""Controlled noise: what corrupts a robot's scans and its pose estimate, set by one scalar level.

A :class:`NoiseProfile` holds every component; :meth:`NoiseProfile.from_level`
sets all of them from ``level`` in [0, 1] by linear interpolation between the
presets in :data:`PRESETS` (the table in ``docs/sim.md``). Level 0 is a perfect
sensor and perfect odometry, so the map differs from the truth only by
rasterisation.

The estimated pose follows the odometry motion model of *Probabilistic
Robotics* (Table 5.6): each odometry step of true motion ``(rot1, trans, rot2)``
is corrupted with variances ``a1 rot^2 + a2 trans^2`` (rotations) and
``a3 trans^2 + a4 (rot1^2 + rot2^2)`` (translation), one step every
:data:`ODOM_PERIOD_S` whatever the laser rate, so a level means the same drift
at every rate. A slow systematic heading bias (rad per metre driven, its sign
drawn per robot) bends long walls, and pose jumps (a Poisson process) shift and
turn the estimate at once, the way a failed loop closure leaves a broken map.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from functools import cached_property

import numpy as np

from mapping import ConfigError, Pose2, wrap_angle

#: Odometry is corrupted in steps of this many seconds (10 Hz).
ODOM_PERIOD_S = 0.1

#: The components that corrupt the scans.
SCAN_COMPONENTS = (
    "range_sigma_m",
    "range_sigma_rel",
    "angle_sigma_rad",
    "dropout_prob",
    "dark_fraction",
    "spurious_prob",
)
#: The components that corrupt the pose estimate.
POSE_COMPONENTS = (
    "odom_alpha1",
    "odom_alpha2",
    "odom_alpha3",
    "odom_alpha4",
    "heading_bias_rad_per_m",
    "jump_rate_hz",
    "jump_sigma_m",
    "jump_sigma_rad",
)
_COMPONENTS = SCAN_COMPONENTS + POSE_COMPONENTS

#: Presets: component -> values at levels 0, 0.25, 0.5, 0.75 and 1 (interpolated linearly between).
PRESET_LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)
PRESETS: dict[str, tuple[float, float, float, float, float]] = {
    "range_sigma_m": (0.0, 0.01, 0.02, 0.04, 0.06),
    "range_sigma_rel": (0.0, 0.002, 0.005, 0.01, 0.02),
    "angle_sigma_rad": (0.0, 0.002, 0.004, 0.007, 0.01),
    "dropout_prob": (0.0, 0.005, 0.01, 0.02, 0.03),
    "dark_fraction": (0.0, 0.02, 0.05, 0.08, 0.12),
    "spurious_prob": (0.0, 0.002, 0.005, 0.01, 0.02),
    "odom_alpha1": (0.0, 0.002, 0.008, 0.016, 0.03),
    "odom_alpha2": (0.0, 0.0005, 0.0015, 0.003, 0.005),
    "odom_alpha3": (0.0, 0.002, 0.008, 0.016, 0.03),
    "odom_alpha4": (0.0, 0.0005, 0.0015, 0.003, 0.005),
    "heading_bias_rad_per_m": (0.0, 0.001, 0.003, 0.006, 0.01),
    "jump_rate_hz": (0.0, 0.0, 0.015, 0.03, 0.05),
    "jump_sigma_m": (0.0, 0.0, 0.2, 0.3, 0.4),
    "jump_sigma_rad": (0.0, 0.0, 0.07, 0.12, 0.2),
}


@dataclass(frozen=True)
class NoiseProfile:
    """Every noise component of one robot (SI units; probabilities per beam, rates per second).

    >>> NoiseProfile.from_level(0.0).is_zero
    True
    >>> NoiseProfile.from_level(1.0).dropout_prob
    0.03
    """

    range_sigma_m: float = 0.0  #: constant part of the range noise sigma
    range_sigma_rel: float = 0.0  #: proportional part (sigma per metre of range)
    angle_sigma_rad: float = 0.0  #: beam direction noise
    dropout_prob: float = 0.0  #: a beam returns max range (no return)
    dark_fraction: float = 0.0  #: share of wall surface (0.5 m patches) that swallows beams: holes
    spurious_prob: float = 0.0  #: a beam returns a short range, uniform before the true one
    odom_alpha1: float = 0.0  #: rotation variance per rotation^2
    odom_alpha2: float = 0.0  #: rotation variance per translation^2 (rad^2 / m^2)
    odom_alpha3: float = 0.0  #: translation variance per translation^2
    odom_alpha4: float = 0.0  #: translation variance per rotation^2 (m^2 / rad^2)
    heading_bias_rad_per_m: float = 0.0  #: systematic heading drift, sign drawn per robot
    jump_rate_hz: float = 0.0  #: pose jumps per second
    jump_sigma_m: float = 0.0  #: jump translation sigma, per axis
    jump_sigma_rad: float = 0.0  #: jump rotation sigma
    level: float | None = None  #: the level this came from, if any

    def __post_init__(self) -> None:
        for name in _COMPONENTS:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"noise {name} must be a finite number >= 0, got {name}={v!r}")
        for name in ("dropout_prob", "spurious_prob", "dark_fraction"):
            if getattr(self, name) > 1:
                raise ConfigError(f"noise {name} must be <= 1, got {name}={getattr(self, name)!r}")

    @classmethod
    def from_level(cls, level: float) -> NoiseProfile:
        """All components from one scalar in [0, 1] (see :data:`PRESETS`)."""
        lv = check_level(level)
        vals = {k: float(np.interp(lv, PRESET_LEVELS, v)) for k, v in PRESETS.items()}
        return cls(**vals, level=lv)

    def as_dict(self) -> dict:
        return asdict(self)

    def with_perfect_localisation(self) -> NoiseProfile:
        """The same scan noise with exact poses: no odometry drift, no pose jumps (``level`` kept).

        What a robot whose SLAM never drifts would map; ``benchmarks.eval.labels``
        uses it to measure how much of the label's difficulty drift causes.

        >>> p = NoiseProfile.from_level(0.5).with_perfect_localisation()
        >>> p.odom_alpha1, p.jump_rate_hz, p.range_sigma_m, p.level
        (0.0, 0.0, 0.02, 0.5)
        """
        return replace(self, **dict.fromkeys(POSE_COMPONENTS, 0.0))

    @cached_property  # asked at every scan and odometry step; the profile is frozen
    def is_zero(self) -> bool:
        return all(getattr(self, f.name) == 0 for f in fields(self) if f.name != "level")


def check_level(level) -> float:
    """A noise level as a float in [0, 1], or a :class:`mapping.ConfigError` quoting it."""
    try:
        lv = float(level)
    except (TypeError, ValueError):
        raise ConfigError(f"noise level must be a number in [0, 1], got {level!r}") from None
    if not (math.isfinite(lv) and 0.0 <= lv <= 1.0):
        raise ConfigError(f"noise level must lie in [0, 1], got {level!r}")
    return lv


class SurfaceField:
    """Where the walls are dark or glassy: a uniform value per :data:`PATCH_M` patch of the world.

    One field per run, shared by all robots; a robot with ``dark_fraction`` f
    loses (with probability :data:`DARK_DROP_PROB`) beams that end on patches
    whose value is below f, so the same stretches of wall go missing scan after
    scan and leave holes, as glass and black furniture do to real lasers.
    """

    PATCH_M = 0.5

    def __init__(self, bounds: tuple[float, float, float, float], rng: np.random.Generator) -> None:
        x0, y0, x1, y1 = bounds
        self.x0, self.y0 = x0 - 1.0, y0 - 1.0
        w = int(math.ceil((x1 - self.x0 + 1.0) / self.PATCH_M)) + 1
        h = int(math.ceil((y1 - self.y0 + 1.0) / self.PATCH_M)) + 1
        self.values = rng.random((h, w))

    def at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        h, w = self.values.shape
        # np.minimum/np.maximum: the same as np.clip, without its slow Python wrapper (a hot path).
        c = np.minimum(np.maximum(((x - self.x0) / self.PATCH_M).astype(np.int64), 0), w - 1)
        r = np.minimum(np.maximum(((y - self.y0) / self.PATCH_M).astype(np.int64), 0), h - 1)
        r *= w
        r += c
        return self.values.ravel().take(r)  # values[r, c], by flat index: one gather, not two


#: Chance that a beam ending on a dark patch returns nothing (an invalid reading, ``nan``).
DARK_DROP_PROB = 0.85


class ScanNoise:
    """Corrupts true ranges: angle jitter (before casting), range noise, spurious hits, dropouts, dark walls.

    A dropout returns max range (``inf``), which the mapper uses to clear space;
    a beam swallowed by a dark patch returns nothing at all (``nan``), which it skips.
    """

    def __init__(
        self,
        profile: NoiseProfile,
        rng: np.random.Generator,
        laser_range_min: float,
        laser_range_max: float,
        surface: SurfaceField | None = None,
    ) -> None:
        self.p = profile
        self.rng = rng
        self.rmin, self.rmax = laser_range_min, laser_range_max
        self.surface = surface

    def jitter(self, angles: np.ndarray) -> np.ndarray:
        """The directions the beams really take (the scan reports the nominal ones)."""
        if self.p.angle_sigma_rad == 0:
            return angles
        return angles + self.rng.normal(0.0, self.p.angle_sigma_rad, len(angles))

    def corrupt(self, ranges: np.ndarray, pose=None, angles: np.ndarray | None = None) -> np.ndarray:
        """Noisy ranges from true ones; ``pose`` (world) and the beams' real ``angles`` find dark patches."""
        p, rng = self.p, self.rng
        if p.is_zero:
            return ranges
        r = ranges.copy()
        hit = np.isfinite(r)
        n = len(r)
        if p.dark_fraction and self.surface is not None and pose is not None and angles is not None:
            th = angles + pose.yaw
            rh = np.where(hit, r, 0.0)
            dark = self.surface.at(pose.x + rh * np.cos(th), pose.y + rh * np.sin(th)) < p.dark_fraction
            swallowed = hit & dark & (rng.random(n) < DARK_DROP_PROB)
            hit &= ~swallowed
        if p.range_sigma_m or p.range_sigma_rel:
            sig = p.range_sigma_m + p.range_sigma_rel * np.where(hit, r, 0.0)
            r = np.where(hit, r + rng.normal(0.0, 1.0, n) * sig, r)
        if p.spurious_prob:
            spur = rng.random(n) < p.spurious_prob
            upper = np.minimum(np.where(hit, r, self.rmax), self.rmax)
            short = self.rmin + rng.random(n) * np.maximum(upper - self.rmin, 0.0)
            r = np.where(spur, short, r)
        if p.dropout_prob:
            r = np.where(rng.random(n) < p.dropout_prob, np.inf, r)
        r = np.maximum(r, self.rmin)
        if p.dark_fraction and self.surface is not None and pose is not None and angles is not None:
            r[swallowed] = np.nan
        return r


class Odometry:
    """The pose estimate in the robot's own map frame, fed with true motion, corrupted as documented."""

    def __init__(self, profile: NoiseProfile, rng: np.random.Generator, true_start: Pose2) -> None:
        self.p = profile
        self.rng = rng
        self.est = Pose2(0.0, 0.0, 0.0)
        self._last_true = true_start
        self._bias = profile.heading_bias_rad_per_m * (1.0 if rng.random() < 0.5 else -1.0)
        self.jumps = 0

    def peek(self, true_pose: Pose2) -> Pose2:
        """The estimate now: the last one moved by the (uncorrupted) true motion since that update."""
        return self.est.compose(self._last_true.inverse().compose(true_pose))

    def update(self, true_pose: Pose2) -> Pose2:
        """Advance by the true motion since the last update (one odometry step)."""
        p = self.p
        prev = self._last_true
        self._last_true = true_pose
        dx, dy = true_pose.x - prev.x, true_pose.y - prev.y
        trans = math.hypot(dx, dy)
        rot1 = wrap_angle(math.atan2(dy, dx) - prev.yaw) if trans > 1e-3 else 0.0
        # Backing up: treat as reversed translation so rot1 stays small.
        if abs(rot1) > math.pi / 2:
            rot1 = wrap_angle(rot1 + math.pi)
            trans = -trans
        rot2 = wrap_angle(true_pose.yaw - prev.yaw - rot1)
        if not p.is_zero:
            n = self.rng.normal(0.0, 1.0, 3)
            t2 = trans * trans
            rot1 -= n[0] * math.sqrt(p.odom_alpha1 * rot1 * rot1 + p.odom_alpha2 * t2)
            trans -= n[1] * math.sqrt(p.odom_alpha3 * t2 + p.odom_alpha4 * (rot1 * rot1 + rot2 * rot2))
            rot2 -= n[2] * math.sqrt(p.odom_alpha1 * rot2 * rot2 + p.odom_alpha2 * t2)
            rot2 += self._bias * abs(trans)
        e = self.est
        yaw1 = e.yaw + rot1
        self.est = Pose2(e.x + trans * math.cos(yaw1), e.y + trans * math.sin(yaw1), wrap_angle(yaw1 + rot2))
        return self.est

    def maybe_jump(self, dt_s: float) -> bool:
        """A pose jump with probability ``rate * dt``: the estimate shifts and turns at once."""
        p = self.p
        if p.jump_rate_hz <= 0 or self.rng.random() >= p.jump_rate_hz * dt_s:
            return False
        n = self.rng.normal(0.0, 1.0, 3)
        e = self.est
        self.est = Pose2(
            e.x + n[0] * p.jump_sigma_m,
            e.y + n[1] * p.jump_sigma_m,
            wrap_angle(e.yaw + n[2] * p.jump_sigma_rad),
        )
        self.jumps += 1
        return True
