"""``fem-couette reproduce``: every result of Jop, PRE 77, 032301 (2008), with error bars, and a report.

Sweeps (fem_couette.sweep, warm-started, resumable under OUT/sweeps) in H/R_s at Omega_0 = 0.16 and 3.2 rad/s,
increasing and decreasing; the same sweeps near the transition on the mesh refined once (h/2), whose
difference from the default mesh is the discretisation error bar of every number taken from them; the
paper's own grid (uniform P1 72 x 72) for comparison; widths against Omega_0; the R_s-scaling claim; the
rate-independent companion (fem_couette.coulomb). Figures (PNG + PDF) and OUT/REPORT.md are written from
the computed numbers only; OUT/reproduction.json holds them all.
"""

from __future__ import annotations

import time
from pathlib import Path

from fem_couette._backend import MPI
from fem_couette.model.scene import replace
from fem_couette.output import folders
from fem_couette.studies import sweep
from fem_couette.studies.convergence import refined
from fem_couette.studies.reproduce.analyse import analyse
from fem_couette.studies.reproduce.draw import draw
from fem_couette.studies.reproduce.measures import crossing, hysteresis, power_law, steepest, transition
from fem_couette.studies.reproduce.plan import (
    FIG2D_HEIGHTS,
    HYSTERESIS_FROM,
    OPEN_HEIGHTS,
    PAPER,
    Plan,
    base_scene,
    exponent_causes,
    height_of,
    scaled,
)
from fem_couette.studies.reproduce.report import report
from fem_couette.studies.reproduce.solves import coulomb_companion, single_solves

REPORT_FILES = folders.OUTPUTS["reproduce"]


def run(out, quick: bool = False, processes: int = 2, log=None, force: bool = False) -> dict:
    """Everything: sweeps, figures, OUT/REPORT.md and OUT/reproduction.json. ``out``: a path or an open
    folders.OutputFolder (the rule of fem_couette.folders; the sweep stores are OUT/sweeps/NAME, each a
    folder of its own)."""

    with folders.result_folder(out, MPI.COMM_WORLD, force=force, names=REPORT_FILES) as folder:
        if MPI.COMM_WORLD.rank == 0:
            folder.adopt("sweeps/")
        return _run(folder, quick, processes, log)


def _run(folder, quick: bool, processes: int, log) -> dict:

    t_start = time.perf_counter()
    plan = Plan.quick() if quick else Plan.full()
    out = folder.path
    base = base_scene(plan)
    data = {"plan": plan.__dict__, "sweeps": {}}

    def sweep_rows(name, scene, key, values):
        rows = sweep.run(scene, [(key, values)], out / "sweeps" / name, processes=processes, log=log)
        data["sweeps"][name] = rows
        return rows

    heights = [height_of(base, h) for h in plan.heights]
    for level in plan.levels:
        for rate in plan.rates:
            scene = replace(refined(base, level), **{"drive.disc_angular_velocity": rate})
            values = heights if level == 0 else [height_of(base, h) for h in plan.refined_heights[rate]]
            up = sweep_rows(f"H_up_{rate:g}_L{level}", scene, "geometry.fill_height", values)
            if level == 0 or rate == plan.rates[0]:
                sweep_rows(f"H_down_{rate:g}_L{level}", scene, "geometry.fill_height",
                           [v for v in values[::-1] if v >= height_of(base, HYSTERESIS_FROM) * (1 - 1e-9)])
                # continuity: the steepest interval sampled 8 times finer; a jump would not shrink
                a, b = steepest(up)
                sweep_rows(f"H_bisect_{rate:g}_L{level}", scene, "geometry.fill_height",
                           [height_of(base, a + (b - a) * k / 8) for k in range(9)])
    if plan.paper_grid:
        grid = replace(base, **{"mesh.kind": "uniform", "mesh.cells": [72, 72], "solver.degree": 1})
        sweep_rows("H_up_0.16_paper_grid", grid, "geometry.fill_height",
                   [height_of(base, h) for h in plan.heights if h >= 0.6])
    for ratio in (0.5, 0.84):
        for level in plan.levels:
            scene = replace(refined(base, level), **{"geometry.fill_height": height_of(base, ratio)})
            rates = sorted(plan.width_rates + (plan.limit_rates if ratio == 0.5 else []))
            sweep_rows(f"rate_{ratio:g}_L{level}", scene, "drive.disc_angular_velocity", rates)
    # causes of a different width exponent, each the H/R_s = 0.5 rate sweep (default mesh) under one change
    open_half = replace(base, **{"geometry.fill_height": height_of(base, 0.5)})
    for label, changes in exponent_causes(base).items():
        sweep_rows(f"rate_0.5_cause_{label}", replace(open_half, **changes), "drive.disc_angular_velocity",
                   plan.width_rates)
    for level in plan.levels:  # Fig. 2d, and the open surface widths at the second rate
        sweep_rows(f"fig2d_L{level}", refined(base, level), "geometry.fill_height",
                   [height_of(base, h) for h in FIG2D_HEIGHTS])
        sweep_rows(f"open_{plan.rates[1]:g}_L{level}",
                   replace(refined(base, level), **{"drive.disc_angular_velocity": plan.rates[1]}),
                   "geometry.fill_height", [height_of(base, h) for h in OPEN_HEIGHTS])
    if log:
        log(f"sweeps done in {time.perf_counter() - t_start:.0f} s")

    results = analyse(data, plan, base, out)
    results.update(single_solves(base, plan, results, log))
    results["coulomb"] = coulomb_companion(base, plan)
    results["wall_s"] = time.perf_counter() - t_start
    results["case_seconds"] = sum(r["wall_s"] or 0.0 for rows in data["sweeps"].values() for r in rows)
    results["cases"] = sum(len(rows) for rows in data["sweeps"].values())
    results["processes"] = processes
    # figures, report and numbers are staged and moved into place only when all are complete
    stage = folder.stage(collective=False)
    (stage / "figures").mkdir()
    paths = draw(data, results, plan, base, out, stage / "figures")
    results["figures"] = [str(Path("figures") / p.name) for p in paths]
    for m in results["maps"]:  # the sampled fields are in the figure; the JSON keeps the numbers
        del m["field"], m["r"], m["z"]
    (stage / "REPORT.md").write_text(report(results, plan, quick))
    files = folders.describe(stage, ["REPORT.md", *results["figures"]])
    folders.write_json(stage / "reproduction.json", {"results": results, "sweeps": data["sweeps"], "files": files})
    folder.commit(stage, "reproduction.json", collective=False)
    if log:
        log(f"reproduction done in {time.perf_counter() - t_start:.0f} s -> {out}")
    return results


__all__ = ["PAPER", "REPORT_FILES", "Plan", "base_scene", "crossing", "hysteresis", "power_law", "run", "scaled",
           "transition"]
