"""Worlds: the registry, generators from seeds, maps and YAML descriptions, the truth and the starts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapping import ConfigError, OccupancyGrid, write_map
from sim import World, WorldError, ground_truth, make_world, sample_starts, world_from_yaml, world_ids
from tests.conftest import load_real


def test_registry_has_the_four_worlds():
    assert {"office-v0", "warehouse-v0", "cave-v0", "maze-v0"} <= set(world_ids())


def test_unknown_id_lists_the_valid_ones():
    with pytest.raises(WorldError) as exc:
        make_world("ofice-v0")
    assert "ofice-v0" in str(exc.value) and all(w in str(exc.value) for w in world_ids())
    assert exc.value.exit_code == 2


@pytest.mark.parametrize("wid", world_ids())
def test_generators_are_seeded(wid):
    a, b, c = make_world(wid, 3), make_world(wid, 3), make_world(wid, 4)
    assert np.array_equal(a.segments, b.segments) and len(a.polygons) == len(b.polygons)
    assert not (a.segments.shape == c.segments.shape and np.allclose(a.segments, c.segments))


@pytest.mark.parametrize("wid", world_ids())
def test_truth_is_closed_and_has_three_classes(wid):
    world = make_world(wid, 0)
    t = ground_truth(world, 0.1)
    assert t.occupied.any() and t.free.any() and (~t.known).any()
    # The interior never touches the grid's border: the outer walls hold.
    free = t.free
    assert not (free[0].any() or free[-1].any() or free[:, 0].any() or free[:, -1].any())
    assert not (t.occupied & t.free).any()


def test_truth_free_is_what_the_starts_reach(tmp_path):
    # Two closed rooms of equal size; a robot in the left one reaches only the left one.
    path = tmp_path / "rooms.yaml"
    path.write_text("segments: [[0,0,4,0],[4,0,4,2],[4,2,0,2],[0,2,0,0],[2,0,2,2]]\n")
    world = world_from_yaml(path)
    left = ground_truth(world, 0.05, starts_xy=[(1.0, 1.0)])
    right = ground_truth(world, 0.05, starts_xy=[(3.0, 1.0)])
    both = ground_truth(world, 0.05, starts_xy=[(1.0, 1.0), (3.0, 1.0)])
    assert left.free.sum() > 0 and left.free.sum() == pytest.approx(right.free.sum(), rel=0.05)
    assert not (left.free & right.free).any()
    np.testing.assert_array_equal(both.free, left.free | right.free)
    xy = left.cell_to_world(np.argwhere(left.free) + 0.5)
    assert xy[:, 0].max() < 2.0
    assert right.cell_to_world(np.argwhere(right.free) + 0.5)[:, 0].min() > 2.0
    # Without starts the truth is the world's interior: here the larger of the two rooms, one room.
    default = ground_truth(world, 0.05).free
    assert np.array_equal(default, left.free) or np.array_equal(default, right.free)


def test_yaml_unknown_key_suggests_the_nearest(tmp_path):
    path = tmp_path / "w.yaml"
    path.write_text("segmnts: [[0, 0, 1, 0]]\n")
    with pytest.raises(WorldError, match="did you mean 'segments'"):
        world_from_yaml(path)
    path.write_text("boxes: [{centre: [1, 1], size: [1, 1]}]\n")
    with pytest.raises(WorldError, match="did you mean 'center'"):
        world_from_yaml(path)


def test_yaml_world_builds_segments_boxes_polygons(tmp_path):
    path = tmp_path / "w.yaml"
    path.write_text(
        "name: demo\nsegments: [[0,0,6,0],[6,0,6,4],[6,4,0,4],[0,4,0,0]]\n"
        "boxes: [{center: [2, 2], size: [0.8, 0.4], yaw: 0.5}]\npolygons: [[[4,1],[5,1.5],[4.5,2.5]]]\n"
    )
    w = make_world(path)
    assert w.id == "demo" and len(w.segments) == 4 and len(w.polygons) == 2
    t = ground_truth(w, 0.05)
    r, c = np.floor(t.world_to_cell(np.array([2.0, 2.0]))).astype(int)
    assert t.occupied[r, c]


def test_world_from_real_map(real_maps_dir):
    grid = load_real(real_maps_dir / "turtlebot3_world" / "turtlebot3_world.yaml")
    from sim import world_from_grid

    w = world_from_grid(grid, "tb3")
    t = ground_truth(w, 0.05)
    # The world's interior is about the map's free area.
    assert 0.7 < t.free.sum() / grid.free.sum() < 1.1


def test_world_image_without_walls_is_an_error(tmp_path):
    g = OccupancyGrid.from_trinary(np.zeros((40, 40)), 0.05)
    write_map(g, tmp_path / "empty.yaml")
    with pytest.raises(WorldError, match="no walls"):
        make_world(tmp_path / "empty.yaml")
    with pytest.raises(WorldError, match="no walls"):
        make_world(tmp_path / "empty.pgm")


def test_starts_are_apart_and_clear():
    w = make_world("office-v0", 0)
    starts = sample_starts(w, 4, np.random.default_rng(1), robot_radius_m=0.15)
    assert len({(p.x, p.y) for p in starts}) == 4
    assert min(math.dist(a[:2], b[:2]) for i, a in enumerate(starts) for b in starts[i + 1 :]) >= 1.5


def test_too_many_robots_is_an_error():
    with pytest.raises(ConfigError, match="can hold only"):
        sample_starts(make_world("maze-v0", 0), 500, np.random.default_rng(0), robot_radius_m=0.15)


def test_world_needs_walls():
    with pytest.raises(WorldError):
        World("none", None, np.zeros((0, 4)), np.zeros(0))


def test_yaml_world_that_encloses_nothing_names_its_file(tmp_path):
    path = tmp_path / "open.yaml"
    path.write_text("segments: [[0, 0, 4, 0], [4, 0, 4, 3]]\n")
    with pytest.raises(WorldError) as exc:
        world_from_yaml(path)
    assert str(path) in str(exc.value) and "enclose no free space" in str(exc.value)
    assert exc.value.exit_code == 2
