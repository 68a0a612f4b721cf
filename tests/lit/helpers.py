"""In-memory sample-dict datasets for Lightning-module tests (no rendering, no files)."""

from __future__ import annotations

import torch
from torch.utils.data import DataLoader, Dataset

from evo_toolkit.data.collate import collate_samples


class RandomSamples(Dataset):
    """``n`` random samples in the team's sample-dict format: one sequence moving forward 0.1 m a step."""

    def __init__(
        self, n: int = 4, height: int = 128, width: int = 128, bins: int = 15, seed: int = 0
    ) -> None:
        g = torch.Generator().manual_seed(seed)
        self.items = []
        T = torch.eye(4, dtype=torch.float64)
        for i in range(n):
            step = torch.eye(4, dtype=torch.float64)
            step[:3, 3] = torch.tensor([0.01 * i, 0.0, 0.1], dtype=torch.float64)
            T = T @ step
            self.items.append(
                {
                    "voxel_t0": torch.randn(bins, height, width, generator=g),
                    "voxel_t1": torch.randn(bins, height, width, generator=g),
                    "histogram": torch.rand(2, height, width, generator=g) * 3,
                    "flow": torch.randn(2, height, width, generator=g),
                    "flow_valid": torch.rand(height, width, generator=g) > 0.2,
                    "intrinsics": torch.tensor([width / 2, width / 2, width / 2, height / 2]),
                    "T_prev_curr": step,
                    "T_world_cam": T.clone(),
                    "dt_us": 50_000,
                    "t0_us": 50_000 * (i + 1),
                    "timestamp_us": 50_000 * (i + 2),
                    "sequence": "rand",
                    "index": i + 1,
                }
            )

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        return self.items[i]


def loader(n: int = 4, batch_size: int = 2, **kw) -> DataLoader:
    return DataLoader(RandomSamples(n, **kw), batch_size=batch_size, collate_fn=collate_samples)
