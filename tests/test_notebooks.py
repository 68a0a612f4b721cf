"""Execute the notebooks in ``notebooks/`` with nbclient and check the values they compute.

Each notebook ends with a cell printing ``NOTEBOOK_SUMMARY {json}``; the tests parse it. The kernel is
``python3`` (ipykernel in the venv), the working directory a temporary folder, and the notebooks write
only under ``$EVO_NOTEBOOK_OUTPUT`` (set here to a temporary folder). Any cell error fails the test.

Notebooks ``01``-``03`` run in the default suite on one small simulated sequence (120 x 160 px, 0.2 s,
ground truth at 40 Hz): the session fixture ``sim_output`` writes it once with ``write_sequence`` and
every notebook finds it finished and reuses it (same spec, same output folder; the notebooks'
``write_sequence`` call skips a finished folder and raises on a different spec, so the notebooks and
:data:`SPEC_KWARGS` cannot drift apart silently). ``04`` writes the sequence itself into a fresh folder
(the dataset engine end to end) and is marked slow.

Notebooks ``02`` and ``03`` use the shipped TartanEVO checkpoint when the package has one, else a
random small model; the tests accept both (``model_source``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
MARKER = "NOTEBOOK_SUMMARY "
TIMEOUT_S = 300
NOTEBOOK_NAMES = {
    "01_events_and_representations.ipynb",
    "02_flow.ipynb",
    "03_odometry.ipynb",
    "04_dataset_engine.ipynb",
}
# the SequenceSpec every notebook builds (keep in sync with their spec cells; a mismatch raises there)
SPEC_KWARGS: dict[str, Any] = dict(
    name="nb_room_fast", seed=7, height=120, width=160, duration_s=0.2, speed="fast", lighting="bright",
    scene="room", gt_rate_hz=40.0,
)


def _execute(name: str, workdir: Path, output: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Any, dict]:
    """Run ``notebooks/<name>`` in ``workdir`` with ``EVO_NOTEBOOK_OUTPUT=output``; return (nb, summary)."""
    path = NOTEBOOKS / name
    nb = nbformat.read(path, as_version=4)
    monkeypatch.setenv("EVO_NOTEBOOK_OUTPUT", str(output))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    # One intra-op thread: on a loaded 2-core machine torch's default (one per core) made the
    # renderer ~10x slower through oversubscription. The kernel inherits this environment.
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.setenv("MKL_NUM_THREADS", "1")
    client = nbclient.NotebookClient(
        nb, kernel_name="python3", timeout=TIMEOUT_S, resources={"metadata": {"path": str(workdir)}}
    )
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as e:  # the message holds the cell and the traceback
        pytest.fail(f"{name}: a cell failed:\n{e}")
    lines = [
        line
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if out.get("output_type") == "stream" and out.get("name") == "stdout"
        for line in out["text"].splitlines()
        if line.startswith(MARKER)
    ]
    if len(lines) != 1:
        pytest.fail(f"{name}: expected one '{MARKER.strip()}' line in the outputs, found {len(lines)}")
    return nb, json.loads(lines[0][len(MARKER) :])


def _images(nb: Any) -> int:
    return sum(
        1 for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})
    )


def _spec_dict() -> dict:
    from evo_toolkit.simulation.sequence import SequenceSpec

    return SequenceSpec(**SPEC_KWARGS).to_dict()


@pytest.fixture(scope="session")
def sim_output(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An output folder holding the notebooks' simulated sequence under ``sim/``, written once."""
    from evo_toolkit.simulation.sequence import SequenceSpec
    from evo_toolkit.simulation.writer import write_sequence

    out = tmp_path_factory.mktemp("notebook_outputs")
    write_sequence(SequenceSpec(**SPEC_KWARGS), out / "sim", progress=False)
    return out


def test_notebooks_are_stored_without_outputs() -> None:
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert cell.outputs == [], f"{path.name}: stored with outputs (clear them before committing)"
                assert cell.execution_count is None, f"{path.name}: stored with execution counts"
            src = cell.source
            assert "/work/" not in src and "/home/" not in src, f"{path.name}: absolute path in a cell"
    assert {p.name for p in NOTEBOOKS.glob("*.ipynb")} == NOTEBOOK_NAMES


