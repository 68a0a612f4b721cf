from __future__ import annotations

import pytest
import torch

from evo_toolkit.metrics import (
    AngularError,
    EndPointError,
    FlowOutlierPercentage,
    MVSECOutlier,
    NPixelAccuracy,
)
from evo_toolkit.metrics.functional import (
    angular_error,
    end_point_error,
    mvsec_outlier_percentage,
    n_pixel_accuracy,
    outlier_percentage,
)


@pytest.fixture
def batches(rng):
    out = []
    for _ in range(3):
        pred = torch.randn(2, 2, 8, 9, generator=rng) * 4
        gt = torch.randn(2, 2, 8, 9, generator=rng) * 4
        gt[:, :, :2] = 0.0  # some zero-GT rows for the MVSEC rule
        valid = torch.rand(2, 8, 9, generator=rng) > 0.3
        ev = torch.rand(2, 8, 9, generator=rng) > 0.2
        out.append((pred, gt, valid, ev))
    return out


def _cat(batches):
    return [torch.cat(x) for x in zip(*batches)]


class TestFlowMetrics:
    def test_class_equals_functional_and_batching(self, batches, device):
        pred, gt, valid, ev = _cat(batches)
        cases = [
            (EndPointError(), lambda p, g, v, e: end_point_error(p, g, v)),
            (
                EndPointError(reduction="samples"),
                lambda p, g, v, e: end_point_error(p, g, v, reduction="samples"),
            ),
            (AngularError(), lambda p, g, v, e: angular_error(p, g, v)),
            (MVSECOutlier(), lambda p, g, v, e: mvsec_outlier_percentage(p, g, v, e)),
        ]
        for metric, fn in cases:
            metric = metric.to(device)
            for p, g, v, e in batches:
                metric.update(
                    p.to(device),
                    g.to(device),
                    v.to(device),
                    e.to(device) if isinstance(metric, MVSECOutlier) else None,
                )
            expected = float(fn(pred.double(), gt.double(), valid, ev))
            assert float(metric.compute()) == pytest.approx(expected, rel=1e-6), type(metric).__name__
            metric.reset()
            metric.update(
                pred.to(device),
                gt.to(device),
                valid.to(device),
                ev.to(device) if isinstance(metric, MVSECOutlier) else None,
            )
            assert float(metric.compute()) == pytest.approx(expected, rel=1e-6)

    def test_dict_metrics(self, batches):
        pred, gt, valid, _ = _cat(batches)
        acc, npe = NPixelAccuracy(), FlowOutlierPercentage()
        for p, g, v, _ in batches:
            acc.update(p, g, v)
            npe.update(p, g, v)
        a, o = acc.compute(), npe.compute()
        assert acc.keys == ("acc_1px", "acc_3px", "acc_5px") and tuple(a) == acc.keys
        assert npe.keys == ("npe1", "npe2", "npe3") and tuple(o) == npe.keys
        for n in (1, 3, 5):
            assert float(a[f"acc_{n}px"]) == pytest.approx(
                float(n_pixel_accuracy(pred, gt, valid, n)), rel=1e-6
            )
        for n in (1, 2, 3):
            assert float(o[f"npe{n}"]) == pytest.approx(
                float(outlier_percentage(pred, gt, valid, n)), rel=1e-6
            )
        assert NPixelAccuracy(thresholds=(0.5,)).keys == ("acc_0.5px",)

    def test_reset(self, batches):
        m = EndPointError()
        p, g, v, _ = batches[0]
        m.update(p, g, v)
        first = float(m.compute())
        m.update(p * 10, g, v)
        assert float(m.compute()) != pytest.approx(first)
        m.reset()
        m.update(p, g, v)
        assert float(m.compute()) == pytest.approx(first)
        assert int(m.count) == int(v.sum())

    def test_not_a_mean_of_batch_means(self):
        # batch 1: one valid pixel with epe 1; batch 2: three valid pixels with epe 3 -> pooled 2.5 (not 2.0)
        m = EndPointError()
        g = torch.zeros(1, 2, 2, 2)
        p1 = g.clone()
        p1[0, 0] = 1.0
        v1 = torch.tensor([[[True, False], [False, False]]])
        p2 = g.clone()
        p2[0, 0] = 3.0
        v2 = torch.tensor([[[True, True], [True, False]]])
        m.update(p1, g, v1)
        m.update(p2, g, v2)
        assert float(m.compute()) == pytest.approx(2.5)

    def test_exception(self, batches):
        p, g, v, _ = batches[0]
        with pytest.raises(ValueError, match="event_mask"):
            EndPointError(use_event_mask=True).update(p, g, v)
        with pytest.raises(ValueError, match="reduction"):
            EndPointError(reduction="batch")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="thresholds"):
            NPixelAccuracy(thresholds=())
        with pytest.raises(ValueError, match="thresholds"):
            FlowOutlierPercentage(thresholds=(0, 1))

    def test_keys(self):
        assert EndPointError().key == "epe"
        assert MVSECOutlier().key == "outlier_mvsec_pct"
        assert AngularError().key == "ae_deg"


