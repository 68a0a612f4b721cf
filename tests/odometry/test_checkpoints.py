"""The one checkpoint module: every kind recognised, one reader, one key report, old files still load."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch

from evo_toolkit.flow import ERAFT, FrameRAFT
from evo_toolkit.lit import FlowModule
from evo_toolkit.odometry import FrameTartanVO, TartanEVO, checkpoints
from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet
from evo_toolkit.utils.errors import CheckpointError


@pytest.fixture(scope="module")
def small() -> TartanEVO:
    torch.manual_seed(0)
    return TartanEVO(ERAFT(preset="small"), FlowPoseHead(TartanVOPoseNet("small")), flow_iters=2)


def _prefixed(sd: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {f"{prefix}{k}": v for k, v in sd.items()}


def _same(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return set(sa) == set(sb) and all(torch.equal(sa[k], sb[k]) for k in sa)


class TestShippedFile:
    def test_loads_with_both_heads(self):
        path = checkpoints.default_checkpoint()
        assert path.parent.name == "assets" and path.parent.parent.name == "evo_toolkit"
        assert checkpoints.checkpoint_kind(checkpoints.read_checkpoint(path)) == "tartanevo"
        model, meta = checkpoints.load_tartanevo(path)
        assert isinstance(model.flow_net, ERAFT) and meta["pose_heads"] == ["stage2", "stage1"]
        stage1, _ = checkpoints.load_tartanevo(path, pose_head="stage1")
        assert not _same(stage1.pose_head, model.pose_head)
        # the flow network alone (kind 'flow' of an evaluation recipe with checkpoint: null)
        assert _same(checkpoints.load_flow_network(None), model.flow_net)


class TestKinds:
    def test_every_kind_gives_the_same_flow_network(self, small, tmp_path):
        flow_sd = small.flow_net.state_dict()
        files = {
            "tartanevo": checkpoints.save_tartanevo(small, tmp_path / "m.pt"),
            "lightning": tmp_path / "flow.ckpt",
            "legacy": tmp_path / "legacy.ckpt",
            "odometry_module": tmp_path / "odo.ckpt",
            "stage2": tmp_path / "stage2.ckpt",
            "official": tmp_path / "official.tar",
            "plain": tmp_path / "plain.pth",
        }
        lightning = {"epoch": 0, "pytorch-lightning_version": "2"}
        torch.save({**lightning, "state_dict": _prefixed(flow_sd, "flow_net.")}, files["lightning"])
        torch.save(
            {"state_dict": _prefixed(flow_sd, "backbone.")}, files["legacy"]
        )  # FlowModule before the rename
        torch.save(
            {**lightning, "state_dict": _prefixed(small.state_dict(), "model.")}, files["odometry_module"]
        )
        torch.save({**lightning, "state_dict": _prefixed(small.state_dict(), "")}, files["stage2"])
        torch.save({"model": _prefixed(flow_sd, "module.")}, files["official"])  # DataParallel prefix
        torch.save(flow_sd, files["plain"])
        kinds = {
            name: checkpoints.checkpoint_kind(checkpoints.read_checkpoint(p)) for name, p in files.items()
        }
        assert kinds == {
            "tartanevo": "tartanevo",
            "lightning": "lightning",
            "legacy": "lightning",
            "odometry_module": "lightning",
            "stage2": "lightning",
            "official": "official",
            "plain": "official",
        }
        for name, path in files.items():
            assert _same(checkpoints.load_flow_network(path), small.flow_net), name
            net = ERAFT(preset="small")
            assert _same(checkpoints.load_flow_weights(net, path), small.flow_net), name

    def test_frame_file_and_its_hint(self, tmp_path):
        torch.manual_seed(1)
        frames = FrameTartanVO(
            FrameRAFT(preset="small", corr_levels=2), FlowPoseHead(TartanVOPoseNet("small"))
        )
        path = checkpoints.save_frame_tartanvo(frames, tmp_path / "f.pt")
        assert checkpoints.checkpoint_kind(checkpoints.read_checkpoint(path)) == "frame-tartanvo"
        with pytest.raises(CheckpointError, match="load_frame_tartanvo"):
            checkpoints.load_tartanevo(path)
        # the frame file's flow network loads into a FrameRAFT like any other
        net = FrameRAFT(preset="small", corr_levels=2)
        assert _same(checkpoints.load_flow_weights(net, path), frames.flow_net)

    def test_unrecognised(self, tmp_path):
        torch.save({"optimizer": {"lr": 1.0}}, tmp_path / "x.pt")
        with pytest.raises(CheckpointError, match="no weights"):
            checkpoints.checkpoint_kind(checkpoints.read_checkpoint(tmp_path / "x.pt"))
        with pytest.raises(CheckpointError, match=r"x\.pt.*no weights"):
            checkpoints.load_tartanevo(tmp_path / "x.pt")
        with pytest.raises(CheckpointError, match="expected a dict"):
            checkpoints.checkpoint_kind([1, 2])

    def test_stage1_checkpoint_has_no_flow_network(self, small, tmp_path):
        torch.save(
            {"epoch": 1, "state_dict": _prefixed(small.pose_head.state_dict(), "pose_head.")},
            tmp_path / "s1.ckpt",
        )
        with pytest.raises(CheckpointError, match=r"s1\.ckpt: no flow_net\.\* weights.*pose_head\."):
            checkpoints.load_flow_network(tmp_path / "s1.ckpt")
        assert _same(checkpoints.load_pose_head(tmp_path / "s1.ckpt"), small.pose_head)


class TestOneReaderOneReport:
    LOADERS = (
        ("load_tartanevo", lambda p: checkpoints.load_tartanevo(p)),
        ("load_frame_tartanvo", lambda p: checkpoints.load_frame_tartanvo(p)),
        ("load_pose_head", lambda p: checkpoints.load_pose_head(p)),
        ("load_flow_network", lambda p: checkpoints.load_flow_network(p)),
        (
            "load_submodule_weights",
            lambda p: checkpoints.load_submodule_weights(ERAFT(preset="small"), p, "x."),
        ),
        ("load_official_eraft", lambda p: checkpoints.load_official_eraft(p)),
        ("load_official_raft", lambda p: checkpoints.load_official_raft(p)),
        ("load_official_tartanvo", lambda p: checkpoints.load_official_tartanvo(p)),
        ("checkpoint_pose_heads", lambda p: checkpoints.checkpoint_pose_heads(p)),
    )

    @pytest.mark.parametrize("name,load", LOADERS, ids=[n for n, _ in LOADERS])
    def test_same_wording_for_missing_and_unreadable_files(self, name, load, tmp_path):
        with pytest.raises(FileNotFoundError, match=r"checkpoint not found: .*missing\.pt"):
            load(tmp_path / "missing.pt")
        (tmp_path / "junk.pt").write_bytes(b"not a torch file")
        with pytest.raises(CheckpointError, match=r"junk\.pt: cannot be read as a torch checkpoint"):
            load(tmp_path / "junk.pt")

    def test_pickled_objects_are_refused(self, tmp_path):
        torch.save({"model": Path("x")}, tmp_path / "obj.pt")  # not a tensor nor a plain container
        with pytest.raises(CheckpointError, match="pickles objects other than tensors"):
            checkpoints.read_checkpoint(tmp_path / "obj.pt")

    def test_key_report(self):
        net = ERAFT(preset="small")
        sd = net.state_dict()
        sd.pop("fnet.conv1.bias")
        sd["extra.weight"] = torch.zeros(1)
        sd["fnet.conv2.weight"] = torch.zeros(3, 3)
        sd["update_block.mask.0.bias"] = "oops"
        with pytest.raises(CheckpointError) as info:
            checkpoints.load_state_dict_strict(net, sd, "file.pt [flow_net]")
        msg = str(info.value)
        assert msg.startswith(f"file.pt [flow_net] does not match ERAFT ({len(net.state_dict())} entries): ")
        assert "1 missing keys: fnet.conv1.bias" in msg and "1 unexpected keys: extra.weight" in msg
        assert "1 shape mismatches: fnet.conv2.weight: checkpoint (3, 3) vs model" in msg
        assert "1 entries are not tensors: update_block.mask.0.bias" in msg

    def test_no_preset_matches_reports_against_the_closest(self, small):
        sd = small.flow_net.state_dict()
        sd.pop("fnet.conv1.bias")
        with pytest.raises(
            CheckpointError, match=r"closest E-RAFT preset 'small'.*1 missing keys: fnet\.conv1\.bias"
        ):
            checkpoints.eraft_from_state_dict(sd, "f.pt")


class TestWriter:
    def test_atomic_save(self, small, tmp_path):
        path = checkpoints.save_tartanevo(small, tmp_path / "sub" / "m.pt", metadata={"k": 1})
        before = path.read_bytes()

        class Unpicklable:
            def __reduce__(self):
                raise RuntimeError("refused")

        with pytest.raises(RuntimeError, match="refused"):
            checkpoints.save_checkpoint({"x": Unpicklable()}, path)
        assert path.read_bytes() == before  # the old file is intact
        assert [p.name for p in path.parent.iterdir()] == ["m.pt"]  # no temporary file left
        assert checkpoints.load_tartanevo(path)[1]["k"] == 1


class TestFlowNetName:
    def test_backbone_keyword_still_works_with_a_warning(self):
        net = ERAFT(preset="small")
        with pytest.warns(
            DeprecationWarning, match=r"'backbone' is now 'flow_net'.*model\.init_args\.flow_net"
        ):
            module = FlowModule(backbone=net)
        assert module.flow_net is net
        with pytest.raises(ValueError, match="flow_net"):
            FlowModule()
        with pytest.raises(ValueError, match="flow_net only"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            FlowModule(net, backbone=net)

    def test_old_flowmodule_checkpoint_reloads(self, tmp_path):
        torch.manual_seed(2)
        net = ERAFT(preset="small")
        module = FlowModule(net, iters=2)
        ckpt = {"state_dict": _prefixed(net.state_dict(), "backbone.")}
        module.on_load_checkpoint(ckpt)  # what Lightning calls before load_state_dict
        assert set(ckpt["state_dict"]) == set(module.state_dict())
