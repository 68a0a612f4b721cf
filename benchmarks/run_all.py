"""Run every benchmark and write ONE table (Markdown + JSON) under ``outputs/bench/``.

Each benchmark runs in its own process (``--device`` passed on, results as JSON rows) with its
short default settings; the table lists every ratio (reference time / our time, > 1 = ours faster),
the goal where there is one, and the machine: CPU model, threads, torch / numpy / numba versions.

    python benchmarks/run_all.py [--device cpu|cuda] [--out outputs/bench] [--only representations,metrics]

With ``--only`` the named benchmarks replace their rows in the existing table; the others are kept.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from _common import machine, write_json  # noqa: E402

#: benchmark -> extra arguments of its short default run
BENCHMARKS: dict[str, list[str]] = {
    "representations": ["--events", "1000000", "--repeats", "3"],
    "metrics": ["--poses", "100000", "--repeats", "3"],
    "flow": ["--repeats", "3"],
    "simulation": ["--sizes", "240x320", "--frames", "40"],
    "render": ["--sizes", "120x160", "--frames", "20", "--seeds", "3"],
    "camera_readers": ["--events", "2000000"],
    "sampling": ["--speeds", "slow", "fast", "--duration-s", "1.0"],
}
#: benchmarks without a ``--device`` option (CPU-only file readers)
CPU_ONLY = ("camera_readers",)


def _render_rows(payload: dict) -> list[dict]:
    """bench_render's own JSON -> table rows (ours = baked renderer, reference = the per-pixel one)."""
    rows = []
    for r in payload.get("results", []):
        rows.append(
            {
                "benchmark": "render",
                "case": f"render {int(r['height'])}x{int(r['width'])} seed {int(r['seed'])}",
                "ours": "baked atlas",
                "reference": "reference renderer",
                "ours_s": 1.0 / r["fps_baked"],
                "ref_s": 1.0 / r["fps_reference"],
                "ratio": r["speedup_baked"],
                "goal": None,
                "met": None,
                "note": f"s per frame; max|diff| {r['diff_max']:.3f}",
            }
        )
    return rows


def _reader_rows(payload: list) -> list[dict]:
    """bench_camera_readers' JSON -> table rows (one per file and other reader)."""
    rows = []
    for r in payload:
        for cname, c in r.get("candidates", {}).items():
            rows.append(
                {
                    "benchmark": "camera readers",
                    "case": f"{r['file']}, {r['events']:,} events",
                    "ours": "evo_toolkit",
                    "reference": cname,
                    "ours_s": r["ours_s"],
                    "ref_s": c["seconds"],
                    "ratio": c["seconds"] / r["ours_s"],
                    "goal": None,
                    "met": None,
                    "note": c["agree"],
                }
            )
    return rows


def run_one(name: str, device: str, raw_dir: str) -> tuple[list[dict], float, str]:
    """Run ``bench_<name>.py``; returns its rows, wall seconds and (on failure) the error tail."""
    path = os.path.join(raw_dir, f"{name}.json")
    dev = [] if name in CPU_ONLY else ["--device", device]
    cmd = [sys.executable, os.path.join(HERE, f"bench_{name}.py"), *dev, "--json", path, *BENCHMARKS[name]]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    sys.stdout.write(proc.stdout)
    if proc.returncode != 0 or not os.path.exists(path):
        return [], wall, (proc.stderr or proc.stdout)[-2000:]
    with open(path) as f:
        payload = json.load(f)
    adapters = {"render": _render_rows, "camera_readers": _reader_rows}
    rows = adapters[name](payload) if name in adapters else payload["rows"]
    for r in rows:
        r["source"] = name
    return rows, wall, ""


def _cpu(r: dict) -> str:
    return "" if r.get("cpu_ratio") is None else f"{r['cpu_ratio']:.2f}x"


