from __future__ import annotations

import math

import pytest
import torch

from evo_toolkit.data.augment import (
    CenterCrop,
    Compose,
    RandomCrop,
    RandomHorizontalFlip,
    RandomVerticalFlip,
    crop_sample,
    hflip_sample,
    vflip_sample,
)
from evo_toolkit.utils.errors import ShapeError

H, W, B = 6, 10, 3


def _rot(axis: str, a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    R = {"x": [[1, 0, 0], [0, c, -s], [0, s, c]], "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
         "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]]}[axis]
    return torch.tensor(R, dtype=torch.float64)


def _pose(rx: float, ry: float, t: list[float]) -> torch.Tensor:
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = _rot("x", rx) @ _rot("y", ry)
    T[:3, 3] = torch.tensor(t, dtype=torch.float64)
    return T


def _sample(rng: torch.Generator, device: torch.device | str = "cpu") -> dict:
    Tw0 = _pose(0.1, -0.2, [0.5, 0.1, -0.3])
    Tw1 = _pose(0.15, 0.05, [0.6, 0.2, 0.1])
    s = {
        "voxel_t0": torch.randn(B, H, W, generator=rng),
        "voxel_t1": torch.randn(B, H, W, generator=rng),
        "flow": torch.randn(2, H, W, generator=rng) * 3,
        "flow_valid": torch.rand(H, W, generator=rng) > 0.2,
        "event_mask": torch.rand(H, W, generator=rng) > 0.5,
        "T_world_cam": Tw1,
        "T_prev_curr": torch.linalg.inv(Tw0) @ Tw1,
        "intrinsics": torch.tensor([5.0, 5.5, 4.3, 2.7]),
        "dt_us": 50_000,
        "sequence": "seq",
        "index": 3,
    }
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in s.items()}


def _project(K: torch.Tensor, P: torch.Tensor) -> torch.Tensor:
    fx, fy, cx, cy = K.double().tolist()
    return torch.stack([fx * P[..., 0] / P[..., 2] + cx, fy * P[..., 1] / P[..., 2] + cy], dim=-1)


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], torch.Tensor):
            torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-12)
        else:
            assert a[k] == b[k]


