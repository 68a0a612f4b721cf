"""Every recipe under ``recipes/`` parses, composes with the base presets and builds (``make check-recipes``).

LightningCLI recipes (those with ``model:``) go through the real entry point: ``evo-toolkit fit --config R
--print_config`` must exit 0 and print the resolved config, and :class:`~evo_toolkit.lit.cli.EvoCLI` with
``run=False`` must instantiate the model, the datamodule and the trainer once the data is pointed at
the tiny simulated dataset (no data is read: ``setup`` is not called). Evaluation recipes
(``recipes/eval/*.yaml``) load with :func:`evo_toolkit.evaluation.load_recipe` and name a registered
protocol whose task matches their methods.
"""

from __future__ import annotations

import sys
from pathlib import Path

import lightning as L
import pytest
import torch
import yaml

from evo_toolkit.data.protocols import get_protocol, list_protocols
from evo_toolkit.evaluation import load_recipe
from evo_toolkit.lit.cli import EvoCLI
from evo_toolkit.utils.errors import EvoToolkitError
from helpers_cli import run_cli, sim_data_args

REPO = Path(__file__).resolve().parents[1]
RECIPES = REPO / "recipes"
ALL_YAML = sorted(RECIPES.rglob("*.yaml"))
LIGHTNING_RECIPES = [p for p in ALL_YAML if "model" in (yaml.safe_load(p.read_text()) or {})]
EVAL_RECIPES = sorted((RECIPES / "eval").glob("*.yaml"))
BASE = RECIPES / "base"
DATA_PRESETS = sorted((RECIPES / "data").glob("*.yaml"))
LOGGER_PRESETS = sorted(BASE.glob("logger_*.yaml"))


class _WorseningModule(L.LightningModule):
    """A one-parameter module whose validation ``metric`` equals the epoch number (it never improves)."""

    def __init__(self, metric: str) -> None:
        super().__init__()
        self.metric = metric
        self.w = torch.nn.Parameter(torch.zeros(1))

    def training_step(self, batch, batch_idx):
        return (self.w - 1).pow(2).sum()

    def validation_step(self, batch, batch_idx):
        self.log(self.metric, float(self.current_epoch))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)

    def train_dataloader(self):
        return torch.utils.data.DataLoader(torch.zeros(2, 1), batch_size=2)

    def val_dataloader(self):
        return torch.utils.data.DataLoader(torch.zeros(2, 1), batch_size=2)


def _ids(paths):
    return [str(p.relative_to(RECIPES)) for p in paths]


def _rel(p: Path) -> str:
    return str(p.relative_to(REPO))


def _presets(recipe: Path) -> list[Path]:
    """The preset files a recipe names under ``presets:`` (relative to the recipe), in their order."""
    return [(recipe.parent / p).resolve() for p in yaml.safe_load(recipe.read_text()).get("presets", [])]


def _composed_trainer(recipe: Path) -> dict:
    """The trainer a recipe declares once its presets are applied before it (their values, then its own).

    A logger without ``class_path`` updates the ``init_args`` of the preset's logger (jsonargparse's
    rule for a subclass spec given again without its class).
    """
    out: dict = {}
    for path in [*_presets(recipe), recipe]:
        for key, value in yaml.safe_load(path.read_text()).get("trainer", {}).items():
            prev = out.get(key)
            if isinstance(prev, dict) and isinstance(value, dict) and "class_path" not in value:  # the logger
                value = {**prev, "init_args": {**prev.get("init_args", {}), **value.get("init_args", {})}}
            out[key] = value
    return out


@pytest.fixture(autouse=True)
def _in_repo(monkeypatch):
    # recipes use relative paths (runs/, outputs/): resolve them against the repository, write nothing
    monkeypatch.chdir(REPO)
    monkeypatch.setattr(sys, "argv", ["evo-toolkit"])  # EvoCLI(args=...) below: no pytest argv mixed in


