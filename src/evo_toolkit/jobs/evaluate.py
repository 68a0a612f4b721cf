"""``evo-toolkit evaluate``: run an evaluation recipe and print its tables."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["evaluate_command"]


def evaluate_command(
    recipe: str, overrides: Sequence[str] = (), output_dir: str | None = None
) -> dict[str, dict[str, dict[str, float]]]:
    """:func:`evo_toolkit.evaluation.run_evaluation`, then one printed table per method.

    Args:
        recipe: ``recipes/eval/<name>.yaml``.
        overrides: ``KEY=VALUE`` recipe overrides.
        output_dir: shortcut for the override ``output_dir=...``.

    Returns:
        method -> sequence -> metrics.
    """
    from evo_toolkit.evaluation import run_evaluation

    items = list(overrides)
    if output_dir:
        items.append(f"output_dir={output_dir}")
    results = run_evaluation(recipe, items)
    for method, table in results.items():
        print(f"== {method}")
        cols = list(next(iter(table.values())).keys())
        print(f"{'sequence':28s} " + " ".join(f"{c:>14s}" for c in cols))
        for seq, row in table.items():
            print(f"{seq:28s} " + " ".join(f"{row.get(c, float('nan')):14.4f}" for c in cols))
    return results