class TestFlips:
    @pytest.mark.parametrize("flip", [hflip_sample, vflip_sample])
    def test_smoke_twice_is_identity(self, flip, rng, device):
        s = _sample(rng, device)
        _assert_same(flip(flip(s)), s)

    def test_cardinality(self, rng):
        s = _sample(rng)
        for out in (hflip_sample(s), vflip_sample(s)):
            for k, v in s.items():
                if isinstance(v, torch.Tensor):
                    assert out[k].shape == v.shape and out[k].dtype == v.dtype
            assert out["dt_us"] == s["dt_us"] and out["sequence"] == "seq"

    def test_feature_no_mutation(self, rng):
        s = _sample(rng)
        copy = {k: v.clone() if isinstance(v, torch.Tensor) else v for k, v in s.items()}
        for op in (hflip_sample, vflip_sample, lambda x: crop_sample(x, 1, 2, 3, 4)):
            op(s)
        _assert_same(s, copy)

    def test_feature_values(self, rng):
        s = _sample(rng)
        h = hflip_sample(s)
        assert torch.equal(h["voxel_t1"], s["voxel_t1"].flip(-1))
        assert torch.equal(h["flow"][0], -s["flow"][0].flip(-1))
        assert torch.equal(h["flow"][1], s["flow"][1].flip(-1))
        assert torch.equal(h["flow_valid"], s["flow_valid"].flip(-1))
        assert h["intrinsics"].tolist() == pytest.approx([5.0, 5.5, W - 1 - 4.3, 2.7])
        v = vflip_sample(s)
        assert torch.equal(v["event_mask"], s["event_mask"].flip(-2))
        assert torch.equal(v["flow"][1], -s["flow"][1].flip(-2))
        assert v["intrinsics"].tolist() == pytest.approx([5.0, 5.5, 4.3, H - 1 - 2.7])

    @pytest.mark.parametrize("axis", [0, 1])
    def test_feature_flow_sign_against_warped_pattern(self, axis, rng):
        # I1(p + flow(p)) = I0(p) for an injective integer flow (rows shift by u(y), or columns by v(x))
        i0 = torch.rand(H, W, generator=rng)
        i1 = torch.full((H, W), -1.0)
        flow = torch.zeros(2, H, W)
        valid = torch.zeros(H, W, dtype=torch.bool)
        for y in range(H):
            for x in range(W):
                u, v = ((y % 3) - 1, 0) if axis == 0 else (0, (x % 3) - 1)
                flow[0, y, x], flow[1, y, x] = u, v
                if 0 <= x + u < W and 0 <= y + v < H:
                    i1[y + v, x + u] = i0[y, x]
                    valid[y, x] = True
        s = {"voxel_t0": i0[None], "voxel_t1": i1[None], "flow": flow, "flow_valid": valid}
        f = (hflip_sample if axis == 0 else vflip_sample)(s)
        a, b, fl, val = f["voxel_t0"][0], f["voxel_t1"][0], f["flow"], f["flow_valid"]
        checked = 0
        for y in range(H):
            for x in range(W):
                if val[y, x]:
                    xx, yy = x + int(fl[0, y, x]), y + int(fl[1, y, x])
                    assert b[yy, xx] == a[y, x]
                    checked += 1
        assert checked == int(valid.sum()) > H * W // 2
        # without the sign change the check fails (the test can tell)
        if axis == 0:
            wrong = [(y, x) for y in range(H) for x in range(W)
                     if val[y, x] and 0 <= x - int(fl[0, y, x]) < W and fl[0, y, x] != 0
                     and b[y, x - int(fl[0, y, x])] != a[y, x]]
            assert wrong

    @pytest.mark.parametrize("flip", [hflip_sample, vflip_sample])
    def test_feature_geometry_consistent(self, flip, rng):
        # project 3-D points with the sample's K and T_prev_curr, flip, and project the mirrored points
        s = _sample(rng)
        s["voxel_t0"] = s["voxel_t0"].double()
        P0 = torch.tensor([[0.3, -0.2, 2.0], [-0.5, 0.4, 3.0], [0.1, 0.1, 1.5]], dtype=torch.float64)
        T = s["T_prev_curr"]
        P1 = (torch.linalg.inv(T)[:3, :3] @ P0.T).T + torch.linalg.inv(T)[:3, 3]  # points in camera t1
        p0, p1 = _project(s["intrinsics"], P0), _project(s["intrinsics"], P1)
        f = flip(s)
        m = torch.tensor([-1.0, 1.0, 1.0] if flip is hflip_sample else [1.0, -1.0, 1.0], dtype=torch.float64)
        Tf = f["T_prev_curr"]
        Q0 = P0 * m
        Q1 = (torch.linalg.inv(Tf)[:3, :3] @ Q0.T).T + torch.linalg.inv(Tf)[:3, 3]
        q0, q1 = _project(f["intrinsics"], Q0), _project(f["intrinsics"], Q1)
        if flip is hflip_sample:
            exp0 = torch.stack([(W - 1) - p0[:, 0], p0[:, 1]], 1)
            exp1 = torch.stack([(W - 1) - p1[:, 0], p1[:, 1]], 1)
        else:
            exp0 = torch.stack([p0[:, 0], (H - 1) - p0[:, 1]], 1)
            exp1 = torch.stack([p1[:, 0], (H - 1) - p1[:, 1]], 1)
        torch.testing.assert_close(q0, exp0, atol=1e-5, rtol=0)
        torch.testing.assert_close(q1, exp1, atol=1e-5, rtol=0)
        # still proper rigid motions, and the pose relation survives
        assert torch.det(Tf[:3, :3]) == pytest.approx(1.0)
        Tw1 = f["T_world_cam"]
        Tw0 = torch.linalg.inv(s["T_world_cam"] @ torch.linalg.inv(s["T_prev_curr"]))
        Tw0_f = flip({"T_world_cam": torch.linalg.inv(Tw0), "voxel_t0": s["voxel_t0"]})["T_world_cam"]
        torch.testing.assert_close(torch.linalg.inv(Tw0_f) @ Tw1, Tf)

    def test_random_flip_probability_and_seed(self, rng):
        s = _sample(rng)
        assert torch.equal(RandomHorizontalFlip(0.0)(s)["flow"], s["flow"])
        assert torch.equal(RandomHorizontalFlip(1.0)(s)["flow"], hflip_sample(s)["flow"])
        assert torch.equal(RandomVerticalFlip(1.0)(s)["flow"], vflip_sample(s)["flow"])

        def draws(seed):
            t = RandomHorizontalFlip(0.5, generator=torch.Generator().manual_seed(seed))
            return [bool(torch.equal(t(s)["flow"], s["flow"])) for _ in range(32)]

        a = draws(7)
        assert a == draws(7) and 4 < sum(a) < 28

    def test_exception(self, rng):
        with pytest.raises(ValueError, match="p must be"):
            RandomHorizontalFlip(1.5)
        with pytest.raises(ValueError, match="p must be"):
            RandomVerticalFlip(-0.1)
        s = _sample(rng)
        s["event_mask"] = torch.zeros(H + 1, W, dtype=torch.bool)
        with pytest.raises(ShapeError, match="disagree"):
            hflip_sample(s)
        with pytest.raises(ShapeError, match="spatial keys"):
            hflip_sample({"intrinsics": torch.zeros(4)})
        with pytest.raises(ShapeError, match=r"\(\.\.\., 2, H, W\)"):
            hflip_sample({"flow": torch.zeros(3, H, W)})