def test_recipes_use_the_data_presets():
    """The recipes whose data is a preset name the preset file instead of a copy of its block."""
    for recipe, preset in (
        ("flow/pretrain_eraft_small.yaml", "sim_small.yaml"),
        ("flow/pretrain_eraft.yaml", "tartanair_v2.yaml"),
        ("pose/test_tartanevo.yaml", "sim_small.yaml"),
    ):
        assert yaml.safe_load((RECIPES / recipe).read_text())["data"] == f"../data/{preset}", recipe
    readme = (REPO / "README.md").read_text()
    for p in DATA_PRESETS:  # used by a recipe or named in the README
        assert any(p.name in r.read_text() for r in LIGHTNING_RECIPES) or p.name in readme, p


def test_recipe_inventory():
    """The recipe folders hold what the Makefile and the docs promise (a lost file fails here)."""
    assert {p.name for p in LIGHTNING_RECIPES} >= {
        "pretrain_eraft.yaml",
        "pretrain_eraft_small.yaml",
        "stage1_gt_flow.yaml",
        "stage2_frozen_flow.yaml",
    }
    assert {p.stem for p in EVAL_RECIPES} >= {
        "flow_dsec", "flow_mvsec", "vo_mvsec", "vo_tartanair", "vo_vector"
    }
    for p in ALL_YAML:  # every file is a mapping (a recipe or a preset), not an empty/broken file
        assert isinstance(yaml.safe_load(p.read_text()), dict), p


@pytest.mark.parametrize("recipe", LIGHTNING_RECIPES, ids=_ids(LIGHTNING_RECIPES))
class TestLightningRecipe:
    def test_print_config(self, recipe):
        code, out, err = run_cli(["fit", "--config", _rel(recipe), "--print_config"])
        assert code == 0, err
        printed = yaml.safe_load(out)
        declared = yaml.safe_load(recipe.read_text())
        assert printed["model"]["class_path"] == declared["model"]["class_path"]
        data = declared["data"]
        if isinstance(data, str):  # a data preset, named by its path relative to the recipe
            data = yaml.safe_load((recipe.parent / data).read_text())
        assert printed["data"]["class_path"] == data["class_path"]
        # recipe values survive the round trip through jsonargparse (no silent coercion or drop), and the
        # trainer holds its presets' values where the recipe sets none (the composition guard)
        for key, value in declared["model"]["init_args"].items():
            if not isinstance(value, dict):
                assert printed["model"]["init_args"][key] == value, key
        for key, value in _composed_trainer(recipe).items():
            if isinstance(value, dict):  # the logger: the preset's class with the recipe's init_args
                assert printed["trainer"][key]["class_path"] == value["class_path"], key
                for arg, v in value.get("init_args", {}).items():
                    assert printed["trainer"][key]["init_args"][arg] == v, (key, arg)
            elif not isinstance(value, list):
                assert printed["trainer"][key] == value, key
        assert "presets" not in printed  # read before parsing; the printed config holds the values

    def test_builds_on_tiny_data(self, recipe, tmp_path):
        # the CPU preset last, so the GPU recipe builds here too
        args = ["--config", _rel(recipe), "--config", _rel(BASE / "trainer_cpu.yaml")]
        args += sim_data_args(tmp_path / "sim")
        cli = EvoCLI(args=args, run=False)
        declared = yaml.safe_load(recipe.read_text())
        assert type(cli.model).__name__ == declared["model"]["class_path"].rsplit(".", 1)[-1]
        assert type(cli.datamodule).__name__ == "SimulatedDataModule"
        assert cli.datamodule.root == tmp_path / "sim"
        assert (cli.datamodule.hparams.height, cli.datamodule.hparams.width) == (128, 128)
        assert cli.datamodule.crop_size is None  # no crop left over from the recipe's own data
        assert cli.trainer.accelerator.__class__.__name__ == "CPUAccelerator"
        assert cli.trainer.default_root_dir == declared["trainer"]["default_root_dir"]  # the preset keeps it
        assert not (tmp_path / "sim").exists()  # building writes no data (prepare_data does)
        n_trainable = sum(p.numel() for p in cli.model.parameters() if p.requires_grad)
        assert n_trainable > 0

    def test_best_and_last_checkpoints(self, recipe, tmp_path):
        """Two ModelCheckpoints in one folder: the best epoch by the monitor, and last.ckpt always.

        (Lightning writes a monitored callback's ``save_last`` file only when the metric improves,
        so one callback alone would resume a killed run from its last improvement.) Checked on this
        Lightning version with the recipe's own callback arguments and a metric that only worsens.
        """
        from lightning.pytorch.callbacks import ModelCheckpoint

        if "callbacks" not in yaml.safe_load(recipe.read_text())["trainer"]:
            pytest.skip("a test recipe (Trainer.test): it writes no checkpoints")
        declared = yaml.safe_load(recipe.read_text())["trainer"]["callbacks"]
        args = [c.get("init_args", {}) for c in declared if c["class_path"].endswith(".ModelCheckpoint")]
        monitored = [a for a in args if a.get("monitor")]
        last = [a for a in args if not a.get("monitor")]
        assert len(monitored) == 1 and len(last) == 1, args
        assert last[0]["filename"] == "last" and not monitored[0].get("save_last")
        assert monitored[0].get("dirpath") == last[0].get("dirpath")
        if "every_n_train_steps" in last[0]:  # the GPU recipe's step interval, shrunk to this run
            last = [{**last[0], "every_n_train_steps": 1}]
        callbacks = [ModelCheckpoint(**{**a, "dirpath": tmp_path}) for a in monitored + last]
        metric = monitored[0]["monitor"]
        trainer = L.Trainer(max_epochs=3, callbacks=callbacks, logger=False, enable_progress_bar=False,
                            enable_model_summary=False, limit_train_batches=1, limit_val_batches=1)
        trainer.fit(_WorseningModule(metric))
        epochs = {p.name: torch.load(p, weights_only=False)["epoch"] for p in tmp_path.glob("*.ckpt")}
        assert epochs.pop("last.ckpt") == 2
        assert list(epochs.values()) == [0]  # the best (lowest) epoch of a metric that rose each epoch

    def test_compose_with_base_presets(self, recipe):
        # documented order: presets first, the recipe's own values win
        code, out, err = run_cli(
            ["fit", "--config", _rel(BASE / "trainer_cpu.yaml"), "--config", _rel(recipe), "--print_config"]
        )
        assert code == 0, err
        printed = yaml.safe_load(out)["trainer"]
        cpu = yaml.safe_load((BASE / "trainer_cpu.yaml").read_text())["trainer"]
        composed = _composed_trainer(recipe)  # the recipe and its own presets, given after the CPU preset
        for key, value in cpu.items():
            assert printed[key] == composed.get(key, value), key
        # the debug preset on top turns the recipe into a smoke run
        code, out, err = run_cli(
            ["fit", "--config", _rel(recipe), "--config", _rel(BASE / "debug.yaml"), "--print_config"]
        )
        assert code == 0, err
        printed = yaml.safe_load(out)["trainer"]
        assert printed["fast_dev_run"] is True  # (fast_dev_run itself disables logging and checkpoints)


