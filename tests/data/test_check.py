from __future__ import annotations

import json

import numpy as np
import pytest

from data.fixtures import (
    write_dsec_events_h5,
    write_dsec_sequence,
    write_mvsec_sequence,
    write_vector_sequence,
)
from evo_toolkit.data.check import check_data_root


def _write_sim(d, n=3, complete=True):
    d.mkdir(parents=True)
    meta = {"format": "evo_toolkit-sim", "version": 1, "num_frames": n, "num_events": 4, "complete": complete,
            "height": 4, "width": 6, "intrinsics": [3, 3, 3, 2]}
    (d / "meta.json").write_text(json.dumps(meta))
    for sub, names in (("image_lcam_front", [f"{i:06d}_lcam_front.png" for i in range(n)]),
                       ("depth_lcam_front", [f"{i:06d}_lcam_front_depth.png" for i in range(n)]),
                       ("flow_lcam_front", [f"{i:06d}_{i + 1:06d}_flow.png" for i in range(n - 1)])):
        (d / sub).mkdir()
        for name in names:
            (d / sub / name).write_bytes(b"")
    (d / "pose_lcam_front.txt").write_text("".join("0 0 0 0 0 0 1\n" for _ in range(n)))
    (d / "timestamps_lcam_front.txt").write_text("".join(f"{i * 50000}\n" for i in range(n)))
    ev = {"x": np.array([1, 2]), "y": np.array([0, 3]), "t": np.array([5, 900]), "p": np.array([1, -1])}
    write_dsec_events_h5(d / "events_lcam_front" / "events.h5", ev, 0)


def _write_tartan(d):
    (d / "image_lcam_front").mkdir(parents=True)
    (d / "image_lcam_front" / "000000_lcam_front.png").write_bytes(b"")
    (d / "flow_lcam_front").mkdir()
    (d / "flow_lcam_front" / "000000_000001_flow.png").write_bytes(b"")
    (d / "pose_lcam_front.txt").write_text("0 0 0 0 0 0 1\n0 0 1 0 0 0 1\n")
    (d / "events_lcam_front").mkdir()
    (d / "events_lcam_front" / "000000_000001_event_cam.npz").write_bytes(b"")


@pytest.fixture
def full_root(tmp_path):
    write_dsec_sequence(tmp_path / "dsec", "zurich_city_01_a", num_flows=2)
    write_dsec_sequence(tmp_path / "dsec", "thun_01_a", split="test", num_flows=2, layout="eraft")
    write_mvsec_sequence(tmp_path / "mvsec", "indoor_flying1", num_images=8)
    write_vector_sequence(tmp_path / "vector", "corner_slow", num_frames=4)
    _write_sim(tmp_path / "sim" / "seq_a")
    _write_tartan(tmp_path / "tartanair" / "AbandonedFactory" / "Data_easy" / "P000")
    return tmp_path


class TestCheckDataRoot:
    def test_feature_recognises_all(self, full_root):
        rep = check_data_root(full_root)
        assert rep.datasets == {"dsec": ["test/thun_01_a", "train/zurich_city_01_a"],
                                "mvsec": ["indoor_flying1"],
                                "vector": ["corner_slow"], "simulated": ["seq_a"],
                                "tartanair-v2": ["AbandonedFactory/Data_easy/P000"]}
        assert rep.ok, rep.to_text()
        text = rep.to_text()
        assert "RESULT: OK" in text and "[mvsec] indoor_flying1" in text and "events/left/events.h5" in text
        mv = next(s for s in rep.sequences if s.dataset == "mvsec")
        assert all(it.ok for it in mv.items)

    def test_feature_missing_and_bad(self, full_root):
        (full_root / "vector" / "0_calib" / "camera_mocap_extrinsic_results1.yaml").unlink()
        ev = full_root / "dsec" / "train" / "zurich_city_01_a" / "events" / "left" / "events.h5"
        data = ev.read_bytes()
        ev.write_bytes(data[: len(data) // 4])  # truncated
        (full_root / "mvsec" / "indoor_flying" / "indoor_flying1_gt_flow_dist.npz").unlink()  # optional
        rep = check_data_root(full_root)
        assert not rep.ok
        by = {s.dataset + ":" + s.sequence: s for s in rep.sequences}
        vec = by["vector:corner_slow"]
        assert not vec.ok and vec.missing == ["../0_calib/camera_mocap_extrinsic_results1.yaml"]
        ds = by["dsec:train/zurich_city_01_a"]
        assert not ds.ok and "not a readable HDF5" in ds.problems[0]
        assert by["mvsec:indoor_flying1"].ok  # only an optional item is missing
        text = rep.to_text()
        assert "MISSING" in text and "BAD" in text and "needed by MVSECFlow" in text
        assert "RESULT: NOT OK" in text

    def test_feature_counts_and_incomplete_sim(self, tmp_path):
        _write_sim(tmp_path / "s", n=3, complete=False)
        (tmp_path / "s" / "flow_lcam_front" / "000001_000002_flow.png").unlink()
        rep = check_data_root(tmp_path)
        (s,) = rep.sequences
        assert not s.ok
        assert any("complete" in p for p in s.problems)
        assert any("1 *_flow.png file(s), expected 2" in p for p in s.problems)

    def test_feature_dsec_rows_vs_pngs(self, tmp_path):
        w = write_dsec_sequence(tmp_path, "a", num_flows=3)
        sorted(w.paths["flow_dir"].glob("*.png"))[0].unlink()
        (s,) = check_data_root(tmp_path).sequences
        assert any("3 rows but 2 PNGs" in p for p in s.problems)

    def test_feature_shallow(self, full_root):
        ev = full_root / "dsec" / "train" / "zurich_city_01_a" / "events" / "left" / "events.h5"
        ev.write_bytes(b"garbage")
        assert check_data_root(full_root, deep=False).ok
        assert not check_data_root(full_root, deep=True).ok

    def test_exception_and_empty(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            check_data_root(tmp_path / "none")
        rep = check_data_root(tmp_path)
        assert not rep.ok and "no DSEC" in rep.to_text()
        (tmp_path / "x").mkdir()
        (tmp_path / "x" / "meta.json").write_text("{bad")
        rep = check_data_root(tmp_path)
        assert not rep.ok and "bad JSON" in rep.to_text()
