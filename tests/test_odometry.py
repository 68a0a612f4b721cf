"""TartanEVO network, sequence runner and self-describing checkpoints."""

from __future__ import annotations

import pytest
import torch

from evo_toolkit.flow import ERAFT
from evo_toolkit.odometry import (
    TartanEVO,
    load_pose_head,
    load_tartanevo,
    load_tartanevo_for,
    run_odometry,
    sample_reference_trajectory,
    save_tartanevo,
)
from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet
from evo_toolkit.utils.errors import CheckpointError, ShapeError

H, W = 128, 128


@pytest.fixture(scope="module")
def model() -> TartanEVO:
    torch.manual_seed(0)
    return TartanEVO(ERAFT(preset="small"), FlowPoseHead(TartanVOPoseNet("small")), flow_iters=2).eval()


def _forward_step(z: float) -> torch.Tensor:
    T = torch.eye(4, dtype=torch.float64)
    T[2, 3] = z
    return T


def _samples(n: int = 3, dt_us: int = 50_000) -> list[dict]:
    g = torch.Generator().manual_seed(3)
    T = torch.eye(4, dtype=torch.float64)
    out = []
    for i in range(n):
        step = _forward_step(0.1 * (i + 1))
        T = T @ step
        out.append(
            {
                "voxel_t0": torch.randn(15, H, W, generator=g),
                "voxel_t1": torch.randn(15, H, W, generator=g),
                "intrinsics": torch.tensor([64.0, 64.0, 64.0, 64.0]),
                "timestamp_us": (i + 2) * dt_us,
                "dt_us": dt_us,
                "T_prev_curr": step,
                "T_world_cam": T.clone(),
                "sequence": "seq",
                "index": i + 1,
            }
        )
    return out


class TestTartanEVO:
    def test_cardinality(self, model):
        v = torch.randn(2, 15, H, W)
        out = model(v, v, torch.tensor([[64.0, 64.0, 64.0, 64.0]] * 2))
        assert out.flow.shape == (2, 2, H, W)
        assert len(out.flow_predictions) == 2 and out.flow_predictions[-1] is out.flow
        assert out.flow_low.shape == (2, 2, H // 8, W // 8)
        assert out.pose.T_prev_curr.shape == (2, 4, 4)

    def test_scale_sets_translation_length(self, model):
        v = torch.randn(1, 15, H, W)
        out = model(v, v, torch.tensor([[64.0, 64.0, 64.0, 64.0]]), scale=0.37)
        assert torch.linalg.vector_norm(out.pose.T_prev_curr[0, :3, 3]).item() == pytest.approx(
            0.37, rel=1e-4
        )

    def test_exception(self, model):
        v = torch.randn(1, 15, H, W)
        with pytest.raises(ShapeError, match="intrinsics"):
            model(v, v, torch.ones(1, 3))
        with pytest.raises(ValueError, match="flow_iters"):
            TartanEVO(ERAFT(preset="small"), flow_iters=0)


class TestRunOdometry:
    def test_trajectory_with_gt_scale(self, model):
        samples = _samples()
        res = run_odometry(model, samples, scale_from_gt=True, progress=False)
        assert res.scale_source == "ground_truth" and res.sequence == "seq"
        assert len(res.estimate) == len(samples) + 1 == len(res.reference)
        assert res.estimate.timestamps_us.tolist() == [50_000, 100_000, 150_000, 200_000]
        # anchored at the ground-truth start, step lengths equal the ground-truth ones
        torch.testing.assert_close(res.estimate.poses[0], res.reference.poses[0])
        steps = torch.linalg.vector_norm(res.T_prev_curr[:, :3, 3], dim=1)
        torch.testing.assert_close(
            steps, torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64), rtol=1e-4, atol=1e-6
        )

    def test_consecutive_windows_share_features(self, model):
        """The runner encodes each window once (a feature memo) and upsamples only the final flow."""
        samples = _samples(4)
        for prev, cur in zip(samples, samples[1:]):
            cur["voxel_t0"] = prev["voxel_t1"]  # consecutive windows, as a sequence dataset gives them
        calls = []
        hook = model.flow_net.fnet.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
        try:
            res = run_odometry(model, samples, scale_from_gt=True, progress=False)
        finally:
            hook.remove()
        assert len(calls) == 5  # 2 for the first pair, then 1 per pair
        intr = torch.tensor([[64.0, 64.0, 64.0, 64.0]])
        with torch.no_grad():
            plain = [
                model(s["voxel_t0"][None], s["voxel_t1"][None], intr, scale=0.1 * (i + 1)).pose.T_prev_curr[0]
                for i, s in enumerate(samples)
            ]
        torch.testing.assert_close(res.T_prev_curr, torch.stack(plain).double(), atol=1e-4, rtol=0)

    def test_network_scale_without_gt(self, model):
        samples = [
            {k: v for k, v in s.items() if k not in ("T_prev_curr", "T_world_cam")} for s in _samples(2)
        ]
        res = run_odometry(model, samples, scale_from_gt=False, progress=False)
        assert res.reference is None and res.scale_source == "network"
        torch.testing.assert_close(res.estimate.poses[0], torch.eye(4, dtype=torch.float64))
        with pytest.raises(ValueError, match="scale_from_gt"):
            run_odometry(model, samples, scale_from_gt=True, progress=False)

    def test_reference_trajectory(self):
        ref = sample_reference_trajectory(_samples())
        assert ref.positions[:, 2].tolist() == pytest.approx([0.0, 0.1, 0.3, 0.6])

    def test_empty(self, model):
        with pytest.raises(ValueError, match="no samples"):
            run_odometry(model, [], progress=False)

    def test_ground_truth_flow_goes_to_the_pose_head(self, model, monkeypatch):
        samples = _samples()
        g = torch.Generator().manual_seed(5)
        for s in samples:
            s["flow"] = 3.0 * torch.randn(2, H, W, generator=g)

        def no_flow_net(*args, **kwargs):
            raise AssertionError("the flow network ran")

        monkeypatch.setattr(model.flow_net, "forward", no_flow_net)
        res = run_odometry(model, samples, scale_from_gt=True, progress=False, flow_source="ground_truth")
        assert res.flow_source == "ground_truth"
        K = torch.tensor([[64.0, 64.0, 64.0, 64.0]])
        for s, T in zip(samples, res.T_prev_curr, strict=True):
            scale = torch.linalg.vector_norm(s["T_prev_curr"][:3, 3]).reshape(1).float()
            with torch.no_grad():
                want = model.pose_head(s["flow"][None], K, scale=scale).T_prev_curr[0].double()
            torch.testing.assert_close(T, want)

    def test_ground_truth_flow_errors(self, model):
        with pytest.raises(KeyError, match="'flow'.*ground-truth flow"):
            run_odometry(model, _samples(1), progress=False, flow_source="ground_truth")
        with pytest.raises(ValueError, match="flow_source"):
            run_odometry(model, _samples(1), progress=False, flow_source="gt")


