"""The event simulator: an ideal event camera driven by intensity frames (ESIM / vid2e semantics).

Model (Rebecq et al., "ESIM: an open event camera simulator", CoRL 2018; Gehrig et al., "Video to
events", CVPR 2020, whose ``esim_torch`` made the TartanAir events of the thesis and DEVO):

* Each pixel sees the **log intensity** ``L = ln(I + log_eps)``, with ``I = image / 255`` for uint8
  frames and ``I = image`` for float frames in ``[0, 1]``. No gamma removal (as vid2e).
* A per-pixel **reference level** is set by the first frame; the first frame emits nothing.
* Between two samples ``(t0, L0)`` and ``(t1, L1)`` the log intensity is **linear in time**. Every
  crossing of a level ``ref + k * C`` (``C = Cp`` upwards, ``C = Cn`` downwards) is its own event with
  polarity ``+1`` / ``-1`` and the interpolated crossing time; the reference moves to the last
  crossed level. The polarity is decided against the reference (esim_torch), which selects the same
  crossings as esim_py's frame-to-frame rule.
* **Refractory period** ``refractory_us``: a crossing at ``t`` is emitted only if the pixel has not
  emitted before or ``t - t_last >= refractory_us`` (esim_py's ``>=``; esim_torch uses ``>``). A
  dropped crossing still moves the reference (dropped, not postponed), as in both references. The
  test uses the emitted integer-µs timestamps; ``t_last`` carries over between steps.

Differences from the references, on purpose (see ``docs/simulator.md`` §4):

* Timestamps are integer **microseconds**. The crossing time is computed in float64 as an offset from
  the integer ``t0`` (``t0 + round(r * (t1 - t0))``, round half to even), so there is no float32
  timestamp rounding (esim_torch) however large ``t0`` is. The offset is clamped to ``[1, t1 - t0]``
  so that ``step`` returns exactly the events in ``(t0, t1]``: a crossing in the first half
  microsecond of an interval is put at ``t0 + 1``.
* No first-interval aliasing (esim_py), no "t == 0 means no event yet" sentinel (both), no dropping
  of events with ``t <= 0`` (esim_torch). "No event yet" is tracked separately.
* The number of crossings is ``n = floor(|L1 - ref| / C)`` in float64 (esim_torch in float32); the
  ``k``-th level is ``ref + k * (±C)`` (not accumulated).
* Events of one step are sorted by time with a **stable, documented tie order**: signal events
  first (row-major pixel order ``y * W + x``, then crossing order), then shot-noise events, then
  hot-pixel events, each in the order they were drawn. The references use unstable sorts.

Optional realism (all off by default, all seeded through one CPU ``torch.Generator`` whose state is
part of :meth:`EventSimulator.state_dict`, so a seed gives the same events on CPU and CUDA):

* ``threshold_sigma``: per-pixel threshold mismatch, ``Cp_map = max(Cp + sigma * N(0, 1),
  min_threshold)`` and independently for ``Cn`` (ESIM's ``sigma_cp``/``sigma_cn``), drawn at reset.
* ``shot_noise_rate_hz``: spurious events, a Poisson process per pixel with random polarity and
  uniform times in ``(t0, t1]``. They bypass the refractory period and do not move the reference.
* ``hot_pixel_fraction`` / ``hot_pixel_rate_hz``: a fixed random set of pixels (chosen at reset)
  emitting positive events as a Poisson process; like shot noise they do not touch the pixel state.
* ``leak_rate_hz``: the reference level leaks **down** by ``leak_rate_hz * Cp`` per second, so a static
  pixel emits positive (ON) leak events at about ``leak_rate_hz``. This is v2e's
  ``subtract_leak_current`` (``base_log_frame -= dt * leak_rate_hz * pos_thres``); a reference that
  drifted *up* would produce OFF events, so "drifts up" in our issue text is read as "the signal rises
  relative to the reference". The drift is folded exactly into the linear model: over one interval
  the crossings are those of ``L0 -> L1 + delta`` against a fixed reference, then the reference is
  lowered by ``delta = leak_rate_hz * Cp * dt``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from evo_toolkit.events.types import Events
from evo_toolkit.utils.errors import ShapeError, SimulatorInputError
from evo_toolkit.utils.seeding import make_generator

__all__ = [
    "EventSimulator",
    "SimulatorInputError",
    "log_intensity",
    "sample_contrast_thresholds",
    "simulate",
    "simulate_reference",
]

_NO_EVENT_US = -(2**62)  # "no event yet" (far in the past; t - _NO_EVENT_US cannot overflow)
_STATE_VERSION = 1


# ---------------------------------------------------------------------------------------------- inputs
def _to_tensor(a: np.ndarray | torch.Tensor, name: str) -> torch.Tensor:
    if isinstance(a, torch.Tensor):
        return a
    if isinstance(a, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(a))
    raise SimulatorInputError(f"{name}: expected a torch.Tensor or numpy array, got {type(a).__name__}")


def log_intensity(
    image: np.ndarray | torch.Tensor, log_eps: float = 1e-3, *, check: bool = True
) -> torch.Tensor:
    """Log intensity ``ln(I + log_eps)`` of an image, in float64 on the image's device.

    Args:
        image: ``(..., H, W)`` uint8 grey values (``I = image / 255``) or floating intensities in
            ``[0, 1]`` (``I = image``).
        log_eps: offset added before the log (> 0); black maps to ``ln(log_eps)``.
        check: validate dtype and the ``[0, 1]`` range of float input (one device sync).

    Returns:
        ``(..., H, W)`` float64 log intensities.

    Raises:
        SimulatorInputError: for other dtypes, non-finite values or float values outside ``[0, 1]``.

    Example:
        >>> float(log_intensity(torch.tensor([[255]], dtype=torch.uint8), 1e-3)[0, 0])  # ln(1.001)
        0.0009995003330834232
    """
    img = _to_tensor(image, "image")
    if img.dtype == torch.uint8:
        return torch.log(img.to(torch.float64) / 255.0 + log_eps)
    if not img.is_floating_point():
        raise SimulatorInputError(f"image: expected uint8 or a floating dtype in [0, 1], got {img.dtype}")
    x = img.to(torch.float64)
    if check and x.numel():
        lo, hi = float(x.min()), float(x.max())
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0.0 or hi > 1.0:
            raise SimulatorInputError(
                f"image: float intensities must be finite and in [0, 1], got range [{lo}, {hi}] "
                "(pass uint8 for 0..255 grey values)"
            )
    return torch.log(x + log_eps)


def _as_time_us(t_us: Any, name: str = "t_us") -> int:
    if isinstance(t_us, torch.Tensor):
        if t_us.numel() != 1 or t_us.is_floating_point() or t_us.dtype == torch.bool:
            raise SimulatorInputError(
                f"{name}: expected an integer µs scalar, got tensor {t_us.dtype} {tuple(t_us.shape)}"
            )
        return int(t_us.item())
    if isinstance(t_us, bool) or not isinstance(t_us, (int, np.integer)):
        raise SimulatorInputError(
            f"{name}: expected integer microseconds, got {type(t_us).__name__} {t_us!r}"
        )
    return int(t_us)


def _check_positive(name: str, v: float) -> float:
    v = float(v)
    if not math.isfinite(v) or v <= 0.0:
        raise SimulatorInputError(f"{name}: expected a finite value > 0, got {v}")
    return v


def _check_nonneg(name: str, v: float) -> float:
    v = float(v)
    if not math.isfinite(v) or v < 0.0:
        raise SimulatorInputError(f"{name}: expected a finite value >= 0, got {v}")
    return v


def _coord_dtype(height: int, width: int) -> torch.dtype:
    return torch.int16 if max(height, width) <= 32767 else torch.int32


# ---------------------------------------------------------------------------------------------- simulator
@dataclass
class _PixelState:
    """Per-pixel state of :class:`EventSimulator` between frames (all on the state's device).

    Attributes:
        reference: ``(H, W)`` float64 log level of each pixel's last event (or of the first frame).
        last_log: ``(H, W)`` float64 log intensity of the last frame.
        last_event_us: ``(H, W)`` int64 time of each pixel's last signal event (µs).
        cp, cn: positive / negative thresholds, float64, 0-d or ``(H, W)`` with mismatch.
        hot: ``(K,)`` int64 sorted flat indices of the hot pixels.
    """

    reference: torch.Tensor
    last_log: torch.Tensor
    last_event_us: torch.Tensor
    cp: torch.Tensor
    cn: torch.Tensor
    hot: torch.Tensor


class EventSimulator:
    """Streaming event simulator over all pixels at once (vectorised torch, CPU or CUDA).

    Call :meth:`reset` with the first frame, then :meth:`step` with each following frame; each step
    returns the events in ``(t_prev, t]``. The pixel state lives on the first frame's device.

    Args:
        cp: positive contrast threshold (log units, > 0).
        cn: negative contrast threshold (log units, > 0). Note the order: positive first (esim_torch's
            ``ESIM`` constructor takes the negative threshold first).
        refractory_us: per-pixel refractory period in µs (>= 0); crossings inside it are dropped
            while the reference still advances.
        log_eps: offset of the log, ``ln(I + log_eps)`` (> 0).
        threshold_sigma: standard deviation of the per-pixel threshold mismatch (log units, >= 0).
        min_threshold: lower clip of mismatched thresholds (> 0).
        shot_noise_rate_hz: shot-noise events per pixel per second (>= 0).
        hot_pixel_fraction: fraction of pixels that are hot, in ``[0, 1]``.
        hot_pixel_rate_hz: events per second of each hot pixel (>= 0).
        leak_rate_hz: leak events per pixel per second on a static scene (>= 0), see module notes.
        seed: seed of the simulator's CPU ``torch.Generator`` (re-seeded at every :meth:`reset`).

    Raises:
        SimulatorInputError: for invalid parameters.

    Example:
        >>> sim = EventSimulator(cp=0.2, cn=0.2)
        >>> sim.reset(torch.full((2, 2), 0.2), 0)
        >>> ev = sim.step(torch.full((2, 2), 0.4), 1000)
        >>> len(ev), ev.p.unique().tolist()  # ln(0.401/0.201)/0.2 -> 3 crossings per pixel
        (12, [1])
    """

    def __init__(
        self,
        cp: float,
        cn: float,
        refractory_us: int = 0,
        log_eps: float = 1e-3,
        threshold_sigma: float = 0.0,
        min_threshold: float = 0.01,
        shot_noise_rate_hz: float = 0.0,
        hot_pixel_fraction: float = 0.0,
        hot_pixel_rate_hz: float = 10.0,
        leak_rate_hz: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.cp = _check_positive("cp", cp)
        self.cn = _check_positive("cn", cn)
        if (
            isinstance(refractory_us, bool)
            or not isinstance(refractory_us, (int, np.integer))
            or refractory_us < 0
        ):
            raise SimulatorInputError(f"refractory_us: expected an int >= 0 (µs), got {refractory_us!r}")
        self.refractory_us = int(refractory_us)
        self.log_eps = _check_positive("log_eps", log_eps)
        self.threshold_sigma = _check_nonneg("threshold_sigma", threshold_sigma)
        self.min_threshold = _check_positive("min_threshold", min_threshold)
        self.shot_noise_rate_hz = _check_nonneg("shot_noise_rate_hz", shot_noise_rate_hz)
        self.hot_pixel_fraction = _check_nonneg("hot_pixel_fraction", hot_pixel_fraction)
        if self.hot_pixel_fraction > 1.0:
            raise SimulatorInputError(
                f"hot_pixel_fraction: expected a value in [0, 1], got {hot_pixel_fraction}"
            )
        self.hot_pixel_rate_hz = _check_nonneg("hot_pixel_rate_hz", hot_pixel_rate_hz)
        self.leak_rate_hz = _check_nonneg("leak_rate_hz", leak_rate_hz)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise SimulatorInputError(f"seed: expected an int, got {seed!r}")
        self.seed = int(seed)
        self._gen = make_generator(self.seed)
        self.height = 0
        self.width = 0
        self._t_us = 0
        self._t_prev_us = 0  # start of the interval of the last step (sort key origin)
        self._px: _PixelState | None = None  # set by reset / load_state_dict

    # ------------------------------------------------------------------ properties
    def _config(self) -> dict[str, float | int]:
        return {
            "cp": self.cp,
            "cn": self.cn,
            "refractory_us": self.refractory_us,
            "log_eps": self.log_eps,
            "threshold_sigma": self.threshold_sigma,
            "min_threshold": self.min_threshold,
            "shot_noise_rate_hz": self.shot_noise_rate_hz,
            "hot_pixel_fraction": self.hot_pixel_fraction,
            "hot_pixel_rate_hz": self.hot_pixel_rate_hz,
            "leak_rate_hz": self.leak_rate_hz,
            "seed": self.seed,
        }

    @property
    def initialized(self) -> bool:
        """True after :meth:`reset` (or :meth:`load_state_dict`)."""
        return self._px is not None

    @property
    def t_us(self) -> int:
        """Time of the last sample (µs)."""
        self._pixels("t_us")
        return self._t_us

    @property
    def device(self) -> torch.device:
        """Device of the pixel state."""
        return self._pixels("device").reference.device

    @property
    def reference(self) -> torch.Tensor:
        """``(H, W)`` float64 per-pixel reference log levels (a copy)."""
        return self._pixels("reference").reference.clone()

    @property
    def last_event_us(self) -> torch.Tensor:
        """``(H, W)`` int64 time of each pixel's last emitted signal event (µs); ``-2**62`` if none."""
        return self._pixels("last_event_us").last_event_us.clone()

    @property
    def thresholds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(Cp, Cn)`` as float64 tensors, 0-d without mismatch or ``(H, W)`` with it (copies)."""
        px = self._pixels("thresholds")
        return px.cp.clone(), px.cn.clone()

    @property
    def hot_pixels(self) -> torch.Tensor:
        """``(K,)`` int64 sorted flat indices ``y * W + x`` of the hot pixels."""
        return self._pixels("hot_pixels").hot.clone()

    def _pixels(self, what: str) -> _PixelState:
        """The pixel state; ``what`` names the caller in the error raised before :meth:`reset`."""
        if self._px is None:
            raise SimulatorInputError(f"EventSimulator.{what}: call reset(first_image, t_us) first")
        return self._px

    # ------------------------------------------------------------------ reset / step
    def reset(self, first_image: np.ndarray | torch.Tensor, t_us: int) -> None:
        """Start a new sequence: the first frame sets the reference levels and emits no events.

        Re-seeds the generator, so two resets with the same inputs give the same events.

        Args:
            first_image: ``(H, W)`` uint8 or float in ``[0, 1]``; its device becomes the state's.
            t_us: time of the frame (integer µs).

        Raises:
            ShapeError: if the image is not 2-D.
            SimulatorInputError: bad dtype, range or timestamp type.
        """
        img = _to_tensor(first_image, "first_image")
        self._check_2d(img, "first_image", match=False)
        self.reset_log(log_intensity(img, self.log_eps), t_us)

    def reset_log(self, log_image: torch.Tensor, t_us: int) -> None:
        """:meth:`reset` from a ``(H, W)`` floating log-intensity image (already ``ln(I + log_eps)``)."""
        log_image = _to_tensor(log_image, "log_image")
        self._check_2d(log_image, "log_image", match=False)
        if not log_image.is_floating_point():
            raise SimulatorInputError(f"log_image: expected a floating tensor, got {log_image.dtype}")
        t = _as_time_us(t_us)
        h, w = int(log_image.shape[0]), int(log_image.shape[1])
        dev = log_image.device
        self._gen = make_generator(self.seed)
        self.height, self.width = h, w
        last_log = log_image.to(torch.float64).clone()
        if self.threshold_sigma > 0:
            z = torch.randn((2, h, w), generator=self._gen, dtype=torch.float64).to(dev)
            cp = (self.cp + self.threshold_sigma * z[0]).clamp_min(self.min_threshold)
            cn = (self.cn + self.threshold_sigma * z[1]).clamp_min(self.min_threshold)
        else:
            cp = torch.tensor(self.cp, dtype=torch.float64, device=dev)
            cn = torch.tensor(self.cn, dtype=torch.float64, device=dev)
        k = int(round(self.hot_pixel_fraction * h * w))
        if k > 0:
            perm = torch.randperm(h * w, generator=self._gen)[:k]
            hot = torch.sort(perm).values.to(dev)
        else:
            hot = torch.zeros(0, dtype=torch.int64, device=dev)
        self._px = _PixelState(
            reference=last_log.clone(),
            last_log=last_log,
            last_event_us=torch.full((h, w), _NO_EVENT_US, dtype=torch.int64, device=dev),
            cp=cp,
            cn=cn,
            hot=hot,
        )
        self._t_us = t

    def step(self, image: np.ndarray | torch.Tensor, t_us: int) -> Events:
        """Feed the next frame and return the events in ``(t_prev, t_us]``, sorted by time.

        Args:
            image: ``(H, W)`` uint8 or float in ``[0, 1]``, on the state's device.
            t_us: its time (integer µs, strictly after the previous sample).

        Returns:
            :class:`Events` with int16 (int32 for sensors wider than 32767 px) coordinates, int64 µs
            times and int8 ±1 polarities, on the state's device.

        Raises:
            ShapeError: if the image size differs from the first frame's.
            SimulatorInputError: bad dtype, range, device or timestamp (not strictly increasing).
        """
        self._pixels("step")
        img = _to_tensor(image, "image")
        self._check_2d(img, "image")
        return self.step_log(log_intensity(img, self.log_eps), t_us)

    def step_log(self, log_image: torch.Tensor, t_us: int) -> Events:
        """:meth:`step` from a ``(H, W)`` floating log-intensity image (already ``ln(I + log_eps)``)."""
        self._pixels("step_log")
        log_image = _to_tensor(log_image, "log_image")
        self._check_2d(log_image, "log_image")
        if not log_image.is_floating_point():
            raise SimulatorInputError(f"log_image: expected a floating tensor, got {log_image.dtype}")
        if log_image.device != self.device:
            raise SimulatorInputError(
                f"log_image: on {log_image.device}, but the simulator state is on {self.device} "
                "(set at reset)"
            )
        t1 = _as_time_us(t_us)
        if t1 <= self._t_us:
            raise SimulatorInputError(
                f"t_us: timestamps must strictly increase, got {t1} µs after {self._t_us} µs"
            )
        return self._advance(log_image.to(torch.float64), t1)

    def _check_2d(self, img: torch.Tensor, name: str, match: bool = True) -> None:
        if img.dim() != 2:
            raise ShapeError(f"{name}: expected shape (H, W), got {tuple(img.shape)}")
        if (
            match
            and self._px is not None
            and (int(img.shape[0]), int(img.shape[1])) != (self.height, self.width)
        ):
            raise ShapeError(
                f"{name}: expected shape ({self.height}, {self.width}) as the first frame, "
                f"got {tuple(img.shape)}"
            )

    # ------------------------------------------------------------------ core
    def _advance(self, l1: torch.Tensor, t1: int) -> Events:
        px = self._pixels("step")
        t0, dt = self._t_us, t1 - self._t_us
        l0, ref = px.last_log, px.reference
        leak = self.leak_rate_hz > 0
        if leak:
            delta = (self.leak_rate_hz * (dt * 1e-6)) * px.cp
            l1e = l1 + delta
        else:
            l1e = l1
        diff = l1e - ref
        up = diff >= 0
        c = torch.where(up, px.cp, px.cn)
        flat_n = diff.abs_().div_(c).floor_().reshape(-1)  # n = floor(|L1 - ref| / C), in place
        idx = torch.nonzero(flat_n > 0).squeeze(1)  # pixels with >= 1 crossing (row-major)

        pix_parts: list[torch.Tensor] = []
        t_parts: list[torch.Tensor] = []
        p_parts: list[torch.Tensor] = []
        ref_f = ref.reshape(-1)
        if idx.numel():
            # everything below works on the crossing pixels only ("_s": subset, indexed by position j)
            counts = flat_n[idx].to(torch.int64)
            up_s = up.reshape(-1)[idx]
            c_s = c.reshape(-1)[idx] if c.dim() else c.expand(idx.numel())
            step_s = torch.where(up_s, c_s, -c_s)
            ref_s = ref_f[idx]
            l0_s = l0.reshape(-1)[idx]
            den_s = l1e.reshape(-1)[idx] - l0_s
            last_f = px.last_event_us.reshape(-1)

            def crossing_times(j: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
                level = ref_s[j] + k * step_s[j]
                den = den_s[j]
                zero = den == 0
                safe = torch.where(zero, torch.ones_like(den), den)
                r = torch.where(zero, torch.ones_like(den), (level - l0_s[j]) / safe)
                off = torch.round(r * dt).clamp(1, dt).to(torch.int64)
                return off + t0

            if self.refractory_us == 0:
                # expand (pixel, count) to one row per crossing, pixel-major, k = 1..n
                # (searchsorted instead of repeat_interleave: the latter is slow for small inputs
                # on multi-threaded CPU builds)
                ends = torch.cumsum(counts, 0)
                rows = torch.arange(int(ends[-1]), device=idx.device)
                grp = torch.searchsorted(ends, rows, right=True)
                k = rows - (ends - counts)[grp] + 1
                ts = crossing_times(grp, k.to(torch.float64))
                pix = idx[grp]
                last_f.scatter_reduce_(0, pix, ts, reduce="amax")
                pix_parts.append(pix)
                t_parts.append(ts)
                p_parts.append(torch.where(up_s[grp], 1, -1).to(torch.int8))
            else:
                sub = torch.arange(idx.numel(), device=idx.device)
                sub_n = counts
                kmax = int(counts.max())
                cand_j, cand_t = [], []
                for k in range(1, kmax + 1):
                    keep = sub_n >= k
                    sub, sub_n = sub[keep], sub_n[keep]
                    ts = crossing_times(sub, torch.full_like(sub, k, dtype=torch.float64))
                    ok = (ts - last_f[idx[sub]]) >= self.refractory_us
                    emitted = sub[ok]
                    last_f[idx[emitted]] = ts[ok]  # unique indices within one k
                    cand_j.append(emitted)
                    cand_t.append(ts[ok])
                j = torch.cat(cand_j)
                ts = torch.cat(cand_t)
                order = torch.sort(j, stable=True).indices  # k-major -> pixel-major, k ascending
                j, ts = j[order], ts[order]
                pix_parts.append(idx[j])
                t_parts.append(ts)
                p_parts.append(torch.where(up_s[j], 1, -1).to(torch.int8))
            ref_f[idx] = ref_s + counts.to(torch.float64) * step_s  # reference -> last crossed level

        if leak:
            ref.sub_(delta)
        px.last_log = l1.clone()
        self._t_prev_us = t0
        self._t_us = t1

        dev = l1.device
        hw = self.height * self.width
        if self.shot_noise_rate_hz > 0:
            pix, ts, pol = self._poisson_events(self.shot_noise_rate_hz * dt * 1e-6 * hw, hw, t0, t1, True)
            if pix.numel():
                pix_parts.append(pix.to(dev))
                t_parts.append(ts.to(dev))
                p_parts.append(pol.to(dev))
        if self.hot_pixel_rate_hz > 0 and px.hot.numel():
            which, ts, pol = self._poisson_events(
                self.hot_pixel_rate_hz * dt * 1e-6 * px.hot.numel(), px.hot.numel(), t0, t1, False
            )
            if which.numel():
                pix_parts.append(px.hot[which.to(dev)])
                t_parts.append(ts.to(dev))
                p_parts.append(pol.to(dev))
        return self._make_events(pix_parts, t_parts, p_parts, dev)

    def _poisson_events(
        self, lam: float, n_choices: int, t0: int, t1: int, random_polarity: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Superposed Poisson processes: total count ~ Poisson(lam), uniform source, uniform time."""
        g = self._gen
        count = int(torch.poisson(torch.tensor([lam], dtype=torch.float64), generator=g)[0])
        which = torch.randint(0, n_choices, (count,), generator=g)
        ts = torch.randint(t0 + 1, t1 + 1, (count,), generator=g, dtype=torch.int64)
        if random_polarity:
            pol = (torch.randint(0, 2, (count,), generator=g) * 2 - 1).to(torch.int8)
        else:
            pol = torch.ones(count, dtype=torch.int8)
        return which, ts, pol

    def _make_events(
        self,
        pix_parts: list[torch.Tensor],
        t_parts: list[torch.Tensor],
        p_parts: list[torch.Tensor],
        dev: torch.device,
    ) -> Events:
        cd = _coord_dtype(self.height, self.width)
        if not pix_parts:
            return Events.empty(self.height, self.width, coord_dtype=cd, device=dev)
        pix = torch.cat(pix_parts) if len(pix_parts) > 1 else pix_parts[0]
        ts = torch.cat(t_parts) if len(t_parts) > 1 else t_parts[0]
        pol = torch.cat(p_parts) if len(p_parts) > 1 else p_parts[0]
        # stable sort on the offset from t0 in the narrowest integer type (radix-friendly, faster)
        span = self._t_us - self._t_prev_us
        off = ts - self._t_prev_us
        key = off.to(torch.int16) if span < 2**15 else off.to(torch.int32) if span < 2**31 else off
        order = torch.sort(key, stable=True).indices
        ts, pix, pol = ts[order], pix[order], pol[order]
        x = (pix % self.width).to(cd)
        y = torch.div(pix, self.width, rounding_mode="floor").to(cd)
        return Events(x=x, y=y, t=ts, p=pol, height=self.height, width=self.width, validate=False)

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: config, sizes, time, pixel state and the RNG state.

        Tensors are CPU copies, so ``torch.save(sim.state_dict(), path)`` and
        ``torch.load(path, map_location="cpu", weights_only=True)`` round-trip.

        Raises:
            SimulatorInputError: before :meth:`reset`.
        """
        px = self._pixels("state_dict")
        return {
            "version": _STATE_VERSION,
            "config": self._config(),
            "height": self.height,
            "width": self.width,
            "t_us": self._t_us,
            "reference": px.reference.detach().cpu().clone(),
            "last_log": px.last_log.detach().cpu().clone(),
            "last_event_us": px.last_event_us.detach().cpu().clone(),
            "cp": px.cp.detach().cpu().clone(),
            "cn": px.cn.detach().cpu().clone(),
            "hot_pixels": px.hot.detach().cpu().clone(),
            "rng_state": self._gen.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any], device: torch.device | str | None = None) -> None:
        """Restore a :meth:`state_dict` (from a simulator with the same parameters).

        Args:
            state: the dict returned by :meth:`state_dict`.
            device: where to put the pixel state (default: CPU).

        Raises:
            SimulatorInputError: missing keys, another version, or parameters that differ from this
                simulator's (the message names the field).
        """
        need = (
            "version",
            "config",
            "height",
            "width",
            "t_us",
            "reference",
            "last_log",
            "last_event_us",
            "cp",
            "cn",
            "hot_pixels",
            "rng_state",
        )
        missing = [k for k in need if k not in state]
        if missing:
            raise SimulatorInputError(f"simulator state: missing keys {missing}")
        if state["version"] != _STATE_VERSION:
            raise SimulatorInputError(
                f"simulator state: version {state['version']}, expected {_STATE_VERSION}"
            )
        mine = self._config()
        for key, val in state["config"].items():
            if key not in mine:
                raise SimulatorInputError(f"simulator state: unknown config field {key!r}")
            if mine[key] != val:
                raise SimulatorInputError(
                    f"simulator state: config.{key} = {val!r} differs from this simulator's {mine[key]!r}"
                )
        h, w = int(state["height"]), int(state["width"])
        for key in ("reference", "last_log", "last_event_us"):
            if tuple(state[key].shape) != (h, w):
                raise SimulatorInputError(
                    f"simulator state: {key} has shape {tuple(state[key].shape)}, expected {(h, w)}"
                )
        dev = torch.device("cpu") if device is None else torch.device(device)
        self.height, self.width = h, w
        self._t_us = int(state["t_us"])
        self._px = _PixelState(
            reference=state["reference"].to(device=dev, dtype=torch.float64).clone(),
            last_log=state["last_log"].to(device=dev, dtype=torch.float64).clone(),
            last_event_us=state["last_event_us"].to(device=dev, dtype=torch.int64).clone(),
            cp=state["cp"].to(device=dev, dtype=torch.float64).clone(),
            cn=state["cn"].to(device=dev, dtype=torch.float64).clone(),
            hot=state["hot_pixels"].to(device=dev, dtype=torch.int64).clone(),
        )
        self._gen = make_generator(self.seed)
        self._gen.set_state(state["rng_state"])


# ---------------------------------------------------------------------------------------------- one-shot
def simulate(
    images: np.ndarray | torch.Tensor,
    timestamps_us: np.ndarray | torch.Tensor | Sequence[int],
    cp: float,
    cn: float,
    refractory_us: int = 0,
    log_eps: float = 1e-3,
    **realism: Any,
) -> Events:
    """Simulate the events of a whole frame sequence (see :class:`EventSimulator` for the model).

    Equivalent to ``reset(images[0], t[0])`` followed by ``step(images[i], t[i])`` for every later
    frame, with the steps' events concatenated.

    Args:
        images: ``(T, H, W)`` uint8, or float in ``[0, 1]``; the device of the result follows it.
        timestamps_us: ``(T,)`` integer µs, strictly increasing.
        cp: positive contrast threshold (log units).
        cn: negative contrast threshold (log units).
        refractory_us: refractory period (µs).
        log_eps: log offset.
        **realism: further :class:`EventSimulator` arguments (``threshold_sigma``,
            ``shot_noise_rate_hz``, ``hot_pixel_fraction``, ``hot_pixel_rate_hz``, ``leak_rate_hz``,
            ``min_threshold``, ``seed``).

    Returns:
        :class:`Events` in ``(t[0], t[-1]]``, sorted by time (empty for ``T == 1``).

    Raises:
        ShapeError: images not ``(T, H, W)`` or timestamps not ``(T,)``.
        SimulatorInputError: bad dtypes, values, or timestamps that do not strictly increase.

    Example:
        >>> imgs = torch.tensor([[[50]], [[100]], [[50]]], dtype=torch.uint8)
        >>> ev = simulate(imgs, [0, 1000, 2000], cp=0.3, cn=0.3)
        >>> ev.p.tolist(), ev.t.tolist()
        ([1, 1, -1, -1], [434, 869, 1566, 2000])
    """
    imgs = _to_tensor(images, "images")
    if imgs.dim() != 3:
        raise ShapeError(f"images: expected shape (T, H, W), got {tuple(imgs.shape)}")
    ts = _to_tensor(
        np.asarray(timestamps_us)
        if not isinstance(timestamps_us, (np.ndarray, torch.Tensor))
        else timestamps_us,
        "timestamps_us",
    )
    if ts.dim() != 1 or ts.numel() != imgs.shape[0]:
        raise ShapeError(
            f"timestamps_us: expected shape ({imgs.shape[0]},) to match images, got {tuple(ts.shape)}"
        )
    if ts.is_floating_point() or ts.dtype == torch.bool:
        raise SimulatorInputError(f"timestamps_us: expected integer microseconds, got {ts.dtype}")
    ts_list = [int(v) for v in ts.cpu().tolist()]
    for i in range(1, len(ts_list)):
        if ts_list[i] <= ts_list[i - 1]:
            raise SimulatorInputError(
                f"timestamps_us[{i}] = {ts_list[i]} <= timestamps_us[{i - 1}] = {ts_list[i - 1]}: "
                "timestamps must strictly increase"
            )
    if imgs.shape[0] == 0:
        raise ShapeError("images: need at least one frame (T >= 1)")
    sim = EventSimulator(cp=cp, cn=cn, refractory_us=refractory_us, log_eps=log_eps, **realism)
    if imgs.dtype != torch.uint8:
        if not imgs.is_floating_point():
            raise SimulatorInputError(
                f"images: expected uint8 or a floating dtype in [0, 1], got {imgs.dtype}"
            )
        lo, hi = float(imgs.min()), float(imgs.max())  # one check for the whole stack
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0.0 or hi > 1.0:
            raise SimulatorInputError(
                f"images: float intensities must be finite and in [0, 1], got range [{lo}, {hi}] "
                "(pass uint8 for 0..255 grey values)"
            )
    sim.reset_log(log_intensity(imgs[0], log_eps, check=False), ts_list[0])
    parts = [
        sim.step_log(log_intensity(imgs[i], log_eps, check=False), ts_list[i])
        for i in range(1, imgs.shape[0])
    ]
    h, w = int(imgs.shape[1]), int(imgs.shape[2])
    parts = [e for e in parts if len(e)]
    if not parts:
        return Events.empty(h, w, coord_dtype=_coord_dtype(h, w), device=imgs.device)
    return Events.concat(parts)


def sample_contrast_thresholds(
    generator: torch.Generator | int, low: float = 0.15, high: float = 1.0, max_offset: float = 0.05
) -> tuple[float, float]:
    """Draw a per-sequence contrast threshold pair ``(cp, cn)``.

    Rule: ``cp ~ U(low, high)``; ``cn = cp + d`` with ``d ~ U(max(-max_offset, low - cp),
    min(max_offset, high - cp))``, i.e. a uniform offset of at most ``max_offset`` restricted so that
    ``cn`` stays in ``[low, high]`` (no clipping, so no mass piles up at the bounds). Two uniform
    float64 numbers are drawn from the CPU generator, in that order. (DEVO instead draws both
    independently from U(0.16, 0.34).)

    Args:
        generator: a CPU ``torch.Generator`` (advanced by two draws) or an int seed.
        low: smallest threshold (> 0).
        high: largest threshold (> low).
        max_offset: largest ``|cn - cp|`` (>= 0).

    Returns:
        ``(cp, cn)`` as Python floats in ``[low, high]``.

    Raises:
        SimulatorInputError: for invalid bounds.

    Example:
        >>> cp, cn = sample_contrast_thresholds(0)
        >>> 0.15 <= cp <= 1.0 and 0.15 <= cn <= 1.0 and abs(cp - cn) <= 0.05
        True
    """
    low = _check_positive("low", low)
    high = float(high)
    if not math.isfinite(high) or high <= low:
        raise SimulatorInputError(f"high: expected a finite value > low = {low}, got {high}")
    max_offset = _check_nonneg("max_offset", max_offset)
    if isinstance(generator, torch.Generator):
        g = generator
    elif isinstance(generator, (int, np.integer)) and not isinstance(generator, bool):
        g = make_generator(int(generator))
    else:
        raise SimulatorInputError(f"generator: expected a torch.Generator or an int seed, got {generator!r}")
    u = torch.rand(2, generator=g, dtype=torch.float64).tolist()
    cp = low + (high - low) * u[0]
    lo, hi = max(-max_offset, low - cp), min(max_offset, high - cp)
    cn = cp + lo + (hi - lo) * u[1]
    return float(cp), float(min(max(cn, low), high))


# ---------------------------------------------------------------------------------------------- reference
def simulate_reference(
    log_images: np.ndarray,
    timestamps_us: Sequence[int],
    cp: float | np.ndarray,
    cn: float | np.ndarray,
    refractory_us: int = 0,
    leak_rate_hz: float = 0.0,
) -> dict[str, np.ndarray]:
    """Straightforward per-pixel Python reference of the noise-free model (slow; tests, benchmarks).

    Loops over pixels (row-major), intervals and crossings with Python floats (float64), following
    the semantics in the module docstring literally. It is the specification that
    :class:`EventSimulator` is tested against; do not use it for real data.

    Args:
        log_images: ``(T, H, W)`` float64 log intensities (e.g. from :func:`log_intensity`).
        timestamps_us: ``(T,)`` strictly increasing integer µs.
        cp: positive threshold, a float or an ``(H, W)`` array.
        cn: negative threshold, a float or an ``(H, W)`` array.
        refractory_us: refractory period (µs).
        leak_rate_hz: leak rate (Hz), see module notes.

    Returns:
        ``{"x", "y", "t", "p"}`` int64 arrays sorted by ``(t, y * W + x, crossing order)``.
    """
    logs = np.asarray(log_images, dtype=np.float64)
    n_t, h, w = logs.shape
    ts = [int(v) for v in timestamps_us]
    cp_a = np.broadcast_to(np.asarray(cp, dtype=np.float64), (h, w))
    cn_a = np.broadcast_to(np.asarray(cn, dtype=np.float64), (h, w))
    rows: list[tuple[int, int, int, int]] = []  # (t, pixel, seq, p)
    for y in range(h):
        for x in range(w):
            cpv, cnv = float(cp_a[y, x]), float(cn_a[y, x])
            ref = float(logs[0, y, x])
            last: int | None = None
            seq = 0
            for i in range(1, n_t):
                t0, t1 = ts[i - 1], ts[i]
                dt = t1 - t0
                i0, i1 = float(logs[i - 1, y, x]), float(logs[i, y, x])
                delta = (leak_rate_hz * (dt * 1e-6)) * cpv if leak_rate_hz > 0 else 0.0
                i1e = i1 + delta
                up = (i1e - ref) >= 0
                c = cpv if up else cnv
                n = math.floor(abs(i1e - ref) / c)
                step = c if up else -c
                den = i1e - i0
                for k in range(1, n + 1):
                    level = ref + k * step
                    r = 1.0 if den == 0 else (level - i0) / den
                    off = min(max(round(r * dt), 1), dt)
                    t = t0 + off
                    if last is None or t - last >= refractory_us:
                        rows.append((t, y * w + x, seq, 1 if up else -1))
                        last = t
                    seq += 1
                ref = ref + n * step
                if leak_rate_hz > 0:
                    ref = ref - delta
    rows.sort()
    if not rows:
        z = np.zeros(0, dtype=np.int64)
        return {"x": z, "y": z.copy(), "t": z.copy(), "p": z.copy()}
    arr = np.asarray(rows, dtype=np.int64)
    return {"x": arr[:, 1] % w, "y": arr[:, 1] // w, "t": arr[:, 0], "p": arr[:, 3]}
