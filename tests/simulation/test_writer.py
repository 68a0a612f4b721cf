"""Dataset writer: folder layout, resume after a crash (identical events), reuse, Trainer.predict sharding."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evo_toolkit.events.h5 import read_events
from evo_toolkit.formats import tartanair as tfmt
from evo_toolkit.simulation import sequence as sequence_mod
from evo_toolkit.simulation.sequence import SequenceSpec
from evo_toolkit.simulation.writer import (
    SimulatorSettings,
    make_sequence_specs,
    read_meta,
    sequence_spec_options,
    simulate_dataset,
    write_sequence,
)
from evo_toolkit.utils.errors import EvoToolkitError

SPEC = SequenceSpec("tiny", 3, height=24, width=32, duration_s=0.06, speed="fast", gt_rate_hz=50.0)
SETTINGS = SimulatorSettings(frames_per_segment=10, compression=None)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    summary = write_sequence(SPEC, root, SETTINGS, progress=False)
    return root, summary


class TestWriteSequence:
    def test_layout_and_meta(self, written):
        root, summary = written
        seq = root / "tiny"
        n = summary["num_frames"]
        assert n == 4 and not summary["skipped"]  # 0, 20, 40, 60 ms: both ends included
        assert sorted(p.name for p in (seq / "image_lcam_front").iterdir()) == [
            tfmt.image_name(i) for i in range(n)
        ]
        assert len(list((seq / "depth_lcam_front").iterdir())) == n
        assert len(list((seq / "flow_lcam_front").iterdir())) == n - 1
        assert tfmt.read_poses(seq / "pose_lcam_front.txt").shape == (n, 4, 4)
        assert tfmt.read_timestamps(seq / "timestamps_lcam_front.txt").tolist() == [0, 20_000, 40_000, 60_000]
        meta = read_meta(seq)
        assert meta["complete"] and meta["spec"] == SPEC.to_dict() and meta["settings"] == SETTINGS.to_dict()
        assert 0.15 <= meta["simulator"]["cp"] <= 1.0 and 0.15 <= meta["simulator"]["cn"] <= 1.0
        assert not (root / ".tiny.partial").exists() and not (seq / "_sim").exists()
        ev = read_events(seq / "events_lcam_front" / "events.h5")
        assert len(ev) == meta["num_events"] > 0
        assert (ev.height, ev.width) == (24, 32)
        assert np.all(np.diff(ev.t.numpy()) >= 0) and ev.t[-1] <= 60_000

    def test_thresholds_reproducible(self):
        assert SETTINGS.thresholds(3) == SETTINGS.thresholds(3)
        assert SETTINGS.thresholds(3) != SETTINGS.thresholds(4)
        assert SimulatorSettings(cp=0.3, cn=0.35).thresholds(3) == (0.3, 0.35)

    def test_reuse_and_conflict(self, written):
        root, _ = written
        again = write_sequence(SPEC, root, SETTINGS, progress=False)
        assert again["skipped"]
        other = SimulatorSettings(frames_per_segment=10, compression=None, refractory_us=0)
        with pytest.raises(EvoToolkitError, match="overwrite"):
            write_sequence(SPEC, root, other, progress=False)

    def test_resume_after_crash_gives_identical_events(self, written, tmp_path, monkeypatch):
        root, _ = written
        reference = read_events(root / "tiny" / "events_lcam_front" / "events.h5")
        original = sequence_mod.SequenceRenderer.render_images
        calls = {"n": 0}

        def crash_after_two(self, ts):  # the third event segment dies (frame captures pass through)
            calls["n"] += len(ts) == SETTINGS.frames_per_segment
            if calls["n"] > 2:
                raise KeyboardInterrupt("simulated kill")
            return original(self, ts)

        monkeypatch.setattr(sequence_mod.SequenceRenderer, "render_images", crash_after_two)
        with pytest.raises(KeyboardInterrupt):
            write_sequence(SPEC, tmp_path, SETTINGS, progress=False)
        seq = tmp_path / "tiny"
        partial = tmp_path / ".tiny.partial"
        assert not seq.exists(), "an unfinished sequence must not appear under its real name"
        assert (partial / "_sim" / "state.pt").is_file()
        assert not (partial / "events_lcam_front" / "events.h5").exists()
        monkeypatch.setattr(sequence_mod.SequenceRenderer, "render_images", original)
        write_sequence(SPEC, tmp_path, SETTINGS, progress=False)
        resumed = read_events(seq / "events_lcam_front" / "events.h5")
        for field in ("x", "y", "t", "p"):
            np.testing.assert_array_equal(getattr(resumed, field).numpy(), getattr(reference, field).numpy())

    def test_settings_validation(self):
        with pytest.raises(ValueError, match="both cp and cn"):
            SimulatorSettings(cp=0.2)
        with pytest.raises(ValueError, match="contrast_low"):
            SimulatorSettings(contrast_low=0.5, contrast_high=0.2)
        with pytest.raises(ValueError, match="unknown keys"):
            SimulatorSettings.from_dict({"cp_range": 1})

    def test_simulator_takes_the_settings(self):
        settings = SimulatorSettings(
            refractory_us=250,
            log_eps=0.01,
            threshold_sigma=0.02,
            shot_noise_rate_hz=0.5,
            hot_pixel_fraction=0.001,
            leak_rate_hz=0.1,
        )
        sim = settings.simulator(0.2, 0.3, seed=4)
        assert (sim.cp, sim.cn, sim.seed) == (0.2, 0.3, 4)
        assert (sim.refractory_us, sim.log_eps, sim.threshold_sigma) == (250, 0.01, 0.02)
        assert (sim.shot_noise_rate_hz, sim.hot_pixel_fraction, sim.leak_rate_hz) == (0.5, 0.001, 0.1)


class TestSimulateDataset:
    def test_specs(self):
        specs = make_sequence_specs(4, seed=1, duration_s=0.5, height=24, width=32)
        assert [s.speed for s in specs] == ["slow", "fast", "aggressive", "slow"]
        assert [s.lighting for s in specs] == ["bright", "dim", "low_light", "flicker"]
        assert len({s.seed for s in specs}) == 4
        combos = {(s.speed, s.lighting) for s in make_sequence_specs(15)}
        assert len(combos) == 15
        with pytest.raises(ValueError):
            make_sequence_specs(0)

    def test_spec_options(self):
        spec = {"seed": 1, "duration_s": 0.5, "height": 24, "width": 32}
        hparams = {**spec, "num_bins": 15, "refractory_us": 0, "num_sequences": 9}
        assert sequence_spec_options(hparams) == spec
        specs = make_sequence_specs(2, **sequence_spec_options(hparams))
        assert [(s.height, s.width, s.duration_s) for s in specs] == [(24, 32, 0.5)] * 2
        assert sequence_spec_options({"prefix": "val"}) == {"prefix": "val"}

    def test_trainer_predict_writes_index(self, tmp_path):
        specs = make_sequence_specs(2, seed=5, duration_s=0.04, height=16, width=24, gt_rate_hz=50.0)
        rows = simulate_dataset(specs, tmp_path, SETTINGS, progress=False)
        assert sorted(r["name"] for r in rows) == sorted(s.name for s in specs)
        index = json.loads((tmp_path / "index.json").read_text())
        assert [r["name"] for r in index["sequences"]] == sorted(s.name for s in specs)
        assert all((tmp_path / s.name / "meta.json").is_file() for s in specs)
        again = simulate_dataset(specs, tmp_path, SETTINGS, progress=False)
        assert all(r["skipped"] for r in again)


def test_ground_truth_only_sequence(tmp_path):
    from evo_toolkit.data.datasets.tartanair import TartanAirV2

    settings = SimulatorSettings(frames_per_segment=10, simulate_events=False)
    summary = write_sequence(SPEC, tmp_path, settings, progress=False)
    seq = tmp_path / "tiny"
    assert summary["num_events"] == 0 and summary["events_file"] is None
    assert not (seq / "events_lcam_front").exists() and (seq / "flow_lcam_front").is_dir()
    ds = TartanAirV2(tmp_path, include_events=False)
    sample = ds[0]
    assert "voxel_t0" not in sample and "event_mask" not in sample
    assert {"flow", "flow_valid", "T_prev_curr", "intrinsics"} <= set(sample)
    with pytest.raises(FileNotFoundError, match="event file"):
        TartanAirV2(tmp_path)  # events are the default: a clear error, not a silent empty grid
    # settings stored before a field existed still match (defaults fill the gap)
    assert write_sequence(SPEC, tmp_path, settings, progress=False)["skipped"]