def markdown(info: dict, rows: list[dict], walls: dict[str, float], errors: dict[str, str]) -> str:
    """The Markdown table of one run."""
    head = [
        f"Machine: {info['cpu']}, {info['cpu_count']} cores, {info['torch_threads']} torch threads"
        + (f", GPU {info['gpu']}" if info.get("gpu") else "")
        + f"; device `{info['device']}`; torch {info['torch']}, numpy {info['numpy']}, "
        f"numba {info['numba']}, Python {info['python']}; "
        f"load average {info['load_average_1min_at_start']:.1f} at the start.",
        "",
        "Ratio = reference time / our time (> 1: ours faster), best wall time of interleaved repeats in one "
        "process; CPU-time ratio: the same with process CPU time (all threads), less sensitive to other jobs "
        "on a shared machine. Goals are judged on the wall-time ratio.",
        "",
        "| benchmark | case | ours | reference | ours [ms] | reference [ms] | ratio | CPU-time ratio | goal "
        "| notes |",
        "|---|---|---|---|---:|---:|---:|---:|---|---|",
    ]
    lines = []

    def cell(v: object) -> str:
        return str(v).replace("|", "\\|")  # "max|diff|" must not split a Markdown cell

    for r in rows:
        goal = "" if r.get("goal") is None else f">= {r['goal']:g}x " + ("met" if r["met"] else "**not met**")
        lines.append(
            f"| {cell(r['benchmark'])} | {cell(r['case'])} | {cell(r['ours'])} | {cell(r['reference'])} | "
            f"{r['ours_s'] * 1e3:.2f} | {r['ref_s'] * 1e3:.2f} | {r['ratio']:.2f}x | {_cpu(r)} | {goal} | "
            f"{cell(r.get('note', ''))} |"
        )
    tail = ["", "Wall time per benchmark: " + ", ".join(f"{k} {v:.0f} s" for k, v in walls.items()) + "."]
    for k, v in errors.items():
        tail.append(f"\n**{k} failed:**\n```\n{v}\n```")
    return "\n".join(head + lines + tail) + "\n"


def _write_md(out: str, md: str) -> None:
    tmp = os.path.join(out, "bench.md.tmp")
    with open(tmp, "w") as f:
        f.write(md)
    os.replace(tmp, os.path.join(out, "bench.md"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="cpu | cuda")
    ap.add_argument("--out", default="outputs/bench", help="output folder")
    ap.add_argument("--only", default=None, help="comma-separated subset of " + ",".join(BENCHMARKS))
    ap.add_argument(
        "--render", action="store_true", help="only rewrite bench.md from the existing bench.json"
    )
    args = ap.parse_args(argv)
    if args.render:
        with open(os.path.join(args.out, "bench.json")) as f:
            old = json.load(f)
        _write_md(
            args.out, markdown(old["machine"], old["rows"], old.get("wall_s", {}), old.get("errors", {}))
        )
        return 0
    names = list(BENCHMARKS) if args.only is None else [n for n in args.only.split(",") if n]
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        raise SystemExit(f"unknown benchmark(s) {unknown}; choose from {list(BENCHMARKS)}")
    raw = os.path.join(args.out, "raw")
    os.makedirs(raw, exist_ok=True)
    info = machine(torch.device(args.device))
    rows: list[dict] = []
    walls: dict[str, float] = {}
    errors: dict[str, str] = {}
    previous = os.path.join(args.out, "bench.json")
    if args.only is not None and os.path.exists(previous):
        # a partial run replaces its own rows in the last table and keeps the others
        with open(previous) as f:
            old = json.load(f)
        rows = [
            r for r in old.get("rows", []) if r.get("source", r["benchmark"].replace(" ", "_")) not in names
        ]
        walls = {k: v for k, v in old.get("wall_s", {}).items() if k not in names}
    for name in names:
        print(f"== {name}", flush=True)
        r, wall, err = run_one(name, args.device, raw)
        rows += r
        walls[name] = wall
        if err:
            errors[name] = err
            print(f"{name} FAILED:\n{err}", file=sys.stderr)
    write_json(
        os.path.join(args.out, "bench.json"),
        {"machine": info, "rows": rows, "wall_s": walls, "errors": errors},
    )
    md = markdown(info, rows, walls, errors)
    _write_md(args.out, md)
    print(md)
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