@pytest.mark.parametrize("recipe", LIGHTNING_RECIPES, ids=_ids(LIGHTNING_RECIPES))
def test_recipe_composes_the_base_presets(recipe):
    """A recipe names its trainer (and logger) preset instead of copying the preset's block."""
    presets = _presets(recipe)
    assert all(p.is_file() and p.parent == BASE for p in presets), presets
    composed = _composed_trainer(recipe)
    on_gpu = composed.get("accelerator") in ("gpu", "cuda", "auto")
    assert [p.name for p in presets if p.name.startswith("trainer_")] == [
        "trainer_gpu.yaml" if on_gpu else "trainer_cpu.yaml"
    ]
    if composed.get("logger") is not False:  # a training recipe: the offline W&B policy in one place
        assert BASE / "logger_wandb.yaml" in presets
    own = yaml.safe_load(recipe.read_text())["trainer"]
    for preset in presets:  # nothing copied back: a value the recipe sets is not its preset's value
        for key, value in yaml.safe_load(preset.read_text())["trainer"].items():
            assert key == "logger" or key not in own or own[key] != value, (preset.name, key)


@pytest.mark.parametrize("logger", LOGGER_PRESETS, ids=_ids(LOGGER_PRESETS))
def test_logger_presets_compose(logger):
    # the recipe names a WandbLogger: switching class_path must not keep its init_args (Lightning #15796)
    recipe = _rel(RECIPES / "flow" / "pretrain_eraft_small.yaml")
    code, out, err = run_cli(["fit", "--config", recipe, "--config", _rel(logger), "--print_config"])
    assert code == 0, err
    printed = yaml.safe_load(out)["trainer"]["logger"]
    wanted = yaml.safe_load(logger.read_text())["trainer"]["logger"]
    assert printed["class_path"] == wanted["class_path"]
    for key, value in wanted["init_args"].items():
        assert printed["init_args"][key] == value, key


