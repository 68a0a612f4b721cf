"""Result tables: the mean row, ``results.md`` / ``results.csv`` / ``results.json``."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from evo_toolkit.data.protocols import EvalProtocol
from evo_toolkit.utils.io import write_text_atomic

__all__ = ["mean_row", "write_tables"]


def mean_row(table: dict[str, dict[str, float]]) -> dict[str, float]:
    """The mean over a table's rows of every column (``num_samples`` summed, ``path_length_m`` left out)."""
    rows = list(table.values())
    keys = [k for k in rows[0] if k not in ("num_samples", "path_length_m")]
    mean = {k: sum(r[k] for r in rows) / len(rows) for k in keys}
    if "num_samples" in rows[0]:
        mean["num_samples"] = sum(r["num_samples"] for r in rows)
    return mean


def write_tables(
    results: dict[str, dict[str, dict[str, float]]], protocol: EvalProtocol, out_dir: Path
) -> None:
    """Write ``results.md`` (one table per method), ``results.csv`` (long format) and ``results.json``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    md = [f"# Evaluation: protocol `{protocol.name}`", "", protocol.notes, ""]
    rows_csv = []
    for method, table in results.items():
        cols = list(next(iter(table.values())).keys())
        md += [f"## {method}", "", "| sequence | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
        for seq, row in table.items():
            cells = [f"{row[c]:.4f}" if c in row else "" for c in cols]
            label = f"**{seq}**" if seq == "mean" else seq
            md.append(f"| {label} | " + " | ".join(cells) + " |")
            rows_csv += [
                {"method": method, "sequence": seq, "metric": c, "value": row[c]} for c in cols if c in row
            ]
        md.append("")
    write_text_atomic(out_dir / "results.md", "\n".join(md) + "\n")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["method", "sequence", "metric", "value"])
    w.writeheader()
    w.writerows(rows_csv)
    write_text_atomic(out_dir / "results.csv", buf.getvalue())
    write_text_atomic(
        out_dir / "results.json", json.dumps({"protocol": protocol.to_dict(), "results": results}, indent=2)
    )
