from __future__ import annotations

import numpy as np
import pytest
import torch

from evo_toolkit.data.collate import collate_samples
from evo_toolkit.events import Events
from evo_toolkit.utils.errors import ShapeError


def _sample(i: int, rng: torch.Generator) -> dict:
    return {
        "voxel_t1": torch.randn(3, 4, 5, generator=rng),
        "flow_valid": torch.rand(4, 5, generator=rng) > 0.5,
        "T_prev_curr": torch.eye(4, dtype=torch.float64) * (i + 1),
        "intrinsics": np.array([1.0, 2.0, 3.0, 4.0], np.float32),
        "dt_us": 50_000,
        "timestamp_us": 49_599_300_523_000 + i,  # beyond float32/int32: must stay exact
        "index": i,
        "sequence": f"seq_{i}",
        "weight": 0.5 * i,
        "flag": i % 2 == 0,
    }


class TestCollate:
    def test_smoke_and_cardinality(self, rng):
        batch = collate_samples([_sample(i, rng) for i in range(3)])
        assert batch["voxel_t1"].shape == (3, 3, 4, 5) and batch["voxel_t1"].dtype == torch.float32
        assert batch["flow_valid"].shape == (3, 4, 5) and batch["flow_valid"].dtype == torch.bool
        assert batch["T_prev_curr"].shape == (3, 4, 4) and batch["T_prev_curr"].dtype == torch.float64
        assert batch["intrinsics"].shape == (3, 4) and isinstance(batch["intrinsics"], torch.Tensor)
        assert batch["dt_us"].dtype == torch.int64 and batch["dt_us"].tolist() == [50_000] * 3
        assert batch["timestamp_us"].tolist() == [49_599_300_523_000 + i for i in range(3)]
        assert batch["index"].tolist() == [0, 1, 2]
        assert batch["sequence"] == ["seq_0", "seq_1", "seq_2"]
        assert batch["weight"].dtype == torch.float64 and batch["weight"].tolist() == [0.0, 0.5, 1.0]
        assert batch["flag"].dtype == torch.bool and batch["flag"].tolist() == [True, False, True]

    def test_feature_values_and_order(self, rng):
        samples = [_sample(i, rng) for i in range(2)]
        batch = collate_samples(samples)
        for i, s in enumerate(samples):
            assert torch.equal(batch["voxel_t1"][i], s["voxel_t1"])
            assert torch.equal(batch["T_prev_curr"][i], s["T_prev_curr"])
        assert list(batch) == list(samples[0])

    def test_feature_optional_keys_and_other_objects(self, rng):
        # a key absent from all samples stays absent; objects (Events windows) become lists
        ev = Events.from_numpy([0], [0], [10], [1], 2, 2)
        samples = [{"flow": torch.zeros(2, 2, 2), "events": ev}, {"flow": torch.ones(2, 2, 2), "events": ev}]
        batch = collate_samples(samples)
        assert set(batch) == {"flow", "events"} and batch["events"] == [ev, ev]
        assert "event_mask" not in batch

    def test_feature_mixed_int_float(self):
        assert collate_samples([{"a": 1}, {"a": 2.5}])["a"].tolist() == [1.0, 2.5]

    def test_exception(self, rng):
        with pytest.raises(ValueError, match="empty batch"):
            collate_samples([])
        a, b = _sample(0, rng), _sample(1, rng)
        del b["flow_valid"]
        b["extra"] = 1
        with pytest.raises(ValueError, match=r"missing \['flow_valid'\], extra \['extra'\]"):
            collate_samples([a, b])
        with pytest.raises(ShapeError, match="'voxel_t1' has different shapes"):
            collate_samples([{"voxel_t1": torch.zeros(3, 4, 5)}, {"voxel_t1": torch.zeros(3, 4, 6)}])
        with pytest.raises(TypeError, match="different dtypes"):
            collate_samples([{"x": torch.zeros(2)}, {"x": torch.zeros(2, dtype=torch.float64)}])
        with pytest.raises(TypeError, match="None"):
            collate_samples([{"flow": None}, {"flow": None}])
        with pytest.raises(TypeError, match="sample 1"):
            collate_samples([{"flow": torch.zeros(2)}, {"flow": 3}])
        with pytest.raises(TypeError, match="mixes types"):
            collate_samples([{"a": 1}, {"a": "x"}])
        with pytest.raises(TypeError, match="expected a dict"):
            collate_samples([[1, 2]])  # type: ignore[list-item]

    def test_dataloader(self, rng):
        from torch.utils.data import DataLoader

        data = [_sample(i, rng) for i in range(5)]
        batches = list(DataLoader(data, batch_size=2, collate_fn=collate_samples))
        assert [len(b["sequence"]) for b in batches] == [2, 2, 1]
        assert batches[2]["index"].tolist() == [4]