@pytest.mark.parametrize("preset", DATA_PRESETS, ids=_ids(DATA_PRESETS))
def test_data_presets_compose(preset):
    # a data preset is the value of the data argument: `--data PRESET` on the command line, or
    # `data: ../data/PRESET` inside a recipe (as pretrain_eraft_small.yaml does)
    code, out, err = run_cli(
        ["fit", "--config", _rel(RECIPES / "flow" / "pretrain_eraft_small.yaml"), "--data", _rel(preset),
         "--print_config"]
    )
    assert code == 0, err
    printed = yaml.safe_load(out)["data"]
    wanted = yaml.safe_load(preset.read_text())
    assert printed["class_path"] == wanted["class_path"]
    for key, value in wanted["init_args"].items():
        assert printed["init_args"][key] == value, key


def test_bad_override_is_a_clear_error():
    recipe = _rel(RECIPES / "flow" / "pretrain_eraft_small.yaml")
    bad = ["--model.init_args.scheduler", "cosine"]  # not one of the Literal options
    code, _, err = run_cli(["fit", "--config", recipe, *bad, "--print_config"])
    assert code != 0
    assert "scheduler" in err and "Traceback" not in err
    code, _, err = run_cli(["fit", "--config", "recipes/flow/no_such_recipe.yaml", "--print_config"])
    assert code != 0
    assert "no_such_recipe.yaml" in err and "Traceback" not in err

def test_missing_preset_is_a_clear_error(tmp_path):
    recipe = tmp_path / "r.yaml"
    recipe.write_text("presets: [../base/trainer_tpu.yaml]\n")
    code, _, err = run_cli(["fit", "--config", str(recipe), "--print_config"])
    assert code == 2 and "Traceback" not in err
    assert "r.yaml: preset '../base/trainer_tpu.yaml' not found" in err


@pytest.mark.parametrize("recipe", EVAL_RECIPES, ids=_ids(EVAL_RECIPES))
def test_eval_recipe_loads(recipe):
    r = load_recipe(recipe)
    protocol = get_protocol(r["protocol"])
    assert r["protocol"] in list_protocols()
    kinds = {m["kind"] for m in r["methods"]}
    assert kinds == {protocol.task}, f"{recipe.name}: methods {kinds} under a {protocol.task} protocol"
    assert not Path(r["output_dir"]).is_absolute()  # no absolute paths in recipes (docs/conventions.md)
    assert not Path(r["dataset"]["init_args"]["root"]).is_absolute()
    # the dataset class resolves and takes the recipe's init arguments (and the per-sequence one)
    import importlib
    import inspect

    module, name = r["dataset"]["class_path"].rsplit(".", 1)
    cls = getattr(importlib.import_module(module), name)
    params = inspect.signature(cls.__init__).parameters
    for key in r["dataset"]["init_args"]:
        assert key in params, f"{recipe.name}: {name} has no argument {key!r}"
    if r.get("sequences"):
        assert r.get("sequence_arg", "sequences") in params
    # overrides apply (and the protocol is re-checked after them)
    r2 = load_recipe(recipe, ["output_dir=elsewhere", "dataset.init_args.root=/data/x"])
    assert r2["output_dir"] == "elsewhere" and r2["dataset"]["init_args"]["root"] == "/data/x"
    assert r["output_dir"] != "elsewhere"  # the first load is untouched
    with pytest.raises((ValueError, EvoToolkitError), match="protocol"):
        load_recipe(recipe, ["protocol=no_such_protocol"])
