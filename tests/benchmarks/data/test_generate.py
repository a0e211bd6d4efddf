"""Dataset generation (benchmarks.data.fragments) and the shard format: splits, determinism, balance."""

import json
from dataclasses import replace
from functools import partial

import numpy as np
import pytest

from benchmarks.bench.executors import run_all
from benchmarks.data.fragments import (
    EVAL_SEED_MIN,
    FragmentsConfig,
    as_published,
    generate,
    plan_jobs,
    robot_maps,
    rotate_pair,
)
from mapping import ConfigError, OccupancyGrid
from quality.dataset import DatasetError, load_split, manifest_sha256, read_manifest

WORLDS = ["cave-v0", "maze-v0", "office-v0", "warehouse-v0"]


def test_splits_are_by_world_and_below_the_evaluation_seeds():
    jobs = plan_jobs(FragmentsConfig(maps=40, seed=3), WORLDS)
    worlds = {s: {(j.world, j.world_seed) for j in jobs if j.split == s} for s in ("train", "val", "test")}
    assert not worlds["train"] & worlds["val"] and not worlds["train"] & worlds["test"]
    assert not worlds["val"] & worlds["test"]
    assert all(j.world_seed < EVAL_SEED_MIN and j.sim_seed < EVAL_SEED_MIN for j in jobs)
    assert {j.world for j in jobs if j.split == "train"} == set(WORLDS)
    with pytest.raises(ConfigError, match="reserved"):
        FragmentsConfig(seed=EVAL_SEED_MIN)


def test_as_published_keeps_the_map():
    data = np.full((60, 60), -1)
    data[10:50, 10:50] = 0
    data[10, 10:50] = 100
    g = OccupancyGrid.from_trinary(data, 0.05)
    for grey in (205, 128, 230):
        back = as_published(g, trinary=True, unknown_grey=grey)
        assert np.array_equal(back.trinary(), g.trinary()), grey


def test_rotate_pair_keeps_map_and_truth_aligned():
    data = np.full((40, 50), -1)
    data[5:35, 5:45] = 0
    data[20, 5:45] = 100
    g = OccupancyGrid.from_trinary(data, 0.05)
    a, b = rotate_pair(g, g, 0.7)
    assert a.spec == b.spec and np.array_equal(a.logodds, b.logodds)


def test_perfect_localisation_reaches_pool_workers_and_changes_the_maps():
    job = replace(
        plan_jobs(FragmentsConfig(maps=3, per_map=20), WORLDS)[0], noise_levels=(1.0, 1.0), duration_s=6.0
    )
    perfect = partial(robot_maps, perfect_localisation=True)
    [(_, pooled)] = list(run_all(perfect, [job], workers=2))
    here, drifting = perfect(job), robot_maps(job)
    for a, b, c in zip(pooled, here, drifting, strict=True):
        assert np.array_equal(a.grid.logodds, b.grid.logodds) and a.noise_level == c.noise_level == 1.0
        assert not np.array_equal(a.grid.logodds, c.grid.logodds)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    out = tmp_path_factory.mktemp("frag")
    cfg = FragmentsConfig(maps=4, per_map=30, source="synthetic", worlds=("maze-v0",))
    return out, generate(cfg, out)


def test_synthetic_dataset_manifest_and_shards(synthetic):
    out, manifest = synthetic
    assert read_manifest(out) == json.loads((out / "manifest.json").read_text())
    for split in ("train", "val", "test"):
        d = manifest["splits"][split]
        s = load_split(out, split)
        assert len(s) == d["fragments"] > 0 and int(s.y.sum()) == d["good"]
        assert s.x.shape[1:] == (32, 32) and s.x.dtype == np.float32
        assert set(manifest["label_balance"][split]["kept"]) == {f"{v:.2f}" for v in np.unique(s.noise_level)}
    assert len(manifest_sha256(out)) == 64


@pytest.mark.parametrize("executor", ["local", pytest.param("ray", marks=pytest.mark.xdist_group("ray"))])
def test_generation_is_deterministic_whatever_the_executor(tmp_path, synthetic, executor):
    if executor == "ray":
        pytest.importorskip("ray", reason="the 'cluster' extra is not installed")
    out0, first = synthetic
    cfg = FragmentsConfig(maps=4, per_map=30, source="synthetic", worlds=("maze-v0",))
    assert generate(cfg, tmp_path, executor=executor, workers=2) == first
    assert (tmp_path / "manifest.json").read_bytes() == (out0 / "manifest.json").read_bytes()
    for name in ("train-000.npz", "val-000.npz", "test-000.npz"):
        a, b = np.load(out0 / name), np.load(tmp_path / name)
        assert all(np.array_equal(a[k], b[k]) for k in a.files)


def test_another_seed_gives_another_dataset(tmp_path, synthetic):
    # The determinism test above compares equal inputs; this one shows the seed reaches the bytes.
    out0, first = synthetic
    other = generate(
        FragmentsConfig(maps=4, per_map=30, source="synthetic", worlds=("maze-v0",), seed=1), tmp_path
    )
    assert other["splits"]["train"]["world_seeds"] != first["splits"]["train"]["world_seeds"]
    assert (tmp_path / "train-000.npz").read_bytes() != (out0 / "train-000.npz").read_bytes()


def test_balance(tmp_path):
    cfg = FragmentsConfig(maps=3, per_map=40, source="synthetic", worlds=("office-v0",), balance=True)
    manifest = generate(cfg, tmp_path)
    for split in ("train", "val", "test"):
        d = manifest["splits"][split]
        assert d["fragments"] == 2 * d["good"]


def test_missing_or_bad_dataset(tmp_path):
    with pytest.raises(DatasetError, match="no manifest"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        read_manifest(tmp_path)


@pytest.mark.slow
def test_simulated_dataset(tmp_path):
    cfg = FragmentsConfig(maps=3, per_map=20, robots=1, duration_s=20.0, worlds=("office-v0",))
    manifest = generate(cfg, tmp_path)
    assert all(manifest["splits"][s]["fragments"] > 0 for s in ("train", "val", "test"))
    assert manifest["maps"][0]["source"] == "sim"
