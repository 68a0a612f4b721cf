"""Shared test fixtures (kornia style): ``--device`` / ``--dtype`` options, seeded CPU RNG, wandb off."""

from __future__ import annotations

import os

import pytest
import torch

# Fuzz-suite case counts per reader (tests/fuzz/counter.py): merged from xdist workers, printed at the end.
from fuzz.counter import pytest_sessionfinish, pytest_terminal_summary, pytest_testnodedown  # noqa: F401


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--device",
        default=os.environ.get("EVO_TEST_DEVICE", "cpu"),
        help="device for device-parametrised tests: cpu | cuda | all",
    )
    parser.addoption(
        "--dtype",
        default=os.environ.get("EVO_TEST_DTYPE", "float32"),
        help="dtype for dtype-parametrised tests: float32 | float64 | all",
    )


def _devices(config: pytest.Config) -> list[str]:
    opt = config.getoption("--device")
    names = ["cpu", "cuda"] if opt == "all" else [opt]
    return names


def _dtypes(config: pytest.Config) -> list[str]:
    opt = config.getoption("--dtype")
    return ["float32", "float64"] if opt == "all" else [opt]


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "device" in metafunc.fixturenames:
        metafunc.parametrize("device", _devices(metafunc.config), indirect=True)
    if "dtype" in metafunc.fixturenames:
        metafunc.parametrize("dtype", _dtypes(metafunc.config), indirect=True)


@pytest.fixture
def device(request: pytest.FixtureRequest) -> torch.device:
    name = request.param
    if name.startswith("cuda") and not torch.cuda.is_available():
        pytest.skip("CUDA not available")
    return torch.device(name)


@pytest.fixture
def dtype(request: pytest.FixtureRequest) -> torch.dtype:
    return {"float32": torch.float32, "float64": torch.float64}[request.param]


@pytest.fixture(autouse=True)
def _offline_and_seeded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WANDB_MODE", "disabled")
    monkeypatch.setenv("WANDB_SILENT", "true")
    torch.manual_seed(0)


@pytest.fixture
def rng() -> torch.Generator:
    """A seeded CPU generator: make random data on CPU, then move it to the device."""
    g = torch.Generator()
    g.manual_seed(1234)
    return g