def test_01_events_and_representations(
    sim_output: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    nb, s = _execute("01_events_and_representations.ipynb", tmp_path, sim_output, monkeypatch)
    # sections 1-6: the hand-made bar stream
    assert s["num_events"] > 10_000
    assert s["windows_partition"] is True
    assert s["h5_roundtrip"] is True
    assert (sim_output / "01_events" / "events.h5").is_file()
    assert s["voxel_shape"] == [15, 64, 96]
    assert s["voxel_mass_equals_polarity_sum"] is True
    assert s["histogram_total"] > 0
    # the bar moves 20 px in the 50 ms window; noise events pull the centroid a little
    assert 1.0 < s["leading_edge_px_per_bin"] < 1.6
    assert abs(s["normalized_nonzero_mean"]) < 1e-5
    assert abs(s["normalized_nonzero_std"] - 1.0) < 1e-4
    assert s["normalize_matches_functional"] is True
    assert s["zeros_stay_zero"] is True
    assert s["batch_equals_stack"] is True
    # sections 7-8: the simulated sequence
    assert s["sim_spec"] == _spec_dict()
    assert s["sim_sequence_reused"] is True
    assert s["sim_events_match_meta"] is True
    assert s["sim_sensor_size"] == [120, 160]
    assert 0.2 < s["sim_positive_fraction"] < 0.8
    assert s["sim_voxel_shape"] == [15, 120, 160]
    assert s["sim_window_events"] > 0
    assert s["sim_voxel_mass_equals_polarity_sum"] is True
    assert s["sim_histogram_total_equals_events"] is True
    assert s["sim_flow_mean_px"] > 0  # the camera moves
    assert _images(nb) >= 6
    assert not list(tmp_path.glob("outputs")), "notebook wrote outside EVO_NOTEBOOK_OUTPUT"


def test_02_flow(sim_output: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    nb, s = _execute("02_flow.ipynb", tmp_path, sim_output, monkeypatch)
    assert s["spec"] == _spec_dict() and s["sequence_reused"] is True
    assert s["model_source"] in ("shipped_checkpoint", "random_small")
    assert s["num_samples"] >= 3
    assert s["prediction_shape"] == [1, 2, 120, 160]  # padded to 128 x 160 inside, cropped back
    iters = s["iters"]
    assert iters >= 1 and len(s["aee_per_iteration"]) == iters
    assert s["aee_per_iteration"][-1] == pytest.approx(s["aee"], rel=1e-6)
    assert len(s["aee_per_sample"]) == s["num_samples"]
    for key in ("aee", "aee_events", "aee_zero_flow"):
        assert math.isfinite(s[key]) and s[key] >= 0, key
    assert all(math.isfinite(v) and v >= 0 for v in s["aee_per_iteration"] + s["aee_per_sample"])
    assert min(s["aee_per_sample"]) <= s["aee"] <= max(s["aee_per_sample"])
    assert s["aee_zero_flow"] > 0  # the sequence moves, so the zero-flow baseline has an error
    if s["model_source"] == "shipped_checkpoint":
        # a trained E-RAFT must beat predicting no motion on this (in-distribution) simulated sequence;
        # the checkpoint of this session gave 2.33 px against 4.69 px. A random model need not.
        assert s["aee"] < 0.75 * s["aee_zero_flow"], (s["aee"], s["aee_zero_flow"])
    assert s["aee_matches_functional"] is True
    assert 0 <= s["npe3_pct"] <= 100 and 0 <= s["accuracy_1px_pct"] <= 100
    assert (sim_output / "02_flow" / "flow_sample.png").is_file()
    assert _images(nb) >= 3
    assert not list(tmp_path.glob("outputs")), "notebook wrote outside EVO_NOTEBOOK_OUTPUT"


def test_03_odometry(sim_output: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    nb, s = _execute("03_odometry.ipynb", tmp_path, sim_output, monkeypatch)
    assert s["spec"] == _spec_dict() and s["sequence_reused"] is True
    assert s["model_source"] in ("shipped_checkpoint", "random_small")
    assert s["num_samples"] >= 3
    assert s["protocol"] == "tartanair_vo" and s["scale_source"] == "ground_truth"
    for key in ("ate_sim3_m", "rpe_trans_m", "rpe_rot_deg", "mpe_pct", "normalized_ape_sim3_pct"):
        assert math.isfinite(s[key]) and s[key] >= 0, key
    assert s["num_poses"] == s["num_samples"] + 1
    assert s["rpe_pairs"] == s["num_samples"]  # delta = 1 frame, consecutive pairs
    assert s["estimate_step_matches_gt"] is True  # scale_from_gt: every step has the GT length
    # the pose head on ground-truth flow: the shipped file's stage-1 head, or the model's own head
    gt = s["gt_flow"]
    assert gt["flow_source"] == "ground_truth"
    assert gt["pose_head"] == ("stage1" if s["model_source"] == "shipped_checkpoint" else "own")
    for key in ("ate_sim3_m", "mpe_pct", "rpe_rot_deg"):
        assert math.isfinite(gt[key]) and gt[key] >= 0, key
    assert (sim_output / "03_odometry" / "estimate_tum.txt").is_file()
    assert (sim_output / "03_odometry" / "reference_tum.txt").is_file()
    assert _images(nb) >= 1
    assert not list(tmp_path.glob("outputs")), "notebook wrote outside EVO_NOTEBOOK_OUTPUT"


@pytest.mark.slow
def test_04_dataset_engine(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"  # a fresh folder: the notebook writes the sequence itself
    work = tmp_path / "work"
    work.mkdir()
    nb, s = _execute("04_dataset_engine.ipynb", work, out, monkeypatch)
    assert s["spec"] == _spec_dict()
    seq = out / "sim" / s["sequence"]
    assert (seq / "meta.json").is_file() and (seq / "events_lcam_front" / "events.h5").is_file()
    assert 0.15 <= s["cp"] <= 1.0 and 0.15 <= s["cn"] <= 1.0 and abs(s["cp"] - s["cn"]) <= 0.05
    assert s["refractory_us"] == 1000
    assert s["render_rate_hz"] == 1000.0
    assert s["demo_events"] > 0
    assert s["demo_events_match_file"] is True
    assert s["num_events"] > 0 and s["stats_num_events"] == s["num_events"]
    assert s["num_frames"] == len(list((seq / "image_lcam_front").glob("*.png")))
    assert s["flow_png_max_error_px"] <= 1.0 / 128 + 1e-6  # TartanAir-v2 stores flow in 1/64 px
    assert s["flow_mean_px"] > 0
    assert (out / "stats" / "stats_dataset.png").is_file()
    assert _images(nb) >= 5
    assert not list(work.glob("outputs")), "notebook wrote outside EVO_NOTEBOOK_OUTPUT"
