"""Rigid warps, resampling and union canvases."""

import math

import numpy as np
import pytest

from mapping import (
    GridSpec,
    OccupancyGrid,
    Pose2,
    crop_unknown,
    downsample,
    resample,
    resample_onto,
    union_canvas,
)


def _blocky(rng, shape=(40, 50)):
    data = np.full(shape, -1)
    data[5:30, 5:40] = 0
    data[5, 5:40] = data[29, 5:40] = 100
    data[rng.integers(6, 29, 20), rng.integers(6, 39, 20)] = 100
    return OccupancyGrid.from_trinary(data, 0.05, Pose2(-1.0, 0.5, 0.0))


def test_warp_round_trip_by_quarter_turns_is_exact():
    g = _blocky(np.random.default_rng(0))
    pose = Pose2(0.3, -0.2, math.pi / 2)
    canvas = union_canvas([g.spec], [pose])
    moved = resample_onto(g, canvas, pose)
    back = resample_onto(moved, g.spec, pose.inverse())
    assert np.array_equal(back.trinary(), g.trinary())


def test_warp_preserves_world_positions():
    g = _blocky(np.random.default_rng(1))
    pose = Pose2(2.0, 1.0, 0.4)
    canvas = union_canvas([g.spec], [pose])
    moved = resample_onto(g, canvas, pose)
    # The centre of every occupied cell of the warp maps back onto an occupied source cell (mostly).
    rc = np.argwhere(moved.occupied) + 0.5
    xy = canvas.cell_to_world(rc)
    src_xy = (pose.inverse().matrix() @ np.c_[xy, np.ones(len(xy))].T)[:2].T
    src_rc = np.floor(g.world_to_cell(src_xy)).astype(int)
    assert g.occupied[src_rc[:, 0], src_rc[:, 1]].all()


def test_resample_identity_and_grid_change():
    g = _blocky(np.random.default_rng(2))
    assert resample_onto(g, g.spec) == g
    fine = resample(g, 0.025)
    assert fine.shape == (80, 100)
    assert fine.occupied.sum() == 4 * g.occupied.sum()
    assert np.array_equal(downsample(fine, 0.05).trinary(), g.trinary())


def test_downsample_keeps_one_cell_walls():
    data = np.zeros((8, 8))
    data[:, 3] = 100
    coarse = downsample(OccupancyGrid.from_trinary(data, 0.05), 0.2)
    assert coarse.shape == (2, 2)
    assert coarse.occupied[:, 0].all()


def test_union_canvas_covers_all_corners():
    a = GridSpec((10, 20), 0.1, Pose2(0.0, 0.0, 0.0))
    b = GridSpec((10, 10), 0.05, Pose2(0.0, 0.0, 0.0))
    c = union_canvas([a, b], [Pose2(0, 0, 0), Pose2(5.0, -1.0, 0.0)])
    assert c.resolution_m == 0.05
    assert c.origin == Pose2(0.0, -1.0, 0.0)
    assert c.size_m == pytest.approx((5.5, 2.0))


def test_crop_keeps_world_positions():
    g = _blocky(np.random.default_rng(3))
    c = crop_unknown(g, margin_cells=2)
    assert c.shape == (29, 39)
    rc = np.argwhere(c.occupied) + 0.5
    src = np.floor(g.world_to_cell(c.cell_to_world(rc))).astype(int)
    assert g.occupied[src[:, 0], src[:, 1]].all() and c.occupied.sum() == g.occupied.sum()
