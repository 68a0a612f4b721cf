"""``evo-toolkit check-data ROOT``: find the datasets under a folder and list what our loaders need.

:func:`check_data_root` walks ``root`` (a few levels deep), recognises

* our simulated layout (a folder with ``meta.json`` whose ``format`` is ``"evo_toolkit-sim"``),
* TartanAir-v2 trajectories (``P<NNN>`` folders with ``image_lcam_front/`` or ``pose_lcam_front.txt``),
* DSEC sequences (``<seq>/events/left/events.h5`` or E-RAFT's ``<seq>/events_left/events.h5``),
* MVSEC sequences (``<seq>_data.hdf5``),
* VECtor sequences (``<seq>1.synced.left_event.hdf5``, calibration in ``../0_calib/``),

and reports per sequence which expected files are present, missing or malformed. The checks read
only metadata (HDF5 dataset names and shapes, small text files, file counts), never event arrays.
``Report.ok`` is true when something was found and no *required* item is missing or malformed;
optional items (needed by only some loaders) are listed with the loaders that need them.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import hdf5plugin  # noqa: F401  (Blosc-compressed DSEC files)

from evo_toolkit.utils.errors import DataFormatError, EvoToolkitError

__all__ = ["CheckItem", "Report", "SequenceReport", "check_data_root"]

_MAX_DEPTH = 5
_CAM = "lcam_front"


@dataclass
class CheckItem:
    """One expected file or folder.

    Attributes:
        name: path relative to the sequence folder (or a description).
        present: the file/folder exists.
        required: needed by every loader of this dataset (else ``needed_by`` names the loaders).
        problem: why a present item is unusable ("" when fine).
        detail: extra facts (counts, sizes).
        needed_by: loaders that need an optional item.
    """

    name: str
    present: bool
    required: bool = True
    problem: str = ""
    detail: str = ""
    needed_by: str = ""

    @property
    def ok(self) -> bool:
        """Present and not malformed."""
        return self.present and not self.problem

    @property
    def status(self) -> str:
        """``"ok"``, ``"MISSING"``, ``"missing (optional)"`` or ``"BAD"``."""
        if self.present:
            return "BAD" if self.problem else "ok"
        return "MISSING" if self.required else "missing (optional)"


@dataclass
class SequenceReport:
    """The checks of one sequence of one dataset."""

    dataset: str
    sequence: str
    path: Path
    items: list[CheckItem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """No required item missing and no present item malformed."""
        return all(it.ok for it in self.items if it.required or it.present)

    @property
    def missing(self) -> list[str]:
        """Names of the required items that are absent."""
        return [it.name for it in self.items if it.required and not it.present]

    @property
    def problems(self) -> list[str]:
        """``"name: problem"`` for malformed items."""
        return [f"{it.name}: {it.problem}" for it in self.items if it.present and it.problem]


@dataclass
class Report:
    """Result of :func:`check_data_root`."""

    root: Path
    sequences: list[SequenceReport] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """At least one sequence found, and every sequence usable."""
        return bool(self.sequences) and all(s.ok for s in self.sequences)

    @property
    def datasets(self) -> dict[str, list[str]]:
        """Sequence names by dataset."""
        out: dict[str, list[str]] = {}
        for s in self.sequences:
            out.setdefault(s.dataset, []).append(s.sequence)
        return out

    def to_text(self) -> str:
        """A readable table: one block per sequence, one line per expected item."""
        lines = [f"check-data {self.root}"]
        if not self.sequences:
            lines.append("  no DSEC, MVSEC, VECtor, TartanAir-v2 or simulated (evo_toolkit-sim) data found")
            lines.append("RESULT: NOT OK")
            return "\n".join(lines)
        w_name = max(len(it.name) for s in self.sequences for it in s.items)
        w_name = min(max(w_name, 10), 60)
        for s in self.sequences:
            rel = os.path.relpath(s.path, self.root)
            lines.append("")
            lines.append(f"[{s.dataset}] {s.sequence}  ({rel})  -> {'OK' if s.ok else 'NOT OK'}")
            for it in s.items:
                note = it.problem or it.detail
                if not it.present and it.needed_by:
                    note = f"needed by {it.needed_by}"
                lines.append(f"  {it.name:<{w_name}}  {it.status:<18}  {note}".rstrip())
        counts = ", ".join(f"{k}: {len(v)}" for k, v in sorted(self.datasets.items()))
        lines.append("")
        lines.append(f"{len(self.sequences)} sequence(s) ({counts}); "
                     f"{sum(not s.ok for s in self.sequences)} not usable")
        lines.append(f"RESULT: {'OK' if self.ok else 'NOT OK'}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.to_text()


# ============================================================================================ helpers
def _file(base: Path, rel: str, required: bool = True, needed_by: str = "",
          validate: Callable[[Path], str] | None = None, deep: bool = True) -> CheckItem:
    p = base / rel
    item = CheckItem(rel, p.is_file(), required=required, needed_by=needed_by)
    if item.present and deep and validate is not None:
        try:
            msg = validate(p)
        except (EvoToolkitError, OSError, ValueError, KeyError) as e:
            msg = str(e)
        if msg.startswith("detail:"):
            item.detail = msg[len("detail:"):].strip()
        else:
            item.problem = msg
    return item


def _dir_count(base: Path, rel: str, pattern: str, required: bool = True, needed_by: str = "",
               expected: int | None = None) -> CheckItem:
    d = base / rel
    item = CheckItem(rel + "/", d.is_dir(), required=required, needed_by=needed_by)
    if item.present:
        n = sum(1 for _ in d.glob(pattern))
        item.detail = f"{n} file(s)"
        if n == 0:
            item.problem = f"no {pattern} files"
        elif expected is not None and n != expected:
            item.problem = f"{n} {pattern} file(s), expected {expected}"
    return item


def _h5_keys(
    required: tuple[str, ...], alternatives: tuple[tuple[str, ...], ...] = ()
) -> Callable[[Path], str]:
    """Validator: the HDF5 file opens and holds the datasets (any one of the alternative key sets)."""

    def check(p: Path) -> str:
        try:
            with h5py.File(p, "r") as f:
                for keys in (required, *alternatives):
                    if all(k in f for k in keys):
                        d = f[keys[0]]
                        if not isinstance(d, h5py.Dataset):
                            return ""
                        return f"detail: {keys[0]} {tuple(d.shape)} {d.dtype}"
                missing = [k for k in required if k not in f]
                return f"missing dataset(s) {missing}"
        except OSError as e:
            return f"not a readable HDF5 file ({e})"

    return check


def _lines(p: Path, ncols: int | tuple[int, ...], what: str) -> str:
    cols = (ncols,) if isinstance(ncols, int) else ncols
    n = 0
    for line in p.read_text(errors="replace").splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        try:
            [float(v) for v in parts]
        except ValueError:
            if n == 0:
                continue  # header
            return f"non-numeric {what} row {s!r}"
        if len(parts) not in cols:
            return f"{len(parts)} columns in {what} row {s!r}, expected {' or '.join(map(str, cols))}"
        n += 1
    return f"detail: {n} row(s)" if n else f"no {what} rows"


def _yaml_ok(p: Path) -> str:
    import yaml

    try:
        data = yaml.safe_load(p.read_text(errors="replace").replace("!!opencv-matrix", ""))
    except yaml.YAMLError as e:
        return f"not valid YAML ({e})"
    return "" if isinstance(data, dict) else "not a YAML mapping"


def _walk(root: Path) -> Iterator[Path]:
    """Folders under ``root`` (itself included), breadth-first, ``_MAX_DEPTH`` levels, hidden ones skipped."""
    level = [root]
    for _ in range(_MAX_DEPTH + 1):
        nxt: list[Path] = []
        for d in level:
            yield d
            try:
                nxt.extend(sorted(c for c in d.iterdir() if c.is_dir() and not c.name.startswith(".")))
            except OSError:
                continue
        level = nxt


# ============================================================================================ datasets
def _check_sim(d: Path, meta: dict, deep: bool) -> SequenceReport:
    rep = SequenceReport("simulated", d.name, d)
    n = meta.get("num_frames")
    n = int(n) if isinstance(n, int) else None
    mi = CheckItem("meta.json", True, detail=f"num_frames={n}, num_events={meta.get('num_events')}")
    if meta.get("complete") is not True:
        mi.problem = "complete is not true (simulation unfinished or interrupted)"
    rep.items.append(mi)
    rep.items.append(_dir_count(d, f"image_{_CAM}", "*.png", expected=n))
    rep.items.append(_dir_count(d, f"depth_{_CAM}", "*.png", expected=n, required=False,
                                needed_by="depth-based checks"))
    rep.items.append(_dir_count(d, f"flow_{_CAM}", "*_flow.png", expected=None if n is None else n - 1))
    rep.items.append(_file(d, f"pose_{_CAM}.txt", validate=lambda p: _lines(p, 7, "pose"), deep=deep))
    rep.items.append(_file(d, f"timestamps_{_CAM}.txt", validate=lambda p: _lines(p, 1, "timestamp"),
                           deep=deep))
    rep.items.append(_file(d, f"events_{_CAM}/events.h5", deep=deep,
                           validate=_h5_keys(("events/x", "events/y", "events/t", "events/p"))))
    return rep


def _check_tartanair(d: Path, deep: bool) -> SequenceReport:
    rep = SequenceReport("tartanair-v2", "/".join(d.parts[-3:]), d)
    rep.items.append(_dir_count(d, f"image_{_CAM}", "*.png"))
    rep.items.append(_file(d, f"pose_{_CAM}.txt", validate=lambda p: _lines(p, 7, "pose"), deep=deep))
    rep.items.append(_dir_count(d, f"flow_{_CAM}", "*_flow.png", required=False,
                                needed_by="TartanAirV2(require_flow=True)"))
    rep.items.append(_dir_count(d, f"depth_{_CAM}", "*.png", required=False, needed_by="depth-based checks"))
    h5 = _file(d, f"events_{_CAM}/events.h5", required=False, needed_by="TartanAirV2(events_source='h5')",
               validate=_h5_keys(("events/x", "events/y", "events/t", "events/p")), deep=deep)
    npz = _dir_count(d, f"events_{_CAM}", "*_event_cam.npz", required=False,
                     needed_by="TartanAirV2(events_source='npz')")
    if npz.present and npz.problem and h5.present:
        npz = CheckItem(f"events_{_CAM}/*_event_cam.npz", False, required=False,
                        needed_by="TartanAirV2(events_source='npz')")
    rep.items.extend([h5, npz])
    if not h5.present and not (npz.present and not npz.problem):
        rep.items.append(CheckItem(f"events_{_CAM}/ (events.h5 or *_event_cam.npz)", False))
    return rep


def _dsec_flow_png_count(d: Path, ts_rel: str) -> Callable[[Path], str]:
    def check(p: Path) -> str:
        from evo_toolkit.formats.dsec import read_flow_timestamps

        n = len(read_flow_timestamps(p))
        fdir = d / "flow" / "forward"
        if ts_rel.startswith("flow/") and fdir.is_dir():
            k = sum(1 for _ in fdir.glob("*.png"))
            if k != n:
                return f"{n} rows but {k} PNGs in flow/forward/"
        return f"detail: {n} row(s)"

    return check


def _check_dsec(d: Path, ev_rel: str, deep: bool) -> SequenceReport:
    split = d.parent.name if d.parent.name in ("train", "test") else ""
    rep = SequenceReport("dsec", f"{split + '/' if split else ''}{d.name}", d)
    rep.items.append(_file(d, f"{ev_rel}/events.h5", deep=deep, validate=_h5_keys(
        ("events/x", "events/y", "events/t", "events/p", "ms_to_idx", "t_offset"))))
    rep.items.append(_file(d, f"{ev_rel}/rectify_map.h5", deep=deep, validate=_h5_keys(("rectify_map",)),
                           required=False, needed_by="DSECFlow(rectify=True)"))
    rep.items.append(_file(d, "calibration/cam_to_cam.yaml", required=False, needed_by="intrinsics",
                           validate=_yaml_ok, deep=deep))
    is_test = split == "test" or (d / "test_forward_flow_timestamps.csv").is_file()
    if is_test:
        rel = "test_forward_flow_timestamps.csv"
        official = d.parent / "test_forward_optical_flow_timestamps" / f"{d.name}.csv"
        if not (d / rel).is_file() and official.is_file():
            rel = f"../test_forward_optical_flow_timestamps/{d.name}.csv"
        rep.items.append(_file(d, rel, validate=_dsec_flow_png_count(d, rel), deep=deep))
        rep.items.append(_file(d, "image_timestamps.txt", required=False, needed_by="E-RAFT test layout",
                               validate=lambda p: _lines(p, 1, "timestamp"), deep=deep))
    else:
        need = "DSECFlow(split='train')"
        rep.items.append(_file(d, "flow/forward_timestamps.txt", required=False, needed_by=need,
                               validate=_dsec_flow_png_count(d, "flow/forward_timestamps.txt"), deep=deep))
        rep.items.append(_dir_count(d, "flow/forward", "*.png", required=False, needed_by=need))
    return rep


def _check_mvsec(d: Path, seq: str, deep: bool) -> SequenceReport:
    from evo_toolkit.formats.mvsec import find_calibration

    rep = SequenceReport("mvsec", seq, d)
    rep.items.append(_file(d, f"{seq}_data.hdf5", deep=deep,
                           validate=_h5_keys(("davis/left/events", "davis/left/image_raw_ts"))))
    rep.items.append(_file(d, f"{seq}_gt.hdf5", required=False, needed_by="MVSECOdometry", deep=deep,
                           validate=_h5_keys(("davis/left/pose", "davis/left/pose_ts"),
                                             (("davis/left/odometry", "davis/left/odometry_ts"),))))

    def npz_ok(p: Path) -> str:
        import zipfile

        try:
            with zipfile.ZipFile(p) as z:
                names = {n.removesuffix(".npy") for n in z.namelist()}
        except zipfile.BadZipFile as e:
            return f"not a readable .npz ({e})"
        missing = [k for k in ("timestamps", "x_flow_dist", "y_flow_dist") if k not in names]
        return f"missing key(s) {missing}" if missing else ""

    rep.items.append(_file(d, f"{seq}_gt_flow_dist.npz", required=False, needed_by="MVSECFlow",
                           validate=npz_ok, deep=deep))
    scene = re.sub(r"\d+$", "", seq)
    calib = find_calibration(d, scene) or find_calibration(d.parent, scene)
    name = f"camchain-imucam-{scene}.yaml"
    item = CheckItem(name if calib is None else os.path.relpath(calib, d), calib is not None, required=False,
                     needed_by="intrinsics" + (" (built-in values used for indoor_flying)"
                                               if scene == "indoor_flying" else ""))
    rep.items.append(item)
    return rep


def _check_vector(d: Path, seq: str, deep: bool) -> SequenceReport:
    from evo_toolkit.formats.vector import vector_paths

    rep = SequenceReport("vector", seq, d)
    p = vector_paths(d.parent, seq)

    def rel(key: str) -> str:
        return os.path.relpath(p[key], d)

    rep.items.append(_file(d, rel("events"), deep=deep, validate=_h5_keys(
        ("events/x", "events/y", "events/t", "events/p"), (("x", "y", "t", "p"),))))
    rep.items.append(_file(d, rel("frame_timestamps"), validate=lambda q: _lines(q, 2, "frame timestamp"),
                           deep=deep))
    rep.items.append(_file(d, rel("gt"), validate=lambda q: _lines(q, 8, "GT pose"), deep=deep))
    for key in ("intrinsics", "mocap_extrinsic", "joint_extrinsic"):
        rep.items.append(_file(d, rel(key), validate=_yaml_ok, deep=deep))
    return rep


# ============================================================================================ entry point
def check_data_root(root: str | os.PathLike, deep: bool = True) -> Report:
    """Recognise the datasets under ``root`` and check each sequence's files.

    Args:
        root: a folder holding one or more datasets (or a single sequence folder).
        deep: also open HDF5 files (dataset names only), parse small text/YAML files and compare
            counts; ``False`` checks existence only.

    Returns:
        A :class:`Report` (``.ok``, ``.to_text()``).

    Raises:
        FileNotFoundError: ``root`` is not a folder.

    Example:
        >>> import tempfile
        >>> check_data_root(tempfile.mkdtemp()).ok
        False
    """
    r = Path(root)
    if not r.is_dir():
        raise FileNotFoundError(f"data root not found (not a folder): {r}")
    report = Report(r)
    claimed: set[Path] = set()
    for d in _walk(r):
        if any(d == c or c in d.parents for c in claimed):
            continue
        meta_path = d / "meta.json"
        if meta_path.is_file():
            try:
                meta = json.loads(meta_path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                bad = CheckItem("meta.json", True, problem=f"bad JSON ({e})")
                rep = SequenceReport("simulated?", d.name, d, [bad])
                report.sequences.append(rep)
                claimed.add(d)
                continue
            if isinstance(meta, dict) and meta.get("format") == "evo_toolkit-sim":
                report.sequences.append(_check_sim(d, meta, deep))
                claimed.add(d)
                continue
        tartan = (d / f"image_{_CAM}").is_dir() or (d / f"pose_{_CAM}.txt").is_file()
        if re.fullmatch(r"P\d{3}", d.name) and tartan:
            report.sequences.append(_check_tartanair(d, deep))
            claimed.add(d)
            continue
        for ev_rel in ("events/left", "events_left"):
            if (d / ev_rel / "events.h5").is_file():
                report.sequences.append(_check_dsec(d, ev_rel, deep))
                claimed.add(d)
                break
        if d in claimed:
            continue
        try:
            files = sorted(f.name for f in d.iterdir() if f.is_file())
        except OSError:
            continue
        for name in files:
            if name.endswith("_data.hdf5"):
                report.sequences.append(_check_mvsec(d, name[: -len("_data.hdf5")], deep))
            m = re.fullmatch(r"(.+)1\.synced\.left_event\.hdf5", name)
            if m and m.group(1) == d.name:
                report.sequences.append(_check_vector(d, d.name, deep))
                claimed.add(d)
        if d in claimed:
            continue
        if (d / "metadata.yaml").is_file() and (any(d.glob("*.db3")) or any(d.glob("*.mcap"))):
            report.sequences.append(_check_camera(d, deep))  # a ROS 2 bag folder
            claimed.add(d)
            continue
        for name in files:
            if name.lower().endswith(_CAMERA_FILES) or name.lower() in ("events.txt", "events.csv"):
                report.sequences.append(_check_camera(d / name, deep))
    return report


#: Suffixes of camera recordings that ``check-data`` lists (text files only as events.txt/.csv).
_CAMERA_FILES = (".raw", ".dat", ".aedat4", ".bag", ".mcap", ".db3")


def _check_camera(path: Path, deep: bool) -> SequenceReport:
    """A camera recording (:mod:`evo_toolkit.formats.cameras`): header, sensor size, first events."""
    from evo_toolkit.formats.cameras import open_events

    detail, problem, fmt = "", "", "camera recording"
    try:
        reader = open_events(path)
        fmt = f"camera recording ({reader.format_name})"
        try:
            h, w = reader.sensor_size
            detail = f"{h}x{w} (height x width)"
        except DataFormatError:
            detail = "sensor size not in the file: convert with --height/--width"
        if deep and reader._size is not None:
            first = next(iter(reader.iter_chunks(chunk_events=100_000)), None)
            detail += f", first events from t = {int(first.t[0])} µs" if first is not None else ", no events"
    except (DataFormatError, OSError, ValueError) as e:
        problem = str(e)
    item = CheckItem(path.name, True, problem=problem, detail=detail, needed_by="evo-toolkit convert")
    return SequenceReport(fmt, path.name, path, [item])
