from __future__ import annotations

import numpy as np
import pytest
import torch

from evo_toolkit.metrics import AbsoluteTrajectoryError, MeanPositionError, NormalizedAPE, RelativePoseError
from evo_toolkit.metrics.functional import (
    absolute_trajectory_error,
    mean_position_error,
    normalized_ape,
    relative_pose_error,
)
from evo_toolkit.trajectory import Trajectory, associate
from trajectory.helpers import make_traj, noisy_copy, random_poses, sim3_copy


@pytest.fixture
def sequences():
    rng = np.random.default_rng(11)
    out = []
    for n in (60, 45):
        Q = random_poses(rng, n)
        P, _ = sim3_copy(rng, noisy_copy(rng, Q, sigma_t=0.03), scale=0.8)
        out.append((make_traj(P), make_traj(Q)))
    return out


def _metrics():
    return [
        (AbsoluteTrajectoryError(alignment="sim3"), lambda e, r: absolute_trajectory_error(e, r, "sim3")),
        (AbsoluteTrajectoryError(alignment="se3"), lambda e, r: absolute_trajectory_error(e, r, "se3")),
        (
            MeanPositionError(delta=3, alignment="sim3"),
            lambda e, r: mean_position_error(e, r, 3, alignment="sim3"),
        ),
        (NormalizedAPE(alignment="sim3"), lambda e, r: normalized_ape(e, r, "sim3")),
    ]


class TestTrajectoryMetrics:
    def test_class_equals_functional_mean_over_sequences(self, sequences, device):
        for metric, fn in _metrics():
            metric = metric.to(device)
            for k, (e, r) in enumerate(sequences):
                metric.update(e, r, sequence=k)
            expected = np.mean([fn(e, r) for e, r in sequences])
            assert float(metric.compute()) == pytest.approx(expected, rel=1e-12), metric.key
            per = metric.compute_per_sequence()
            assert sorted(per) == [0, 1]

    def test_chunked_unordered_updates_equal_one_pass(self, sequences):
        (e, r), _ = sequences
        one = AbsoluteTrajectoryError(alignment="sim3")
        one.update(e, r)
        chunked = AbsoluteTrajectoryError(alignment="sim3")
        for sl in (slice(40, 60), slice(0, 20), slice(20, 40)):
            chunked.update(e[sl], r[sl], sequence="seq_a")
        chunked.update(e[10:15], r[10:15], sequence="seq_a")  # duplicated rows (sampler padding) kept once
        assert float(chunked.compute()) == pytest.approx(float(one.compute()), rel=1e-12)
        assert list(chunked.compute_per_sequence()) == ["seq_a"]

    def test_rpe_dict(self, sequences):
        m = RelativePoseError(delta=2, unit="frames")
        for k, (e, r) in enumerate(sequences):
            m.update(e, r, sequence=k)
        out = m.compute()
        assert m.key == "rpe_d2f"
        exp = [relative_pose_error(e, r, delta=2) for e, r in sequences]
        assert float(out["rpe_d2f_trans_rmse_m"]) == pytest.approx(np.mean([x["trans"]["rmse"] for x in exp]))
        assert float(out["rpe_d2f_rot_median_deg"]) == pytest.approx(
            np.mean([x["rot"]["median"] for x in exp])
        )
        assert len(out) == 12

    def test_association_step(self, sequences):
        (e, r), _ = sequences
        shifted = Trajectory(e.timestamps_us + 2_000, e.poses)
        strict = AbsoluteTrajectoryError(alignment="sim3")
        strict.update(shifted, r)
        with pytest.raises(ValueError, match="associate"):
            strict.compute()
        loose = AbsoluteTrajectoryError(alignment="sim3", max_diff_us=5_000)
        loose.update(shifted, r)
        ea, ra = associate(shifted, r, max_diff_us=5_000)
        assert float(loose.compute()) == pytest.approx(absolute_trajectory_error(ea, ra, "sim3"))
        off = AbsoluteTrajectoryError(alignment="sim3", max_diff_us=0, offset_us=-2_000)
        off.update(shifted, r)
        assert float(off.compute()) == pytest.approx(absolute_trajectory_error(e, r, "sim3"))

    def test_reset(self, sequences):
        m = AbsoluteTrajectoryError()
        (e, r), (e2, r2) = sequences
        m.update(e, r)
        m.update(e2, r2, sequence=1)
        m.reset()
        m.update(e, r)
        assert float(m.compute()) == pytest.approx(absolute_trajectory_error(e, r, "se3"))
        m.reset()
        with (
            pytest.warns(UserWarning, match="before the ``update``"),
            pytest.raises(ValueError, match="before any"),
        ):
            m.compute()

    def test_two_ranks_merge_equals_one_pass(self, sequences):
        # the dist_reduce_fx="cat" reductions, as DDP applies them, via torchmetrics' merge_state
        (e, r), (e2, r2) = sequences
        one = RelativePoseError(delta=1.0, unit="meters")
        one.update(e, r, sequence=0)
        one.update(e2, r2, sequence=1)
        rank0, rank1 = (
            RelativePoseError(delta=1.0, unit="meters"),
            RelativePoseError(delta=1.0, unit="meters"),
        )
        rank0.update(e[:30], r[:30], sequence=0)
        rank1.update(e[30:], r[30:], sequence=0)
        rank1.update(e2, r2, sequence=1)
        rank0.merge_state(rank1)
        a, b = one.compute(), rank0.compute()
        for k in a:
            assert float(b[k]) == pytest.approx(float(a[k]), rel=1e-12), k

    def test_sim3_copy(self):
        rng = np.random.default_rng(12)
        Q = random_poses(rng, 50)
        P, _ = sim3_copy(rng, Q, scale=3.0)
        sim3, se3 = AbsoluteTrajectoryError(alignment="sim3"), AbsoluteTrajectoryError(alignment="se3")
        for m in (sim3, se3):
            m.update(make_traj(P), make_traj(Q))
        assert float(sim3.compute()) < 1e-9 < float(se3.compute())

    def test_keys_and_exceptions(self):
        assert AbsoluteTrajectoryError(alignment="sim3").key == "ate_sim3_m"
        assert AbsoluteTrajectoryError(alignment="se3", align_first_n=10).key == "ate_se3_first10_m"
        assert MeanPositionError(delta=10, all_pairs=True, alignment="sim3").key == "mpe_d10_all_sim3_pct"
        assert RelativePoseError(delta=1.5, unit="meters", alignment="sim3").key == "rpe_d1.5m_sim3"
        assert NormalizedAPE(alignment="se3_first_5s").key == "nape_se3_first_5s_pct"
        with pytest.raises(ValueError):
            AbsoluteTrajectoryError(alignment="bogus")  # type: ignore[arg-type]
        with pytest.raises(ValueError):
            RelativePoseError(unit="seconds")  # type: ignore[arg-type]
        with pytest.raises(ValueError):
            MeanPositionError(delta=0)
        with pytest.raises(ValueError):
            AbsoluteTrajectoryError(max_diff_us=-1)
        with pytest.raises(TypeError, match="Trajectory"):
            AbsoluteTrajectoryError().update(torch.eye(4)[None], torch.eye(4)[None])
