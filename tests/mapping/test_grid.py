"""OccupancyGrid: immutability, ROS thresholds, world<->cell conversion."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mapping import GridSpec, MapValueError, OccupancyGrid, Pose2


def test_grid_is_immutable():
    g = OccupancyGrid.from_trinary(np.zeros((3, 4)), 0.05)
    with pytest.raises(ValueError):
        g.logodds[0, 0] = 1.0


def test_source_array_is_copied():
    src = np.zeros((2, 2), np.float32)
    g = OccupancyGrid(src, 0.1)
    src[0, 0] = 3.0
    assert g.logodds[0, 0] == 0.0


def test_ros_thresholds_and_unknown():
    prob = np.array([[0.0, 0.19, 0.2, 0.5, 0.65, 0.66, 1.0]])
    g = OccupancyGrid.from_prob(prob, 0.05)
    assert g.free.tolist() == [[True, True, False, False, False, False, False]]
    assert g.occupied.tolist() == [[False, False, False, False, False, True, True]]
    assert g.prob[0, 3] == pytest.approx(0.5)
    assert g.trinary().tolist() == [[0, 0, -1, -1, -1, 100, 100]]


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_cells_rejected(bad):
    lo = np.zeros((3, 3), np.float32)
    lo[1, 2] = bad
    with pytest.raises(MapValueError, match="row=1, col=2"):
        OccupancyGrid(lo, 0.05)


@pytest.mark.parametrize("res", [0.0, -0.05, math.nan])
def test_bad_resolution_rejected(res):
    with pytest.raises(MapValueError, match="resolution_m"):
        OccupancyGrid(np.zeros((2, 2)), res)


@given(
    st.floats(-50, 50),
    st.floats(-50, 50),
    st.floats(-math.pi, math.pi),
    st.floats(0.01, 1.0),
    st.floats(-100, 100),
    st.floats(-100, 100),
)
def test_world_cell_roundtrip(ox, oy, yaw, res, x, y):
    spec = GridSpec((10, 10), res, Pose2(ox, oy, yaw))
    rc = spec.world_to_cell(np.array([x, y]))
    assert np.allclose(spec.cell_to_world(rc), [x, y], atol=1e-6)


def test_row_zero_is_at_the_origin_and_rows_grow_with_y():
    spec = GridSpec((4, 4), 1.0, Pose2(10.0, 20.0, 0.0))
    assert np.floor(spec.world_to_cell(np.array([10.5, 20.5]))).tolist() == [0, 0]
    assert np.floor(spec.world_to_cell(np.array([10.5, 23.5]))).tolist() == [3, 0]


def test_pose_compose_inverse():
    a, b = Pose2(1.0, 2.0, 0.7), Pose2(-3.0, 0.5, -2.0)
    ident = a.compose(b).compose(b.inverse()).compose(a.inverse())
    assert np.allclose(ident, [0, 0, 0], atol=1e-12)
    assert np.allclose(a.compose(b).matrix(), a.matrix() @ b.matrix())
