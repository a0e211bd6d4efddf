"""CARMEN laser logs (``.clf``, plain or ``.bz2``) and the Freiburg SLAM benchmark's relation files.

A log holds laser scans with the odometry pose at each scan. ``FLASER`` lines
(``FLASER n r1 … rn x y theta odom_x odom_y odom_theta ipc_timestamp host
logger_timestamp``) cover 180° from -90°, ``n`` beams of π/n each, as
GMapping's CARMEN reader lays them out; ``ROBOTLASER1`` lines carry their own
start angle, field of view and maximum range, and the laser's own pose.
``ODOM`` lines are checked but not needed (every laser line carries its
odometry); other messages (``PARAM``, ``SYNC``, comments) are skipped. A
reading at or beyond the sensor's no-return value becomes ``+inf`` (REP 117).

Relations (``t1 t2 x y z roll pitch yaw``) are the benchmark's true relative
poses between the scans stamped ``t1`` and ``t2`` (Kümmerle et al. 2009).
"""

from __future__ import annotations

import bz2
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mapping.errors import MapFormatError
from mapping.pose_graph import relative

#: FLASER has no maximum range field; in the Freiburg logs a reading of 81.83 m means no return.
FLASER_NO_RETURN_M = 80.0


@dataclass(frozen=True, eq=False)
class LaserLog:
    """A log's scans: ranges ``(S, n)`` in metres (``+inf``: no return), beam angles ``(n,)``,
    times ``(S,)`` in seconds and odometry poses ``(S, 3)``."""

    t_s: np.ndarray
    ranges: np.ndarray
    angles: np.ndarray
    odometry: np.ndarray
    range_max_m: float

    def __len__(self) -> int:
        return len(self.t_s)


def _lines(path: Path) -> Iterator[tuple[int, str]]:
    opener = bz2.open if path.suffix == ".bz2" else open
    try:
        with opener(path, "rt", encoding="ascii", errors="strict") as fh:
            yield from enumerate(fh, start=1)
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise MapFormatError(f"unreadable log ({type(exc).__name__}: {exc})", path=path) from None


def _floats(fields: list[str], lineno: int, path: Path, what: str) -> list[float]:
    try:
        vals = [float(v) for v in fields]
    except ValueError:
        raise MapFormatError(f"line {lineno}: {what} holds a value that is not a number", path=path) from None
    if not all(math.isfinite(v) for v in vals):
        raise MapFormatError(f"line {lineno}: {what} holds a value that is not finite", path=path)
    return vals


def read_carmen(path: str | Path) -> LaserLog:
    """Every laser scan of a CARMEN log, in file order; a malformed line is a :class:`MapFormatError`."""
    path = Path(path)
    if not path.is_file():
        raise MapFormatError("log file not found", path=path)
    times, scans, odom = [], [], []
    angles: np.ndarray | None = None
    range_max = None
    for lineno, line in _lines(path):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        kind = parts[0]
        if kind == "FLASER":
            n = _count(parts, 1, lineno, path)
            if len(parts) != 2 + n + 9:
                raise MapFormatError(
                    f"line {lineno}: FLASER with {n} ranges needs {n + 11} fields, got {len(parts)}",
                    path=path,
                )
            vals = _floats(parts[2 : 2 + n + 6] + parts[2 + n + 6 : 2 + n + 7], lineno, path, "FLASER")
            r = np.array(vals[:n])
            a = -math.pi / 2 + np.arange(n) * (math.pi / n)
            pose, t = vals[n + 3 : n + 6], vals[n + 6]
            r = np.where(r >= FLASER_NO_RETURN_M, np.inf, r)
            rmax = FLASER_NO_RETURN_M
        elif kind == "ROBOTLASER1":
            n = _count(parts, 8, lineno, path)
            m_i = 9 + n
            m = _count(parts, m_i, lineno, path)
            tail = m_i + 1 + m
            if len(parts) != tail + 14:
                raise MapFormatError(
                    f"line {lineno}: ROBOTLASER1 has {len(parts)} fields, expected {tail + 14}", path=path
                )
            head = _floats(parts[2:8], lineno, path, "ROBOTLASER1")
            start, fov, step, rmax = head[0], head[1], head[2], head[3]
            r = np.array(_floats(parts[9 : 9 + n], lineno, path, "ROBOTLASER1 ranges"))
            a = start + np.arange(n) * (step if step > 0 else fov / max(n - 1, 1))
            pose = _floats(parts[tail : tail + 3], lineno, path, "ROBOTLASER1 laser pose")
            t = _floats(parts[tail + 11 : tail + 12], lineno, path, "ROBOTLASER1 timestamp")[0]
            r = np.where(r >= rmax, np.inf, r)
        elif kind == "ODOM":
            if len(parts) != 10:
                raise MapFormatError(f"line {lineno}: ODOM needs 10 fields, got {len(parts)}", path=path)
            _floats(parts[1:7] + parts[7:8], lineno, path, "ODOM")
            continue
        else:
            continue
        if angles is None:
            angles, range_max = a, rmax
        elif len(a) != len(angles) or not np.allclose(a, angles):
            raise MapFormatError(
                f"line {lineno}: the laser's beams change within the log ({len(a)} beams here)", path=path
            )
        times.append(t)
        scans.append(r)
        odom.append(pose)
    if angles is None:
        raise MapFormatError("no FLASER or ROBOTLASER1 line in the log", path=path)
    return LaserLog(np.array(times), np.array(scans), angles, np.array(odom), float(range_max))