class TestCheckpoint:
    def test_round_trip(self, model, tmp_path):
        path = save_tartanevo(model, tmp_path / "m.pt", metadata={"note": "test"})
        loaded, meta = load_tartanevo(path)
        assert meta == {"note": "test", "pose_heads": ["stage2"]} and loaded.flow_iters == 2
        for a, b in zip(model.state_dict().values(), loaded.state_dict().values(), strict=True):
            torch.testing.assert_close(a, b)
        v = torch.randn(1, 15, H, W)
        K = torch.tensor([[64.0, 64.0, 64.0, 64.0]])
        with torch.no_grad():
            torch.testing.assert_close(model(v, v, K).pose.raw, loaded(v, v, K).pose.raw)

    def test_lightning_checkpoint(self, model, tmp_path):
        sd = {f"flow_net.{k}": v for k, v in model.flow_net.state_dict().items()}
        sd |= {f"pose_head.{k}": v for k, v in model.pose_head.state_dict().items()}
        torch.save(
            {"state_dict": sd, "epoch": 3, "global_step": 30, "hyper_parameters": {"flow_iters": 4}},
            tmp_path / "l.ckpt",
        )
        loaded, meta = load_tartanevo(tmp_path / "l.ckpt")
        assert meta == {"epoch": 3, "global_step": 30, "pose_heads": ["stage2"]} and loaded.flow_iters == 4
        with pytest.raises(CheckpointError, match="no stage-1"):
            load_tartanevo(tmp_path / "l.ckpt", pose_head="stage1")

    def test_half_precision_file(self, model, tmp_path):
        full = save_tartanevo(model, tmp_path / "f.pt")
        half = save_tartanevo(model, tmp_path / "h.pt", half=True)
        assert half.stat().st_size < 0.6 * full.stat().st_size
        loaded, _ = load_tartanevo(half)
        for a, b in zip(model.state_dict().values(), loaded.state_dict().values(), strict=True):
            assert b.dtype == a.dtype
            if a.is_floating_point():
                torch.testing.assert_close(a, b, rtol=2e-3, atol=1e-4)

    def test_stage1_head(self, model, tmp_path):
        torch.manual_seed(1)
        head1 = FlowPoseHead(TartanVOPoseNet("small"))
        path = save_tartanevo(model, tmp_path / "two.pt", stage1_head=head1, half=True)
        stage2, meta = load_tartanevo(path)
        stage1, _ = load_tartanevo(path, pose_head="stage1")
        assert meta["pose_heads"] == ["stage2", "stage1"]
        def as_stored(v: torch.Tensor) -> torch.Tensor:  # float16 in the file
            return v.half().float() if v.is_floating_point() else v

        for k, v in head1.state_dict().items():
            assert torch.equal(stage1.pose_head.state_dict()[k], as_stored(v)), k
            own = model.pose_head.state_dict()[k]
            assert torch.equal(stage2.pose_head.state_dict()[k], as_stored(own)), k
        flows = stage1.flow_net.state_dict().values(), stage2.flow_net.state_dict().values()
        for a, b in zip(*flows, strict=True):
            assert torch.equal(a, b)
        with pytest.raises(CheckpointError, match="no stage-1 pose head.*--stage1"):
            load_tartanevo(save_tartanevo(model, tmp_path / "one.pt"), pose_head="stage1")
        with pytest.raises(ValueError, match="pose_head"):
            load_tartanevo(path, pose_head="stage3")

    def test_load_for_flow_source(self, model, tmp_path):
        two = save_tartanevo(model, tmp_path / "two.pt", stage1_head=FlowPoseHead(TartanVOPoseNet("small")))
        one = save_tartanevo(model, tmp_path / "one.pt")
        assert load_tartanevo_for(two, "ground_truth")[2] == "stage1"
        assert load_tartanevo_for(two, "network")[2] == "stage2"
        assert load_tartanevo_for(one, "ground_truth")[2] == "stage2"  # the file's only head
        assert load_tartanevo_for(two, "network", pose_head="stage1")[2] == "stage1"
        with pytest.raises(CheckpointError, match="stage-1"):
            load_tartanevo_for(one, "ground_truth", pose_head="stage1")
        with pytest.raises(ValueError, match="flow_source"):
            load_tartanevo_for(two, "gt")
        with pytest.raises(ValueError, match="pose_head"):
            load_tartanevo_for(two, "network", pose_head="best")

    def test_load_pose_head(self, model, tmp_path):
        sd = {f"pose_head.{k}": v for k, v in model.pose_head.state_dict().items()}
        torch.save({"state_dict": sd, "epoch": 1}, tmp_path / "stage1.ckpt")
        head = load_pose_head(tmp_path / "stage1.ckpt")
        assert head.pose_net.preset == "small" and not head.training
        for k, v in model.pose_head.state_dict().items():
            assert torch.equal(head.state_dict()[k], v), k
        with pytest.raises(FileNotFoundError):
            load_pose_head(tmp_path / "missing.ckpt")
        torch.save({"state_dict": {"backbone.x": torch.zeros(1)}}, tmp_path / "flow.ckpt")
        with pytest.raises(CheckpointError, match="flow.ckpt.*pose_head"):
            load_pose_head(tmp_path / "flow.ckpt")
        (tmp_path / "bad.ckpt").write_bytes(b"junk")
        with pytest.raises(CheckpointError, match="bad.ckpt"):
            load_pose_head(tmp_path / "bad.ckpt")

    def test_standard_pose_net(self, tmp_path):
        model = TartanEVO(ERAFT(preset="small"), FlowPoseHead(), flow_iters=1)
        loaded, _ = load_tartanevo(save_tartanevo(model, tmp_path / "std.pt"))
        assert loaded.pose_head.pose_net.preset == "standard"

    def test_errors(self, model, tmp_path):
        with pytest.raises(FileNotFoundError):
            load_tartanevo(tmp_path / "missing.pt")
        (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
        with pytest.raises(CheckpointError, match="bad.pt"):
            load_tartanevo(tmp_path / "bad.pt")
        torch.save(
            {"state_dict": {f"pose_head.{k}": v for k, v in model.pose_head.state_dict().items()}},
            tmp_path / "stage1.ckpt",
        )
        with pytest.raises(CheckpointError, match="stage-2"):
            load_tartanevo(tmp_path / "stage1.ckpt")
