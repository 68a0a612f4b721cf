"""OdometryModule: built from a checkpoint, loads weights strictly, same metrics on one and two devices."""

from __future__ import annotations

import json

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from evo_toolkit.data.collate import collate_samples
from evo_toolkit.flow import ERAFT
from evo_toolkit.lit import OdometryModule
from evo_toolkit.odometry import TartanEVO, default_checkpoint, load_tartanevo, save_tartanevo
from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet
from evo_toolkit.utils.errors import CheckpointError

from .helpers import RandomSamples


class TwoSequences(Dataset):
    """Two sequences of random samples ("rand": 3 samples, "rand2": 3) in one dataset."""

    def __init__(self) -> None:
        second = [{**s, "sequence": "rand2"} for s in RandomSamples(3, seed=1).items]
        self.items = RandomSamples(3, seed=0).items + second

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        return self.items[i]


def _model(seed: int = 0) -> TartanEVO:
    torch.manual_seed(seed)
    return TartanEVO(ERAFT(preset="small"), FlowPoseHead(TartanVOPoseNet("small")), flow_iters=1)


def _test(module: OdometryModule, tmp_path, **trainer_kw) -> dict[str, float]:
    trainer = L.Trainer(
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
        **{"devices": 1, **trainer_kw},
    )
    loader = DataLoader(TwoSequences(), batch_size=2, collate_fn=collate_samples)
    return trainer.test(module, loader, verbose=False)[0]


def test_built_from_the_shipped_checkpoint():
    module = OdometryModule()  # the recipe's `checkpoint: null`
    shipped, _ = load_tartanevo(default_checkpoint())
    for k, v in shipped.state_dict().items():
        assert torch.equal(module.model.state_dict()[k], v), k
    stage1 = OdometryModule(pose_head="stage1")
    assert not torch.equal(
        next(iter(stage1.model.pose_head.state_dict().values())),
        next(iter(module.model.pose_head.state_dict().values())),
    )


def test_weights_into_a_given_model(tmp_path):
    path = save_tartanevo(_model(1), tmp_path / "m.pt")
    module = OdometryModule(_model(0), checkpoint=str(path))
    for k, v in _model(1).state_dict().items():
        assert torch.equal(module.model.state_dict()[k], v), k
    with pytest.raises(CheckpointError, match=r"m\.pt: holds no stage-1"):
        OdometryModule(_model(0), checkpoint=str(path), pose_head="stage1")
    torch.save({"state_dict": {"pose_head.x": torch.zeros(1)}, "epoch": 0}, tmp_path / "s1.ckpt")
    with pytest.raises(CheckpointError, match=r"s1\.ckpt: no flow_net\.\* weights"):
        OdometryModule(_model(0), checkpoint=str(tmp_path / "s1.ckpt"))
    with pytest.raises(ValueError, match="flow_source"):
        OdometryModule(_model(0), flow_source="bogus")  # type: ignore[arg-type]


def test_two_sequences_and_outputs(tmp_path):
    out = _test(OdometryModule(_model(), output_dir=str(tmp_path / "out")), tmp_path)
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert set(doc["sequences"]) == {"rand", "rand2"} and doc["flow_source"] == "network"
    for key in ("ate_sim3_m", "mpe_pct", "rpe_rot_deg", "normalized_ape_pct"):
        mean = (doc["sequences"]["rand"][key] + doc["sequences"]["rand2"][key]) / 2
        assert out[f"test/{key}"] == pytest.approx(mean, rel=1e-5)
    assert (tmp_path / "out" / "rand2_estimate.tum").is_file()


def test_ground_truth_flow(tmp_path):
    model = _model()
    model.flow_net.forward = None  # never called with flow_source="ground_truth"
    out = _test(OdometryModule(model, flow_source="ground_truth"), tmp_path)
    assert out["test/ate_sim3_m"] >= 0


@pytest.mark.slow
def test_two_devices_give_the_values_of_one(tmp_path):
    one = _test(OdometryModule(_model()), tmp_path / "one")
    two = _test(OdometryModule(_model()), tmp_path / "two", devices=2, strategy="ddp_spawn")
    assert set(two) == set(one)
    for k in one:
        assert two[k] == pytest.approx(one[k], rel=1e-6), k