def test_two_ranks_merge_equals_one_pass(batches):
    pred, gt, valid, ev = _cat(batches)
    for cls in (EndPointError, NPixelAccuracy, FlowOutlierPercentage, MVSECOutlier, AngularError):
        one, r0, r1 = cls(), cls(), cls()
        one.update(pred, gt, valid, ev)
        r0.update(*batches[0])
        for b in batches[1:]:
            r1.update(*b)
        r0.merge_state(r1)
        a, b = one.compute(), r0.compute()
        if isinstance(a, dict):
            for k in a:
                assert float(b[k]) == pytest.approx(float(a[k]), rel=1e-6)
        else:
            assert float(b) == pytest.approx(float(a), rel=1e-6)


def _ddp_worker(rank, world, port, path):
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    g = torch.Generator().manual_seed(0)
    pred = torch.randn(4, 2, 5, 6, generator=g)
    gt = torch.randn(4, 2, 5, 6, generator=g)
    valid = torch.rand(4, 5, 6, generator=g) > 0.4
    m = EndPointError()
    m.update(pred[rank::world], gt[rank::world], valid[rank::world])
    value = float(m.compute())
    if rank == 0:
        torch.save({"ddp": value, "one": float(end_point_error(pred, gt, valid))}, path)
    dist.destroy_process_group()


@pytest.mark.slow
def test_ddp_gloo_two_processes(tmp_path):
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = tmp_path / "out.pt"
    mp.spawn(_ddp_worker, args=(2, port, str(path)), nprocs=2, join=True)
    out = torch.load(path, map_location="cpu", weights_only=True)
    assert out["ddp"] == pytest.approx(out["one"], rel=1e-6)


def test_samples_reduction_of_every_class():
    # reduction="samples": the mean over samples of each sample's own value, empty samples skipped,
    # whatever the batching
    from evo_toolkit.metrics import AngularError, FlowOutlierPercentage, MVSECOutlier, NPixelAccuracy

    g = torch.Generator().manual_seed(5)
    pred, gt = torch.randn(5, 2, 6, 7, generator=g) * 4, torch.randn(5, 2, 6, 7, generator=g) * 4
    valid = torch.rand(5, 6, 7, generator=g) > 0.3
    valid[2] = False  # a sample without evaluated pixels
    makers = (
        lambda r: EndPointError(reduction=r),
        lambda r: AngularError(reduction=r),
        lambda r: MVSECOutlier(reduction=r),
        lambda r: NPixelAccuracy((1, 3), reduction=r),
        lambda r: FlowOutlierPercentage((1, 2), reduction=r),
    )
    for make in makers:
        batched = make("samples")
        batched.update(pred[:3], gt[:3], valid[:3])
        batched.update(pred[3:], gt[3:], valid[3:])
        singles = []
        for b in (0, 1, 3, 4):
            m = make("pixels")
            m.update(pred[b : b + 1], gt[b : b + 1], valid[b : b + 1])
            singles.append(m.compute())
        got = batched.compute()
        if isinstance(got, dict):
            for k in got:
                want = sum(float(s[k]) for s in singles) / len(singles)
                assert float(got[k]) == pytest.approx(want, rel=1e-6), k
        else:
            assert float(got) == pytest.approx(sum(float(s) for s in singles) / len(singles), rel=1e-6)
    with pytest.raises(ValueError, match="reduction"):
        AngularError(reduction="frames")
