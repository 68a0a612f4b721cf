from __future__ import annotations

import pytest
import torch

from evo_toolkit.simulation.frame_camera import (
    FrameCamera,
    add_sensor_noise,
    exposure_times_us,
    motion_blur,
    quantize,
)
from evo_toolkit.utils.errors import ShapeError
from evo_toolkit.utils.seeding import make_generator


class TestFrameCamera:
    def test_smoke(self, device: torch.device) -> None:
        cam = FrameCamera(exposure_us=4000, exposure_samples=4, seed=1)
        frame = cam.capture(lambda ts: torch.full((len(ts), 6, 8), 0.5, device=device), 10_000)
        assert frame.dtype == torch.uint8 and frame.shape == (6, 8) and frame.device.type == device.type

    def test_cardinality(self) -> None:
        assert exposure_times_us(1000, 4000, 4).tolist() == [-500, 500, 1500, 2500]
        assert exposure_times_us(1000, 0, 1).tolist() == [1000]
        assert motion_blur(torch.rand(3, 4, 5)).shape == (4, 5)
        assert quantize(torch.rand(4, 5), 12).dtype == torch.int32

    def test_exception(self) -> None:
        with pytest.raises(ValueError):
            FrameCamera(exposure_samples=0)
        with pytest.raises(ValueError):
            FrameCamera(bits=20)
        with pytest.raises(ValueError):
            exposure_times_us(0, -1, 2)
        with pytest.raises(ShapeError):
            motion_blur(torch.rand(4, 5))
        with pytest.raises(ValueError):
            add_sensor_noise(torch.rand(4, 5), full_well_e=0.0)

    def test_feature_noise_statistics(self) -> None:
        img = torch.full((200, 200), 0.5, dtype=torch.float64)
        fw, rn = 1000.0, 5.0
        out = add_sensor_noise(img, full_well_e=fw, read_noise_e=rn, generator=make_generator(0))
        var = (0.5 * fw + rn**2) / fw**2
        assert abs(float(out.mean()) - 0.5) < 0.002
        assert 0.9 * var < float(out.var()) < 1.1 * var
        # clipping and gain
        bright = add_sensor_noise(torch.ones(50, 50), gain=2.0, generator=make_generator(1))
        assert float(bright.max()) == 1.0 and float(bright.min()) >= 0.0
        # quantisation levels
        q = quantize(torch.tensor([0.0, 0.5, 1.0, 1.5, -1.0]))
        assert q.tolist() == [0, 128, 255, 255, 0]

    def test_feature_blur_and_determinism(self) -> None:
        cam = FrameCamera(exposure_us=10_000, exposure_samples=5, noise=False)

        # a bright bar moving 1 px per ms: a 10 ms exposure smears it over 10 px
        def renders(ts: torch.Tensor) -> torch.Tensor:
            out = torch.zeros(len(ts), 1, 40)
            for i, t in enumerate(ts.tolist()):
                out[i, 0, 10 + t // 1000] = 1.0
            return out

        frame = cam.capture(renders, 10_000)
        assert int((frame > 0).sum()) == 5
        assert int(frame.max()) == round(255 / 5)
        noisy = FrameCamera(seed=3)
        img = lambda ts: torch.full((len(ts), 8, 8), 0.3)  # noqa: E731
        assert torch.equal(noisy.capture(img, 50_000), noisy.capture(img, 50_000))
        assert not torch.equal(noisy.capture(img, 50_000), noisy.capture(img, 100_000))
