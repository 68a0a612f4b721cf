"""Fuzz: evaluation recipes (``load_recipe``) on mutated copies of the shipped recipes, and overrides.

``load_recipe`` documents ``ValueError`` (a toolkit error is one too) naming the recipe file, or the
override, and the field; a recipe it accepts must have the checked fields.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import strategies as st

from evo_toolkit.evaluation import METHOD_KINDS, load_recipe

from .counter import count_case
from .harness import CASE_TIMEOUT_S, _time_limit, fuzz_tests, mutate_text

RECIPES = sorted((Path(__file__).resolve().parents[2] / "recipes" / "eval").glob("*.yaml"))


def _load_checked(path: Path, overrides: list[str]) -> None:
    count_case("recipes: load_recipe")
    try:
        with _time_limit(CASE_TIMEOUT_S):
            r = load_recipe(path, overrides)
    except FileNotFoundError:
        return
    except ValueError as e:  # documented; the message must say where
        msg = str(e)
        named = path.name in msg or any(o in msg or repr(o) in msg for o in overrides)
        assert named, f"error names neither file nor override: {e}"
        return
    assert isinstance(r, dict)
    for key in ("protocol", "dataset", "methods", "output_dir"):
        assert key in r
    assert all(isinstance(m, dict) and m["kind"] in METHOD_KINDS for m in r["methods"])


def _recipe_body(tmp_path_factory, recipe, data) -> None:
    d = tmp_path_factory.getbasetemp() / "fuzz_recipes"
    d.mkdir(exist_ok=True)
    f = d / RECIPES[recipe].name
    f.write_bytes(data.draw(mutate_text(RECIPES[recipe].read_text())).encode("utf-8", "surrogatepass"))
    _load_checked(f, [])


_fast, _slow = fuzz_tests(60, 600, recipe=st.sampled_from(range(len(RECIPES))), data=st.data())(_recipe_body)
test_recipes = _fast
test_recipes_slow = _slow

_KEYS = st.sampled_from(
    ["protocol", "methods", "methods.0", "methods.0.kind", "methods.5.name", "dataset", "dataset.class_path",
     "dataset.init_args.root", "output_dir", "methods.-1.flow_source", "methods.0.pose_head", "", ".",
     "methods.x", "a.b.c"]
)  # fmt: skip
_VALUES = st.sampled_from(
    ["null", "[]", "{}", "1", "flow", "odometry", "[1, 2]", "{a: 1}", "'", "[", "&a [*a]",
     "!!python/object:os.system", "ground_truth", "stage1", "x" * 1000]
)  # fmt: skip


def _override_body(recipe, overrides) -> None:
    _load_checked(RECIPES[recipe], overrides)


test_recipe_overrides, test_recipe_overrides_slow = fuzz_tests(
    100,
    1000,
    recipe=st.sampled_from(range(len(RECIPES))),
    overrides=st.lists(st.one_of(st.tuples(_KEYS, _VALUES).map("=".join), st.text(max_size=12)), max_size=3),
)(_override_body)


def test_recipes_found() -> None:
    assert RECIPES, "no recipes/eval/*.yaml to fuzz"
    for r in RECIPES:
        load_recipe(r)


pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")
