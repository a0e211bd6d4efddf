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
    turn_about_centre,
    turned,
    union_canvas,
    warp_values,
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


def test_turn_about_centre_keeps_the_centre_and_covers_the_map():
    g = _blocky(np.random.default_rng(3))
    canvas, pose = turn_about_centre(g.spec, 0.5)
    centre = g.spec.cell_to_world(np.array([g.shape[0] / 2, g.shape[1] / 2]))
    moved = (pose.matrix() @ np.r_[centre, 1.0])[:2]
    np.testing.assert_allclose(moved, centre, atol=1e-12)
    np.testing.assert_allclose(canvas.cell_to_world(np.array(canvas.shape) / 2), centre, atol=1e-12)
    assert turned(g, 0.5).occupied.sum() >= 0.9 * g.occupied.sum()  # nothing cut off
    assert canvas.shape == turn_about_centre(g.spec, 0.5 + math.pi)[0].shape


def test_turning_a_quarter_turned_map_gives_the_quarter_turned_view():
    """Turns about the centre commute with np.rot90: the views of rot90 copies agree cell for cell."""
    g = _blocky(np.random.default_rng(4))
    for supersample in (1, 2):
        canvas, pose = turn_about_centre(g.spec, 0.3)
        view = resample_onto(g, canvas, pose, supersample=supersample).trinary()
        for k in (1, 2, 3):
            q = OccupancyGrid(np.rot90(g.logodds, k), g.resolution_m)
            canvas_q, pose_q = turn_about_centre(q.spec, 0.3)
            view_q = resample_onto(q, canvas_q, pose_q, supersample=supersample).trinary()
            assert np.array_equal(view_q, np.rot90(view, k)), (supersample, k)


def test_supersampled_turn_is_class_aware():
    g = _blocky(np.random.default_rng(5))
    canvas, pose = turn_about_centre(g.spec, 0.4)
    one = resample_onto(g, canvas, pose)
    four = resample_onto(g, canvas, pose, supersample=2)
    # Occupied wins if any of the four samples hits a wall: walls only grow, and none turns free.
    assert four.occupied[one.occupied].mean() > 0.95 and four.occupied.sum() > one.occupied.sum()
    assert (four.free & one.occupied).mean() < 0.01
    # With no turn and one cell per cell the supersampled warp changes nothing.
    np.testing.assert_array_equal(resample_onto(g, g.spec, supersample=3).trinary(), g.trinary())
    with pytest.raises(ValueError, match="supersample"):
        resample_onto(g, canvas, pose, interpolation="linear", supersample=2)


@pytest.mark.parametrize("supersample", [2, 3, 15])
def test_supersampled_classes_count_every_sample(supersample):
    """One weighted sum per cell gives what counting each sample's class does (the rule of downsample)."""
    from mapping.geometry import supersampled_classes

    g = _blocky(np.random.default_rng(7))
    canvas, pose = turn_about_centre(g.spec, 0.6, resolution_m=g.resolution_m * 1.5)
    classes = g.free.astype(np.uint8) + 2 * g.occupied.astype(np.uint8)
    occupied, free = np.zeros(canvas.shape, int), np.zeros(canvas.shape, int)
    (ox, oy, yaw), res = canvas.origin, canvas.resolution_m
    for i in range(supersample):
        for j in range(supersample):
            du, dv = ((j + 0.5) / supersample - 0.5) * res, ((i + 0.5) / supersample - 0.5) * res
            x, y = ox + math.cos(yaw) * du - math.sin(yaw) * dv, oy + math.sin(yaw) * du + math.cos(yaw) * dv
            sample = warp_values(classes, g.spec, GridSpec(canvas.shape, res, Pose2(x, y, yaw)), pose)
            occupied += sample == 2
            free += sample == 1
    want = np.where(occupied > 0, 2, np.where(2 * free >= supersample**2, 1, 0))
    np.testing.assert_array_equal(supersampled_classes(g, canvas, pose, supersample), want)
    with pytest.raises(ValueError, match="supersample must be <= 15"):
        supersampled_classes(g, canvas, pose, 16)


def test_warp_values_carries_fields_like_the_grid():
    g = _blocky(np.random.default_rng(6))
    canvas, pose = turn_about_centre(g.spec, 0.7)
    moved = resample_onto(g, canvas, pose)
    field = warp_values(g.occupied.astype(np.float32), g.spec, canvas, pose)
    np.testing.assert_array_equal(field > 0.5, moved.occupied)
    with pytest.raises(ValueError, match="do not match"):
        warp_values(np.zeros((3, 3), np.float32), g.spec, canvas, pose)
