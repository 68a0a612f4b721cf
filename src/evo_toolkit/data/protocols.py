"""Named evaluation protocols: which data, windows, crop, pixel mask and trajectory alignment a number means.

A metric is only reported with its protocol (``docs/metrics.md`` §9): the protocol's name goes into the
log key (``test/mvsec_dt1/epe``, see :meth:`EvalProtocol.metric_key`) and :meth:`EvalProtocol.to_dict`
goes into the results file. The registry holds the protocols the thesis reports; sources are
``docs/formats.md`` §2-§5 and ``docs/metrics.md``, and every choice those sources leave
open is stated in the protocol's ``notes``.

Flow protocols:

* ``dsec_flow``: DSEC-Flow test set, 100 ms forward flow, E-RAFT's windows (events in ``[ts - 100 ms,
  ts)`` and ``[ts, ts + 100 ms)``, 15-bin voxel grids), full 480x640 frame, **all valid GT pixels**
  (not only pixels with events), EPE / nPE (n = 1, 2, 3: % of valid pixels with EPE > n px) / AE.
  Test GT is withheld: numbers come from the benchmark server.
* ``mvsec_dt1`` / ``mvsec_dt4``: MVSEC ``indoor_flying1-3``, flow between consecutive grayscale frames
  (dt = 1) or over 4 frames (dt = 4), centre crop 256x256, pixels with GT (finite, non-zero) **and** at
  least one event in the input window, AEE (per-sample mean, then mean over samples) and % outliers
  (EPE > 3 px and > 5 % of the GT magnitude). Frames restricted to the ``Valid_Time_Index`` ranges.

Odometry protocols (monocular, so translation is up to scale):

* ``tartanair_vo``, ``mvsec_vo``, ``vector_vo``: ATE after **Sim(3)** Umeyama alignment on all poses
  (evo ``-as``), RPE and the seed's MPE after the same alignment, and, as in TartanVO, the pose head's
  per-step translation rescaled to the GT step length (``scale_from_gt=True``) before integration.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any, Literal

__all__ = [
    "Alignment",
    "EvalProtocol",
    "MaskKind",
    "PROTOCOLS",
    "get_protocol",
    "list_protocols",
    "register_protocol",
]

MaskKind = Literal["valid", "events", "all"]
Alignment = Literal["none", "se3", "sim3", "scale"]
Task = Literal["flow", "odometry"]
DtUnit = Literal["frames", "us"]

_MASKS = ("valid", "events", "all")
_ALIGNMENTS = ("none", "se3", "sim3", "scale")
_TASKS = ("flow", "odometry")
_DT_UNITS = ("frames", "us")
#: The fields that take one of a fixed set of values.
_CHOICES = {"task": _TASKS, "dt_unit": _DT_UNITS, "mask": _MASKS, "alignment": _ALIGNMENTS}
_NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_]*$")
_STAGES = ("train", "val", "test", "predict")


@dataclass(frozen=True)
class EvalProtocol:
    """One evaluation protocol (immutable).

    Args:
        name: registry name, also the middle part of metric keys (``[a-z0-9_]+``).
        dataset: dataset family: ``"dsec"``, ``"mvsec"``, ``"tartanair"``, ``"vector"``, ``"sim"``.
        task: ``"flow"`` or ``"odometry"``.
        dt: the prediction interval, in ``dt_unit``: for flow the GT flow span; for odometry the step
            between the two frames of each relative pose.
        dt_unit: ``"frames"`` (of the dataset's reference frames) or ``"us"``.
        window_us: length of each event window fed to the network, in µs (``None``: the window spans
            the ``dt`` frames, as with MVSEC dt=1/dt=4 and our gt-frame windows).
        split: the sequences evaluated (empty: the split the datamodule is given; see ``notes``).
        frame_ranges: per-sequence ``(sequence, first, last)`` reference-frame indices, both inclusive
            (empty: all frames).
        crop: centre crop ``(height, width)`` in px applied to prediction, GT and masks (``None``: full).
        mask: pixels that count for flow metrics: ``"valid"`` (GT validity), ``"events"`` (GT valid and at
            least one event in the input window), ``"all"``.
        alignment: trajectory alignment before ATE/RPE/MPE: ``"none"``, ``"se3"``, ``"sim3"``, ``"scale"``.
        scale_from_gt: rescale each predicted relative translation to the GT step length (TartanVO's
            evaluation of a monocular pose head); only for odometry.
        metrics: metric names logged under this protocol.
        notes: where the choices come from and what is unconfirmed.

    Raises:
        ValueError: an invalid field (named in the message).

    Example:
        >>> p = get_protocol("mvsec_dt1")
        >>> p.key_prefix, p.metric_key("epe"), p.metric_key("epe", stage="val")
        ('test/mvsec_dt1', 'test/mvsec_dt1/epe', 'val/mvsec_dt1/epe')
    """

    name: str
    dataset: str
    task: Task
    dt: int
    dt_unit: DtUnit
    window_us: int | None = None
    split: tuple[str, ...] = ()
    frame_ranges: tuple[tuple[str, int, int], ...] = ()
    crop: tuple[int, int] | None = None
    mask: MaskKind = "valid"
    alignment: Alignment = "none"
    scale_from_gt: bool = False
    metrics: tuple[str, ...] = field(default_factory=tuple)
    notes: str = ""

    def __post_init__(self) -> None:
        where = f"EvalProtocol {self.name!r}"
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise ValueError(f"{where}: name must match [a-z0-9_]+ (it goes into metric keys)")
        for key, choices in _CHOICES.items():
            if getattr(self, key) not in choices:
                raise ValueError(f"{where}: {key} must be one of {choices}, got {getattr(self, key)!r}")
        if isinstance(self.dt, bool) or not isinstance(self.dt, int) or self.dt <= 0:
            raise ValueError(f"{where}: dt must be a positive int, got {self.dt!r}")
        if self.window_us is not None and (not isinstance(self.window_us, int) or self.window_us <= 0):
            raise ValueError(f"{where}: window_us must be a positive int or None")
        if self.crop is not None:
            crop = tuple(self.crop)
            if len(crop) != 2 or any(isinstance(c, bool) or not isinstance(c, int) or c <= 0 for c in crop):
                raise ValueError(f"{where}: crop must be (height, width) > 0, got {self.crop!r}")
            object.__setattr__(self, "crop", crop)
        if self.task == "flow" and (self.alignment != "none" or self.scale_from_gt):
            raise ValueError(f"{where}: flow protocols take no trajectory alignment / scale")
        for entry in self.frame_ranges:
            if len(entry) != 3 or not (0 <= entry[1] <= entry[2]):
                raise ValueError(f"{where}: frame range {entry!r} must be (sequence, first, last)")
        object.__setattr__(self, "split", tuple(self.split))
        object.__setattr__(self, "frame_ranges", tuple(tuple(e) for e in self.frame_ranges))
        object.__setattr__(self, "metrics", tuple(self.metrics))

    # ------------------------------------------------------------------ metric names
    @property
    def key_prefix(self) -> str:
        """``"test/<name>"``: the prefix of this protocol's test metric keys."""
        return f"test/{self.name}"

    def metric_key(self, metric: str, stage: str = "test") -> str:
        """Full log key ``"<stage>/<name>/<metric>"``, e.g. ``"test/mvsec_dt1/epe"``.

        Raises:
            ValueError: an unknown stage or an empty metric name.
        """
        if stage not in _STAGES:
            raise ValueError(f"stage must be one of {_STAGES}, got {stage!r}")
        if not metric or "/" in metric:
            raise ValueError(f"metric must be a non-empty name without '/', got {metric!r}")
        return f"{stage}/{self.name}/{metric}"

    # ------------------------------------------------------------------ queries
    def frame_range(self, sequence: str) -> tuple[int, int] | None:
        """``(first, last)`` inclusive frame indices evaluated in ``sequence`` (``None``: all frames)."""
        for seq, first, last in self.frame_ranges:
            if seq == sequence:
                return first, last
        return None

    def dt_us(self, frame_period_us: float | None = None) -> int:
        """The interval in µs (``frame_period_us`` is needed when ``dt_unit == "frames"``).

        Raises:
            ValueError: frames without a frame period.
        """
        if self.dt_unit == "us":
            return self.dt
        if frame_period_us is None or frame_period_us <= 0:
            raise ValueError(f"protocol {self.name}: dt is {self.dt} frames; pass frame_period_us")
        return int(round(self.dt * frame_period_us))

    def dataset_args(self, sequence: str | None = None) -> dict[str, Any]:
        """The dataset arguments this protocol sets (an evaluation recipe does not repeat them).

        The event window has one name in every dataset: ``dt_frames`` (a number of the dataset's
        reference frames) or ``window_us`` (µs); ``frame_range`` ``(first, last)`` (inclusive) when the
        protocol restricts ``sequence`` to a frame range.

        Example:
            >>> get_protocol("mvsec_dt4").dataset_args("indoor_flying1")
            {'dt_frames': 4, 'frame_range': (314, 2199)}
            >>> get_protocol("dsec_flow").dataset_args()
            {'window_us': 100000}
        """
        if self.window_us is not None:
            out: dict[str, Any] = {"window_us": self.window_us}
        elif self.dt_unit == "frames":
            out = {"dt_frames": self.dt}
        else:
            out = {"window_us": self.dt}
        frames = self.frame_range(sequence) if sequence is not None else None
        if frames is not None:
            out["frame_range"] = frames
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description (for results files)."""
        d = asdict(self)
        d["split"] = list(self.split)
        d["frame_ranges"] = [list(e) for e in self.frame_ranges]
        d["crop"] = list(self.crop) if self.crop is not None else None
        d["metrics"] = list(self.metrics)
        return d


# ---------------------------------------------------------------------------------------------- registry
_FLOW_DSEC_METRICS = ("epe", "npe1", "npe2", "npe3", "ae")
_FLOW_MVSEC_METRICS = ("epe", "outlier_pct")
_VO_METRICS = ("ate_sim3_m", "rpe_trans_m", "rpe_rot_deg", "mpe_pct")
_MVSEC_INDOOR = ("indoor_flying1", "indoor_flying2", "indoor_flying3")
_VALID_TIME_INDEX = (
    ("indoor_flying1", 314, 2199),
    ("indoor_flying2", 314, 2199),
    ("indoor_flying3", 314, 2199),
    ("indoor_flying4", 196, 570),
)
_DSEC_TEST = (
    "interlaken_00_b", "interlaken_01_a", "thun_01_a", "thun_01_b", "zurich_city_12_a", "zurich_city_14_c",
    "zurich_city_15_a",
)
_MVSEC_NOTE = (
    "EV-FlowNet convention (src/test.py, eval_utils.py): GT for an image window from "
    "estimate_corresponding_gt_flow (scaled or propagated through the 20 Hz GT flows); AEE over pixels "
    "with GT (finite, non-zero) and >= 1 event; centre crop 256x256; outliers: EPE > 3 px and > 5% of "
    "the GT magnitude (KITTI rule; event_flow uses the predicted magnitude). The Valid_Time_Index "
    "frame ranges come from the literature, not an official MVSEC file, and repos differ (unconfirmed "
    "which one a paper used)."
)
_VO_NOTE = (
    "Monocular: ATE = evo APE translation RMSE after Sim(3) Umeyama on all poses (evo -as; DEVO's ATE); "
    "the pose head's translation is rescaled per step to the GT step norm (TartanVO evaluation) before "
    "integration. RPE / seed MPE: Delta = 1 frame, consecutive pairs, no alignment when the scale comes "
    "from GT (the steps are metric; a Sim(3) fit would rescale them), Sim(3) for up-to-scale runs."
)

PROTOCOLS: dict[str, EvalProtocol] = {}


def register_protocol(protocol: EvalProtocol, overwrite: bool = False) -> EvalProtocol:
    """Add ``protocol`` to the registry under its name.

    Raises:
        ValueError: the name exists and ``overwrite`` is false.
        TypeError: ``protocol`` is not an :class:`EvalProtocol`.
    """
    if not isinstance(protocol, EvalProtocol):
        raise TypeError(f"expected an EvalProtocol, got {type(protocol).__name__}")
    if protocol.name in PROTOCOLS and not overwrite:
        raise ValueError(f"protocol {protocol.name!r} is already registered (pass overwrite=True)")
    PROTOCOLS[protocol.name] = protocol
    return protocol


def get_protocol(name: str) -> EvalProtocol:
    """The registered protocol ``name``.

    Raises:
        ValueError: unknown name (the message lists the registered ones).
    """
    try:
        return PROTOCOLS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown evaluation protocol {name!r}; registered: {list_protocols()}") from None


def list_protocols() -> list[str]:
    """Registered protocol names, sorted."""
    return sorted(PROTOCOLS)


#: What MVSEC's two flow protocols share: the indoor_flying sequences, EV-FlowNet's frame ranges,
#: the 256 x 256 centre crop, pixels with events; ``dt`` in grayscale frames.
_mvsec_flow = partial(
    EvalProtocol, dataset="mvsec", task="flow", dt_unit="frames", window_us=None, split=_MVSEC_INDOOR,
    frame_ranges=_VALID_TIME_INDEX[:3], crop=(256, 256), mask="events", metrics=_FLOW_MVSEC_METRICS,
)  # fmt: skip
#: What the odometry protocols share: every pose, Sim(3) alignment, the translation scale from ground
#: truth, :data:`_VO_METRICS`; ``dt`` in ground-truth frames.
_odometry = partial(
    EvalProtocol, task="odometry", dt_unit="frames", window_us=None, mask="all", alignment="sim3",
    scale_from_gt=True, metrics=_VO_METRICS,
)  # fmt: skip

for _p in (
    EvalProtocol(
        name="dsec_flow", dataset="dsec", task="flow", dt=100_000, dt_unit="us", window_us=100_000,
        split=_DSEC_TEST, crop=None, mask="valid", metrics=_FLOW_DSEC_METRICS,
        notes=(
            "DSEC-Flow test set (GT withheld: the benchmark server computes the numbers from the "
            "submission). E-RAFT: reference times image_ts[::2][1:-1], events in [ts-100ms, ts) and "
            "[ts, ts+100ms), rectified, 15-bin voxel grids; all valid GT pixels count (not only pixels "
            "with events). nPE = % valid pixels with EPE > n px; AE = Middlebury angle (check against "
            "the benchmark site)."
        ),
    ),
    _mvsec_flow(name="mvsec_dt1", dt=1, notes="dt = 1 grayscale frame. " + _MVSEC_NOTE),
    _mvsec_flow(
        name="mvsec_dt4", dt=4,
        notes="dt = 4 grayscale frames (EV-FlowNet _TEST_SKIP_FRAMES = 4). " + _MVSEC_NOTE,
    ),
    _odometry(
        name="tartanair_vo", dataset="tartanair", dt=1, split=(),
        notes=(
            "TartanAir-v2 (or simulated) test trajectories as given to the datamodule (no official "
            "TartanAir-v2 event-VO split is known); event windows between consecutive GT frames. " + _VO_NOTE
        ),
    ),
    _odometry(
        name="mvsec_vo", dataset="mvsec", dt=1,
        split=("indoor_flying1", "indoor_flying2", "indoor_flying3", "indoor_flying4"),
        notes="DEVO's MVSEC VO split (indoor_flying1-4), GT davis/left/pose. " + _VO_NOTE,
    ),
    _odometry(
        name="vector_vo", dataset="vector", dt=2, split=(),
        notes=(
            "VECtor as DEVO evaluates it: GT poses_evs_left.txt, association max_diff 0.01 s; DEVO's "
            "event windows are 2 frame periods (~66.7 ms, half for *_fast) and its sequences are in "
            "splits/vector/*.txt (not in our spec: pass the sequence list to the datamodule). " + _VO_NOTE
        ),
    ),
):
    register_protocol(_p)
del _p
