"""QualityNet and quality-v1: shapes, dense against batched scoring, tiling, invariance, training."""

import numpy as np
import pytest
import torch

from quality.dataset import FragmentSet
from quality.fragments import extract
from quality.net import QualityNet, batched_good_prob, dense_good_prob, lattice_shape
from quality.train import TrainConfig, dihedral, evaluate, train


def lattice(shape):
    rows, cols = lattice_shape(shape)
    return np.stack(np.meshgrid(np.arange(rows) * 8, np.arange(cols) * 8, indexing="ij"), -1).reshape(-1, 2)


def test_architecture_is_the_seeds():
    net = QualityNet()
    convs = [m for m in net.features if isinstance(m, torch.nn.Conv2d)]
    pools = [m for m in net.features if isinstance(m, torch.nn.MaxPool2d)]
    assert [c.out_channels for c in convs] == [8, 16, 32]
    assert all(c.kernel_size == (3, 3) and c.stride == (1, 1) and c.padding == (0, 0) for c in convs)
    assert [p.kernel_size for p in pools] == [2, 2, 3] and all(p.stride == 2 for p in pools)
    assert net.fc.out_features == 50 and net.dropout.p == 0.4 and net.out.out_features == 2


@pytest.mark.parametrize(
    "shape, lattice_rows_cols",
    [((203, 157), (22, 16)), ((32, 32), (1, 1)), ((40, 47), (2, 2)), ((300, 41), (34, 2))],
)
def test_dense_matches_batched(shape, lattice_rows_cols):
    net = QualityNet(generator=torch.Generator().manual_seed(0)).eval()
    prob = np.random.default_rng(1).random(shape).astype(np.float32)
    dense = dense_good_prob(net, prob)
    pos = lattice(shape)
    batched = batched_good_prob(net, extract(prob, pos)).reshape(lattice_shape(shape))
    # Fragments start every 8 cells and need 32: (n - 32) // 8 + 1 per side.
    assert lattice_shape(shape) == lattice_rows_cols and dense.shape == lattice_rows_cols
    assert float(np.abs(dense - batched).max()) < 1e-4


def test_a_map_narrower_than_a_fragment_has_no_lattice():
    net = QualityNet(generator=torch.Generator().manual_seed(0)).eval()
    prob = np.random.default_rng(1).random((31, 100)).astype(np.float32)
    assert lattice_shape((31, 100)) == (0, 9)
    assert dense_good_prob(net, prob).shape == (0, 9)


def test_outputs_are_poor_then_good():
    """The seed's two outputs are {poor, good}: P(good) is the softmax's second column."""
    from quality.net import ARCHITECTURE

    assert ARCHITECTURE["classes"] == ["poor", "good"]
    net = QualityNet(generator=torch.Generator().manual_seed(0)).eval()
    prob = np.random.default_rng(2).random((2, 32, 32)).astype(np.float32)
    with torch.no_grad():
        net.out.weight.zero_()
        net.out.bias.copy_(torch.tensor([0.0, 2.0]))  # logit of output 1 above output 0
    want = float(torch.softmax(torch.tensor([0.0, 2.0]), 0)[1])
    np.testing.assert_allclose(batched_good_prob(net, prob), [want, want], rtol=1e-6)
    np.testing.assert_allclose(dense_good_prob(net, prob[0]), [[want]], rtol=1e-6)


def test_tiling_does_not_change_the_result():
    net = QualityNet(generator=torch.Generator().manual_seed(2)).eval()
    prob = np.random.default_rng(3).random((130, 99)).astype(np.float32)
    whole = dense_good_prob(net, prob, tile_outputs=1000)
    for t in (1, 4):
        assert float(np.abs(dense_good_prob(net, prob, tile_outputs=t) - whole).max()) < 1e-5


@pytest.mark.parametrize("side", [26, 27, 101])
def test_fused_pools_equal_the_layers(side):
    """dense_logits fuses the first conv with its pool and splits the 3 x 3/2 pool: same values."""
    from quality.net import _conv_pool_2, _max_pool_3_2

    net = QualityNet(generator=torch.Generator().manual_seed(0)).eval()
    x = torch.randn(2, 1, side, side + 3, generator=torch.Generator().manual_seed(1))
    want = torch.nn.functional.max_pool2d(net.features[0](x), 2)
    assert torch.equal(_conv_pool_2(x, net.features[0].weight, net.features[0].bias), want)
    y = torch.randn(1, 32, side, side + 1, generator=torch.Generator().manual_seed(2))
    assert torch.equal(_max_pool_3_2(y), torch.nn.functional.max_pool2d(y, 3, 2))


def test_tiles_without_a_needed_output_are_skipped():
    net = QualityNet(generator=torch.Generator().manual_seed(2)).eval()
    prob = np.random.default_rng(3).random((130, 99)).astype(np.float32)
    whole = dense_good_prob(net, prob, tile_outputs=4)
    needed = np.zeros(lattice_shape(prob.shape), bool)
    needed[1, 5] = needed[9, 0] = True  # tiles (0, 1) and (2, 0) of 4 x 4 outputs
    part = dense_good_prob(net, prob, tile_outputs=4, needed=needed)
    computed = np.zeros_like(needed)
    computed[0:4, 4:8] = computed[8:12, 0:4] = True
    np.testing.assert_array_equal(part[computed], whole[computed])
    assert (part[~computed] == 0).all()
    with pytest.raises(ValueError, match="needed has shape"):
        dense_good_prob(net, prob, needed=needed[1:])