def _count(parts: list[str], i: int, lineno: int, path: Path) -> int:
    try:
        n = int(parts[i])
    except (IndexError, ValueError):
        raise MapFormatError(
            f"line {lineno}: {parts[0]} lacks a whole number of readings at field {i}", path=path
        ) from None
    if not 0 < n <= 10_000:
        raise MapFormatError(f"line {lineno}: {parts[0]} has {n} readings; expected 1 to 10,000", path=path)
    return n


@dataclass(frozen=True, eq=False)
class Relations:
    """The benchmark's true relative poses: pose at ``t2`` in the frame of the pose at ``t1`` (``(R, 3)``)."""

    t1: np.ndarray
    t2: np.ndarray
    delta: np.ndarray


def read_relations(path: str | Path) -> Relations:
    """A relations file (``t1 t2 x y z roll pitch yaw`` per line)."""
    path = Path(path)
    if not path.is_file():
        raise MapFormatError("relations file not found", path=path)
    rows = []
    for lineno, line in _lines(path):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if len(parts) != 8:
            raise MapFormatError(f"line {lineno}: a relation needs 8 fields, got {len(parts)}", path=path)
        rows.append(_floats(parts, lineno, path, "the relation"))
    if not rows:
        raise MapFormatError("no relation in the file", path=path)
    a = np.array(rows)
    return Relations(a[:, 0], a[:, 1], a[:, [2, 3, 7]])


def relation_errors(
    t_s: np.ndarray, poses: np.ndarray, relations: Relations
) -> tuple[np.ndarray, np.ndarray]:
    """Translational (m) and rotational (rad) error of each relation: |δ_true⁻¹ ∘ δ_estimated|.

    ``poses[k]`` is the estimated pose at time ``t_s[k]``; every relation's
    times must be among them (to 1 µs), or it is a :class:`MapFormatError`.
    """
    order = np.argsort(t_s)
    ts = t_s[order]

    def index(t: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(ts, t), 0, len(ts) - 1)
        k_lo = np.clip(k - 1, 0, len(ts) - 1)
        k = np.where(np.abs(ts[k_lo] - t) < np.abs(ts[k] - t), k_lo, k)
        bad = np.abs(ts[k] - t) > 1e-6
        if bad.any():
            raise MapFormatError(f"{int(bad.sum())} relation times match no scan, e.g. {float(t[bad][0])!r}")
        return order[k]

    est = relative(poses[index(relations.t1)], poses[index(relations.t2)])
    err = relative(relations.delta, est)
    return np.hypot(err[:, 0], err[:, 1]), np.abs(err[:, 2])
