"""Checkpoints: round trip, safe loading, and clear errors for bad files (exit code 2 on the CLI)."""

import io
import subprocess
import sys

import pytest
import torch

from quality.model import DEFAULT_MODEL_PATH, ModelError, checkpoint_dict, load_model, save_checkpoint
from quality.net import QualityNet


def test_round_trip(tmp_path):
    net = QualityNet(generator=torch.Generator().manual_seed(3))
    path = save_checkpoint(tmp_path / "m.pt", net, config={"seed": 3}, history={"val_loss": [0.5]})
    m = load_model(path)
    for k, v in net.state_dict().items():
        assert torch.equal(v, m.net.state_dict()[k])
    assert m.meta["config"] == {"seed": 3} and m.resolution_m == 0.05 and not m.net.training


def test_default_model_ships_and_records_its_data():
    """The shipped seed-v0 was trained on the training data's defaults (SLAM maps, the wide label search)."""
    from benchmarks.data.fragments import FragmentsConfig

    m = load_model()
    assert m.path == DEFAULT_MODEL_PATH and load_model("seed-v0") is m
    assert len(m.meta["dataset"]["manifest_sha256"]) == 64
    assert "seed" in m.meta["config"] and m.meta["history"]["val_loss"]
    data = m.meta["dataset"]["config"]
    defaults = FragmentsConfig()
    assert (data["mapper"], data["worlds"]) == (defaults.mapper, [])
    search = (defaults.max_shift_cells, defaults.max_turn_deg)
    assert (data["max_shift_cells"], data["max_turn_deg"]) == search


def test_quality_v1_ships_trained_on_the_defaults_data():
    """The shipped quality-v1 is QualityNetP4, trained by the same script on the same fragments."""
    from quality.net import QualityNetP4

    v1, seed = load_model("quality-v1"), load_model()
    assert isinstance(v1.net, QualityNetP4) and v1.path.name == "quality-v1.pt"
    assert v1.meta["config"]["arch"] == "quality-v1" and seed.meta["config"]["arch"] == "seed-v0"
    assert v1.meta["dataset"] == seed.meta["dataset"] and v1.meta["history"]["val_loss"]


@pytest.mark.parametrize(
    "content",
    [b"", b"not a checkpoint at all", b"PK\x03\x04broken zip", b"junk\n"],
    ids=["empty", "text", "truncated-zip", "junk-line"],
)
def test_corrupt_files(tmp_path, content):
    p = tmp_path / "bad.pt"
    p.write_bytes(content)
    with pytest.raises(ModelError, match="not a readable model checkpoint"):
        load_model(p)


def _save(tmp_path, ckpt):
    buf = io.BytesIO()
    torch.save(ckpt, buf)
    p = tmp_path / "x.pt"
    p.write_bytes(buf.getvalue())
    return p


def test_wrong_architecture(tmp_path):
    ckpt = checkpoint_dict(QualityNet())
    ckpt["architecture"] = {**ckpt["architecture"], "conv_filters": [16, 32, 64]}
    with pytest.raises(ModelError, match="another architecture.*conv_filters"):
        load_model(_save(tmp_path, ckpt))


def test_architecture_that_is_not_a_description(tmp_path):
    ckpt = checkpoint_dict(QualityNet())
    ckpt["architecture"] = "x"
    with pytest.raises(ModelError, match="no architecture description"):
        load_model(_save(tmp_path, ckpt))


def test_weights_that_do_not_fit(tmp_path):
    ckpt = checkpoint_dict(QualityNet())
    ckpt["state_dict"]["fc.weight"] = torch.zeros(10, 32)
    with pytest.raises(ModelError, match="do not fit"):
        load_model(_save(tmp_path, ckpt))


def test_not_ours_and_unsafe(tmp_path):
    with pytest.raises(ModelError, match="format"):
        load_model(_save(tmp_path, {"state_dict": QualityNet().state_dict()}))

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    p = tmp_path / "evil.pt"
    torch.save({"format": "gridmerge-qualitynet", "x": Evil()}, p)
    with pytest.raises(ModelError, match="not a readable"):
        load_model(p)


def test_missing_file(tmp_path):
    """A missing file or an unknown id: the message names the shipped ids."""
    with pytest.raises(
        ModelError, match=r"does not exist \(shipped models are named by id: seed-v0, quality-v1\)"
    ):
        load_model(tmp_path / "nope.pt")
    with pytest.raises(ModelError, match="does not exist"):
        load_model("seed-v9")


def _score_cli(tmp_path, model) -> subprocess.CompletedProcess:
    """``gridmerge score`` of a map that need not exist, with ``--model model``: the model is read first."""
    cmd = [sys.executable, "-m", "benchmarks.cli", "score", str(tmp_path / "whatever.yaml")]
    return subprocess.run([*cmd, "--model", str(model)], capture_output=True, text=True)


def test_cli_bad_model_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    proc = _score_cli(tmp_path, bad)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "bad.pt" in proc.stderr and "Traceback" not in proc.stderr


def test_quality_v1_round_trip_and_refusals(tmp_path):
    """A quality-v1 checkpoint loads as QualityNetP4, and neither architecture takes the other's weights."""
    from quality.net import QualityNetP4

    net = QualityNetP4(torch.Generator().manual_seed(3))
    m = load_model(save_checkpoint(tmp_path / "v1.pt", net))
    assert isinstance(m.net, QualityNetP4) and not m.net.training
    assert all(torch.equal(v, m.net.state_dict()[k]) for k, v in net.state_dict().items())
    seed_ckpt = checkpoint_dict(QualityNet())
    swapped = {**seed_ckpt, "architecture": dict(QualityNetP4.ARCHITECTURE)}
    with pytest.raises(ModelError, match="do not fit QualityNetP4"):
        load_model(_save(tmp_path, swapped))
    swapped = {**checkpoint_dict(net), "architecture": seed_ckpt["architecture"]}
    with pytest.raises(ModelError, match="do not fit QualityNet:"):
        load_model(_save(tmp_path, swapped))
    unknown = {**seed_ckpt, "architecture": {**seed_ckpt["architecture"], "name": "ResNet"}}
    with pytest.raises(ModelError, match="architecture 'ResNet' is none of QualityNet, QualityNetP4"):
        load_model(_save(tmp_path, unknown))
    unhashable = {**seed_ckpt, "architecture": {**seed_ckpt["architecture"], "name": ["QualityNet"]}}
    with pytest.raises(ModelError, match=r"architecture \['QualityNet'\] is none of"):
        load_model(_save(tmp_path, unhashable))


def test_cli_other_architectures_weights_exit_2(tmp_path):
    from quality.net import QualityNetP4

    ckpt = {**checkpoint_dict(QualityNet()), "architecture": dict(QualityNetP4.ARCHITECTURE)}
    proc = _score_cli(tmp_path, _save(tmp_path, ckpt))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "x.pt" in proc.stderr and "do not fit QualityNetP4" in proc.stderr
