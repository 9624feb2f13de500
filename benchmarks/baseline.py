"""Baseline cost of the steady solve on the three paper scenes, and the influence of the outer radius.

    python benchmarks/baseline.py            # writes benchmarks/baseline.{json,md,png}, outer_radius.{json,md}

Times are wall seconds on the machine that ran it (see machine in the JSON); compare ratios within one run.
"""

from __future__ import annotations

import platform
import sys
import tempfile
import time
from pathlib import Path

import fem_couette
from fem_couette.output.files import write_json, write_solution

HERE = Path(__file__).resolve().parent
SCENES = HERE.parent / "demos" / "scenes"
PHASES = ("mesh", "setup", "residual_assembly", "jacobian_assembly", "factorisation", "linear_solve",
          "analysis", "output")


def run(scene) -> dict:
    t0 = time.perf_counter()
    sol = fem_couette.solve(scene)
    with tempfile.TemporaryDirectory() as tmp:
        write_solution(sol, Path(tmp) / "out")
    wall = time.perf_counter() - t0
    q = sol.qoi
    t = vars(sol.timings)
    return {
        "scene": scene.name, "H/R_s": scene.geometry.fill_height / scene.geometry.disc_radius,
        "R_o/R_s": scene.geometry.outer_radius / scene.geometry.disc_radius,
        "dofs": sol.dofs, "cells": sol.section.mesh.topology.index_map(2).size_global,
        "newton_total": sol.continuation.iterations,
        "newton_per_stage": [s.iterations for s in sol.continuation.stages],
        "precession": q["precession"], "regime": q["regime"],
        "surface_band": q["surface_band"], "axis_band": q["axis_band"], "torque": q["torque"],
        "wall": wall,
        "phases": {k: t[k] for k in PHASES},
        "other": wall - sum(t[k] for k in PHASES),
    }


def table(rows: list[dict], keys: list[str]) -> str:
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row, k) for k in keys) + " |")
    return "\n".join(lines)


def _cell(row, key):
    if key in PHASES:
        return f"{row['phases'][key]:.2f}"
    value = row
    for part in key.split(":"):
        value = value.get(part) if isinstance(value, dict) else None
    if isinstance(value, float):
        return f"{value:.4g}"
    return "-" if value is None else str(value)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    bottom = [0.0] * len(rows)
    for phase in (*PHASES, "other"):
        values = [r["phases"][phase] if phase != "other" else r["other"] for r in rows]
        ax.barh([r["scene"] for r in rows], values, left=bottom, label=phase.replace("_", " "))
        bottom = [b + v for b, v in zip(bottom, values)]
    ax.set_xlabel("wall time (s)")
    ax.set_title("Steady solve, baseline: where the time goes")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    machine = {"python": sys.version.split()[0], "platform": platform.platform(), "processor": platform.processor()}
    rows = [run(fem_couette.load_scene(SCENES / f"paper_{n}.toml")) for n in ("open", "transition", "closed")]
    write_json(HERE / "baseline.json", {"machine": machine, "rows": rows})
    keys = ["scene", "H/R_s", "dofs", "newton_total", "precession", "regime", "surface_band:centre/R_s",
            "surface_band:width/R_s", "axis_band:centre/R_s", "torque:reaction", "torque:relative_difference",
            "wall", *PHASES]
    (HERE / "baseline.md").write_text("# Baseline: the three paper scenes (P2, graded mesh, eps = 1e-4 Omega_0)\n\n"
                                      + table(rows, keys) + "\n\nTimes in seconds.\n")
    plot(rows, HERE / "baseline.png")

    outer = []
    for name in ("open", "transition"):
        for ratio in (1.25, 1.5, 2.0):
            scene = fem_couette.load_scene(SCENES / f"paper_{name}.toml", {"geometry.outer_radius": ratio * 0.09})
            outer.append(run(scene))
    write_json(HERE / "outer_radius.json", {"machine": machine, "rows": outer})
    keys = ["scene", "R_o/R_s", "dofs", "precession", "regime", "surface_band:centre/R_s", "surface_band:width/R_s",
            "torque:reaction"]
    (HERE / "outer_radius.md").write_text("# Influence of the outer radius R_o (paper scenes, R_s = 180 d)\n\n"
                                          + table(outer, keys) + "\n")


if __name__ == "__main__":
    main()
