"""Execute the notebooks in ``notebooks/`` with nbclient and check the values they compute.

Each notebook ends with a cell printing ``NOTEBOOK_SUMMARY {json}``; the tests parse it. The kernel is
``python3`` (ipykernel in the venv), the working directory a temporary folder, and the notebooks write
only under ``$EVO_NOTEBOOK_OUTPUT`` (set here to a temporary folder). Any cell error fails the test.

``01`` runs in the default suite (a few seconds); ``02`` and ``03`` render and simulate a sequence
(~20-40 s each on one core) and are marked slow. When both run in one session, ``03`` reuses the
sequence ``02`` wrote (same spec, same output folder; ``write_sequence`` skips a finished folder).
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


@pytest.fixture(scope="module")
def shared_output(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One output folder for the whole module, so notebook 03 can reuse notebook 02's sequence."""
    return tmp_path_factory.mktemp("notebook_outputs")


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
    assert {p.name for p in NOTEBOOKS.glob("*.ipynb")} >= {
        "01_events_and_representations.ipynb",
        "02_dataset_engine.ipynb",
        "03_flow_and_odometry.ipynb",
    }


def test_01_events_and_representations(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    nb, s = _execute("01_events_and_representations.ipynb", tmp_path, out, monkeypatch)
    assert s["num_events"] > 10_000
    assert s["windows_partition"] is True
    assert s["h5_roundtrip"] is True
    assert (out / "01_events" / "events.h5").is_file()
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
    assert _images(nb) >= 4
    assert not list(tmp_path.glob("outputs")), "notebook wrote outside EVO_NOTEBOOK_OUTPUT"


@pytest.mark.slow
def test_02_dataset_engine(shared_output: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    nb, s = _execute("02_dataset_engine.ipynb", tmp_path, shared_output, monkeypatch)
    seq = shared_output / "sim" / s["sequence"]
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
    assert (shared_output / "stats" / "stats_dataset.png").is_file()
    assert _images(nb) >= 5
    assert not list(tmp_path.glob("outputs")), "notebook wrote outside EVO_NOTEBOOK_OUTPUT"


@pytest.mark.slow
def test_03_flow_and_odometry(shared_output: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    nb, s = _execute("03_flow_and_odometry.ipynb", tmp_path, shared_output, monkeypatch)
    assert s["model_source"] in ("shipped_checkpoint", "random_small")
    assert s["num_samples"] >= 3
    assert s["protocol"] == "tartanair_vo" and s["scale_source"] == "ground_truth"
    for key in ("epe", "epe_zero_flow", "ate_sim3_m", "rpe_trans_m", "rpe_rot_deg", "mpe_pct"):
        assert math.isfinite(s[key]) and s[key] >= 0, key
    assert s["epe_zero_flow"] > 0  # the sequence moves, so the zero-flow baseline has an error
    assert s["num_poses"] == s["num_samples"] + 1
    assert s["estimate_step_matches_gt"] is True  # scale_from_gt: every step has the GT length
    assert (shared_output / "03_odometry" / "estimate_tum.txt").is_file()
    assert _images(nb) >= 2
    assert not list(tmp_path.glob("outputs")), "notebook wrote outside EVO_NOTEBOOK_OUTPUT"