class TestCrops:
    def test_smoke(self, rng):
        s = _sample(rng)
        out = RandomCrop((4, 6), generator=torch.Generator().manual_seed(0))(s)
        assert out["voxel_t0"].shape == (B, 4, 6) and out["flow"].shape == (2, 4, 6)
        assert out["flow_valid"].shape == (4, 6) and out["event_mask"].shape == (4, 6)
        assert CenterCrop([H, W])(s)["flow"].shape == (2, H, W)

    def test_feature_consistent_window_and_intrinsics(self, rng):
        s = _sample(rng)
        top, left = 1, 3
        out = crop_sample(s, top, left, 4, 5)
        for k in ("voxel_t0", "voxel_t1", "flow", "flow_valid", "event_mask"):
            assert torch.equal(out[k], s[k][..., top:top + 4, left:left + 5])
        assert out["intrinsics"].tolist() == pytest.approx([5.0, 5.5, 4.3 - left, 2.7 - top])
        assert out["intrinsics"].dtype == torch.float32
        assert torch.equal(out["T_prev_curr"], s["T_prev_curr"])
        P = torch.tensor([[0.3, -0.2, 2.0]], dtype=torch.float64)
        shift = torch.tensor([left, top], dtype=torch.float64)
        torch.testing.assert_close(_project(out["intrinsics"], P), _project(s["intrinsics"], P) - shift)

    def test_feature_random_crop_covers_offsets_and_is_seeded(self, rng):
        s = {"flow": torch.arange(H * W, dtype=torch.float32).view(1, H, W).expand(2, H, W).clone()}

        def offsets(seed):
            t = RandomCrop((H - 2, W - 3), generator=torch.Generator().manual_seed(seed))
            res = []
            for _ in range(200):
                v = int(t(s)["flow"][1, 0, 0])
                res.append((v // W, v % W))
            return res

        o = offsets(1)
        assert o == offsets(1)
        assert set(o) == {(a, b) for a in range(3) for b in range(4)}  # every offset, bounds included

    def test_feature_center(self, rng):
        s = _sample(rng)
        out = CenterCrop((2, 4))(s)
        assert torch.equal(out["voxel_t1"], s["voxel_t1"][..., 2:4, 3:7])

    def test_exception(self, rng):
        s = _sample(rng)
        with pytest.raises(ShapeError, match="larger"):
            RandomCrop((H + 1, W))(s)
        with pytest.raises(ShapeError, match="larger"):
            CenterCrop((H, W + 1))(s)
        with pytest.raises(ValueError, match="height, width"):
            RandomCrop(4)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="positive"):
            CenterCrop((0, 3))
        with pytest.raises(ShapeError, match="does not fit"):
            crop_sample(s, 3, 0, 4, 4)


class TestCompose:
    def test_compose(self, rng):
        s = _sample(rng)
        t = Compose([RandomHorizontalFlip(1.0), CenterCrop((4, 8)), RandomVerticalFlip(1.0)])
        ref = vflip_sample(CenterCrop((4, 8))(hflip_sample(s)))
        _assert_same(t(s), ref)
        assert "RandomHorizontalFlip(p=1.0)" in repr(t)
        with pytest.raises(TypeError, match="not callable"):
            Compose([1])  # type: ignore[list-item]
