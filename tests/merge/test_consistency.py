"""N maps made consistent: every pair estimated, cycles checked, poses optimised jointly."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from mapping import OccupancyGrid, Pose2, read_map, wrap_angle
from merge import AlignmentRefused, merge_maps
from merge.align import ESTIMATORS, Alignment
from merge.consistency import place_consistently
from tests.conftest import moved, room


def _close(p: Pose2, q: Pose2, tol_m: float = 0.06, tol_rad: float = 0.02) -> bool:
    return math.hypot(p.x - q.x, p.y - q.y) < tol_m and abs(wrap_angle(p.yaw - q.yaw)) < tol_rad


def _elsewhere() -> OccupancyGrid:
    """A map of another building: a corridor with side rooms, nothing like ``room``."""
    d = np.zeros((50, 120), int)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    d[22, :] = d[28, :] = 100
    d[22, 10:14] = d[28, 60:64] = d[22, 90:94] = 0
    for c in (30, 55, 80, 105):
        d[:22, c] = d[28:, c] = 100
    return OccupancyGrid.from_trinary(d, 0.05)


@pytest.fixture(scope="module")
def team():
    """A map, two moved copies of it (their frames' true poses in its frame) and a map of elsewhere."""
    g = room((70, 90))
    p1, p2 = Pose2(0.4, -0.3, 0.5), Pose2(-0.2, 0.25, -0.3)
    return [g, moved(g, p1), moved(g, p2), _elsewhere()], [Pose2(0, 0, 0), p1.inverse(), p2.inverse()]


def test_the_copies_are_placed_and_a_map_of_elsewhere_is_left_out(team):
    grids, truth = team
    names = ["a", "b", "c", "elsewhere"]
    # The merge uses the three, names the fourth in a warning, and permuting maps 1.. changes no byte.
    with pytest.warns(UserWarning, match="elsewhere left out of the merge"):
        out = merge_maps(grids, "max", estimate_alignment=True, names=names)
    pl = out.placement
    assert all(_close(p, t) for p, t in zip(pl.poses[:3], truth, strict=False))
    assert pl.poses[3] is None and pl.left_out == [3] and pl.how[3].startswith("left out")
    assert pl.how[0] == "reference frame" and pl.how[1] == "placed with 2 pair(s): a, c"
    assert sorted(p.status for p in pl.pairs) == ["refused"] * 3 + ["used"] * 3
    assert len(out.poses) == 3 and out.poses == pl.poses[:3]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = merge_maps([grids[0], grids[3], grids[2], grids[1]], "max", estimate_alignment=True)
    assert np.array_equal(again.grid.logodds, out.grid.logodds) and again.grid.origin == out.grid.origin
    assert again.shares == [out.shares[0], out.shares[2], out.shares[1]]  # each map's own, in its place
    # naive averages in floating point, so its bytes hold only because the fusion's order is fixed.
    a, b = (
        merge_maps(g, "naive", poses=None, estimate_alignment=True)
        for g in (grids[:3], [grids[0], grids[2], grids[1]])
    )
    assert np.array_equal(a.grid.logodds, b.grid.logodds)


def test_a_pair_that_breaks_a_cycle_is_dropped(team, monkeypatch):
    grids, truth = team
    g0, g1, g2 = grids[:3]
    where = {id(g0): truth[0], id(g1): truth[1], id(g2): truth[2]}

    def lying(a, b):
        """The true relative pose, except between the two copies: 0.5 m off, and less sure of it."""
        pose = where[id(a)].inverse().compose(where[id(b)])
        if {id(a), id(b)} == {id(g1), id(g2)}:
            return Alignment(pose.compose(Pose2(0.5, 0.0, 0.0)), 0.9, "lying-v0")
        return Alignment(pose, 0.95, "lying-v0")

    monkeypatch.setitem(ESTIMATORS, "lying-v0", lying)
    pl = place_consistently([g0, g1, g2], estimator="lying-v0")
    assert [p.status for p in pl.pairs].count("broke a cycle") == 1
    [broke] = [p for p in pl.pairs if p.status == "broke a cycle"]
    assert {broke.i, broke.j} == {1, 2}
    assert all(_close(p, t, 1e-6, 1e-6) for p, t in zip(pl.poses, truth, strict=True))
    # Without the cycle check the lie is optimised in with the rest and moves the copies.
    loose = place_consistently([g0, g1, g2], estimator="lying-v0", cycle_tol_m=10.0)
    assert not all(_close(p, t, 0.01, 1.0) for p, t in zip(loose.poses, truth, strict=True))


def test_two_maps_that_do_not_match_are_refused_as_before(team):
    grids, _ = team
    with pytest.raises(AlignmentRefused, match="alignment of a and elsewhere refused: confidence"):
        merge_maps([grids[0], grids[3]], "max", estimate_alignment=True, names=["a", "elsewhere"])


def test_the_lfz_trio_is_cycle_consistent(real_maps_dir):
    """Three SLAM systems' maps of one place: carto -> gmapping -> karto lands on carto -> karto."""
    lfz = real_maps_dir / "lfz_robot_navigation"
    c, g, k = (read_map(lfz / f"{name}.yaml") for name in ("cartographer", "gmapping", "karto"))
    pl = place_consistently([c, g, k])
    assert [p.status for p in pl.pairs] == ["used"] * 3
    pose = {(p.i, p.j): p.alignment.pose for p in pl.pairs}
    d = pose[0, 2].inverse().compose(pose[0, 1].compose(pose[1, 2]))
    assert math.hypot(d.x, d.y) <= 0.25 and abs(wrap_angle(d.yaw)) <= math.radians(1.5)


def test_merge_and_align_say_which_maps_were_placed_and_how(team, tmp_path, capsys):
    from mapping import write_map
    from tests.conftest import run_cli

    paths = []
    for name, g in zip(("a", "b", "c", "elsewhere"), team[0], strict=True):
        paths.append(tmp_path / f"{name}.yaml")
        write_map(g, paths[-1])
    out = tmp_path / "m.yaml"
    with warnings.catch_warnings():  # the command line prints warnings as lines on stderr
        warnings.simplefilter("always")
        code, stdout, err = run_cli(
            ["merge", *map(str, paths), "--estimate", "--out", str(out), "--json"], capsys
        )
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["left_out"] == [str(paths[3])] and out.is_file()
    assert f"gridmerge: warning: {paths[3]} left out of the merge" in err
    assert doc["placement"][str(paths[0])] == "reference frame" and len(doc["transforms"]) == 3
    code, stdout, err = run_cli(["align", *map(str, paths), "--json"], capsys)
    assert code == 3 and "refused for " + str(paths[3]) in err
    doc = json.loads(stdout)
    assert [m["accepted"] for m in doc["maps"]] == [True, True, False] and len(doc["pairs"]) == 6