def test_dihedral_covers_the_eight_symmetries():
    x = torch.arange(16.0).reshape(1, 1, 4, 4).repeat(8, 1, 1, 1)
    y = dihedral(x, torch.arange(8))
    assert len({tuple(v.flatten().tolist()) for v in y}) == 8
    assert torch.equal(y[0], x[0]) and torch.equal(y[1], torch.rot90(x[1], 1, dims=(1, 2)))


def tiny_set(seed, n=300):
    """Fragments whose class is visible: clean walls (good) against speckle (poor)."""
    rng = np.random.default_rng(seed)
    x = np.full((n, 32, 32), 0.0, np.float32)
    x[:, 16, :] = 1.0
    y = (np.arange(n) % 2).astype(np.int64)
    speckle = rng.random((n, 32, 32)) < 0.15
    x[(y == 0)[:, None, None] & speckle] = 1.0
    return FragmentSet(x, y, np.zeros(n, np.float32), np.zeros(n, np.float32))


def test_training_is_reproducible_and_learns():
    cfg = TrainConfig(epochs=3, batch=20, seed=5, device="cpu")
    a = train(tiny_set(0), tiny_set(1), cfg)
    b = train(tiny_set(0), tiny_set(1), cfg)
    for (ka, va), (kb, vb) in zip(a.net.state_dict().items(), b.net.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(va, vb)
    assert a.history == b.history and 1 <= a.best_epoch <= 3
    assert a.best_epoch == int(np.argmin(a.history["val_loss"])) + 1
    assert evaluate(a.net, tiny_set(2))["accuracy"] > 0.9
    c = train(tiny_set(0), tiny_set(1), TrainConfig(epochs=1, seed=6, device="cpu"))
    assert not torch.equal(c.net.fc.weight, a.net.fc.weight)


def test_bad_training_config():
    from mapping import ConfigError

    with pytest.raises(ConfigError, match="device"):
        TrainConfig(device="tpu")
    with pytest.raises(ConfigError, match="epochs"):
        TrainConfig(epochs=0)
    from quality.net import NETS
    from quality.train import ARCHS

    assert ARCHS == tuple(NETS)  # the CLI's list, kept free of torch, names every architecture
    with pytest.raises(ConfigError, match=r"arch must be one of \('seed-v0', 'quality-v1'\), got arch='v2'"):
        TrainConfig(arch="v2")


def test_mac_benchmark_layer_shapes_are_the_dense_passes():
    """benchmarks/perf/score_dense.py counts MACs on the shapes each convolution sees in a tile."""
    from benchmarks.perf.score_dense import layer_inputs

    net = QualityNet(generator=torch.Generator().manual_seed(0)).eval()
    side = 8 * 5 + 26
    seen, f = [], torch.zeros(1, 1, side, side)
    with torch.no_grad():
        for layer in net.features:
            if isinstance(layer, torch.nn.Conv2d):
                seen.append(tuple(f.shape))
            f = layer(f)
    seen += [tuple(f.shape), (1, 50, *f.shape[-2:])]
    assert [shape for _, _, shape in layer_inputs(net, side)] == seen


def test_quality_v1_is_invariant_to_quarter_turns():
    """QualityNetP4 expands to the seed's layer widths, and a quarter turn of a fragment changes nothing."""
    from quality.net import QualityNetP4

    net = QualityNetP4(torch.Generator().manual_seed(0)).eval()
    assert [conv.expanded()[0].shape[0] for conv in net.convs] == [8, 16, 32]
    x = torch.randn(64, 1, 32, 32, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        logits = net(x)
        for k in (1, 2, 3):
            torch.testing.assert_close(net(torch.rot90(x, k, dims=(2, 3))), logits, atol=1e-5, rtol=0)
        # A flip is not in the group: the output may change (so the check above can fail).
        assert float((net(torch.flip(x, dims=(3,))) - logits).abs().max()) > 1e-3


@pytest.mark.parametrize("shape", [(203, 157), (32, 32), (300, 41)])
def test_quality_v1_dense_matches_batched(shape):
    from quality.net import QualityNetP4

    net = QualityNetP4(torch.Generator().manual_seed(2)).eval()
    prob = np.random.default_rng(1).random(shape).astype(np.float32)
    dense = dense_good_prob(net, prob, tile_outputs=5)
    batched = batched_good_prob(net, extract(prob, lattice(shape))).reshape(lattice_shape(shape))
    assert float(np.abs(dense - batched).max()) < 1e-4


def test_quality_v1_is_deterministic_and_trains_reproducibly():
    from quality.net import QualityNetP4

    a, b = (QualityNetP4(torch.Generator().manual_seed(4)) for _ in range(2))
    c = QualityNetP4(torch.Generator().manual_seed(5))
    assert all(torch.equal(a.state_dict()[k], v) for k, v in b.state_dict().items())
    assert not torch.equal(a.fc.weight, c.fc.weight)
    cfg = TrainConfig(epochs=2, batch=20, seed=5, device="cpu", arch="quality-v1")
    r1, r2 = (train(tiny_set(0), tiny_set(1), cfg) for _ in range(2))
    assert isinstance(r1.net, QualityNetP4) and r1.config["arch"] == "quality-v1"
    assert all(torch.equal(r1.net.state_dict()[k], v) for k, v in r2.net.state_dict().items())
    assert evaluate(r1.net, tiny_set(2))["accuracy"] > 0.9
