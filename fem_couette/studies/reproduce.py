"""``fem-couette reproduce``: every result of Jop, PRE 77, 032301 (2008), with error bars, and a report.

Sweeps (fem_couette.sweep, warm-started, resumable under OUT/sweeps) in H/R_s at Omega_0 = 0.16 and 3.2 rad/s,
increasing and decreasing; the same sweeps near the transition on the mesh refined once (h/2), whose
difference from the default mesh is the discretisation error bar of every number taken from them; the
paper's own grid (uniform P1 72 x 72) for comparison; widths against Omega_0; the R_s-scaling claim; the
rate-independent companion (fem_couette.coulomb). Figures (PNG + PDF) and OUT/REPORT.md are written from
the computed numbers only; OUT/reproduction.json holds them all.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fem_couette._backend import MPI
from fem_couette.analysis import coulomb
from fem_couette.analysis.qoi import CLOSED_ABOVE, OPEN_BELOW, picture_grid
from fem_couette.discretisation.sampling import grid
from fem_couette.model.laws import fenistein_centre
from fem_couette.model.scene import Scene, load_scene, replace
from fem_couette.output import figures, folders
from fem_couette.solvers.steady import solve
from fem_couette.studies import sweep
from fem_couette.studies.convergence import refined

PAPER = {  # Jop (2008) as summarised in ../shared/REFERENCES.md
    "transition_height": 0.70, "exponent": 0.38, "open_case": 105 / 180, "transition_case": 126.5 / 180,
    "closed_case": 130 / 180,
}
FIG2D_HEIGHTS = [0.39, 0.5, 0.59, 0.63, 0.66, 0.700, 0.706, 0.714, 0.73, 0.78, 0.84]
OPEN_HEIGHTS = [h for h in FIG2D_HEIGHTS if h < 0.68]  # the paper's open cases: surface widths at both rates
HYSTERESIS_FROM = 0.6  # decreasing sweeps start above the open regime (the Coulomb coexistence is 0.70-0.74)


def _grid(a: float, b: float, step: float) -> list[float]:
    return [round(v, 6) for v in np.arange(a, b + step / 2, step)]


@dataclass
class Plan:
    """What the reproduction runs. ``levels``: refinement levels (h / 2^level) of the error bars."""

    heights: list[float]
    refined_heights: dict[float, list[float]]  # per rate: H/R_s of the refined (h/2) sweep
    width_rates: list[float]
    limit_rates: list[float]
    levels: tuple[int, ...] = (0, 1)
    rates: tuple[float, float] = (0.16, 3.2)
    base_changes: dict = field(default_factory=dict)
    paper_grid: bool = True
    map_level: int = 1

    @classmethod
    def full(cls) -> Plan:
        return cls(heights=sorted(set(_grid(0.39, 0.66, 0.03) + _grid(0.68, 0.76, 0.005) + [0.78, 0.81, 0.84])),
                   refined_heights={0.16: _grid(0.70, 0.75, 0.005), 3.2: _grid(0.60, 0.84, 0.02)},
                   width_rates=[0.01, 0.03, 0.1, 0.16, 0.3, 1.0, 3.2], limit_rates=[1e-3])

    @classmethod
    def quick(cls) -> Plan:
        """Coarse P1 mesh, one level: the qualitative results in well under 3 minutes (CI)."""
        return cls(heights=[0.5, 0.62, 0.68, 0.70, 0.72, 0.74, 0.78, 0.84], refined_heights={},
                   width_rates=[0.05, 0.16, 0.5, 1.6], limit_rates=[], levels=(0,), paper_grid=False, map_level=0,
                   base_changes={"mesh.size": 16.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 8.0,
                                 "mesh.surface_size": 8.0, "solver.degree": 1})


# ---- pure analysis of sweep rows -------------------------------------------------------------------------

def crossing(h: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """First H where y rises through ``level`` (linear interpolation between samples)."""
    for k in range(len(h) - 1):
        if y[k] < level <= y[k + 1]:
            return float(h[k] + (level - y[k]) * (h[k + 1] - h[k]) / (y[k + 1] - y[k]))
    return None


def transition(rows: list[dict]) -> dict:
    """Start (omega_p = 0.03), centre (0.5), end (0.97) and width of the open-closed transition in H/R_s."""
    rows = sorted((r for r in rows if r["converged"]), key=lambda r: r["height_ratio"])
    h = np.array([r["height_ratio"] for r in rows])
    wp = np.array([r["precession"] for r in rows])
    out = {"start": crossing(h, wp, OPEN_BELOW), "centre": crossing(h, wp, 0.5), "end": crossing(h, wp, CLOSED_ABOVE)}
    out["width"] = out["end"] - out["start"] if out["start"] is not None and out["end"] is not None else None
    steps = np.diff(wp)
    out["largest_decrease"] = float(max(0.0, -steps.min())) if len(steps) else 0.0
    out["largest_step"] = float(steps.max()) if len(steps) else 0.0
    return out


def steepest(rows: list[dict]) -> tuple[float, float]:
    """The interval of H/R_s over which omega_p rises most between neighbouring samples."""
    rows = sorted((r for r in rows if r["converged"]), key=lambda r: r["height_ratio"])
    k = int(np.argmax(np.diff([r["precession"] for r in rows])))
    return rows[k]["height_ratio"], rows[k + 1]["height_ratio"]


def hysteresis(increasing: list[dict], decreasing: list[dict]) -> float:
    """max |omega_p(up) - omega_p(down)| over the heights both sweeps solved."""
    down = {round(r["height_ratio"], 6): r["precession"] for r in decreasing if r["converged"]}
    diffs = [abs(r["precession"] - down[round(r["height_ratio"], 6)]) for r in increasing
             if r["converged"] and round(r["height_ratio"], 6) in down]
    return float(max(diffs)) if diffs else math.nan


def power_law(x, y) -> dict:
    """Least squares of log y = log A + alpha log x; alpha's standard error from the fit's covariance."""
    x, y = np.log(np.asarray(x, dtype=float)), np.log(np.asarray(y, dtype=float))
    if len(x) > 2:
        (alpha, log_a), cov = np.polyfit(x, y, 1, cov=True)
        error = float(math.sqrt(cov[0, 0]))
    else:
        alpha, log_a = np.polyfit(x, y, 1)
        error = math.nan
    return {"exponent": float(alpha), "prefactor": float(math.exp(log_a)), "fit_error": error}


def difference(fine, coarse):
    return abs(fine - coarse) if fine is not None and coarse is not None else None


# ---- the run ---------------------------------------------------------------------------------------------

def base_scene(plan: Plan) -> Scene:
    """The paper's model: the default scene (R_s = 180 d, glass beads, 0.16 rad/s) with the centripetal term."""
    return load_scene(None, {"name": "reproduce", "physics.centripetal_pressure": True, **plan.base_changes})


def _height(scene: Scene, ratio: float) -> float:
    return ratio * scene.geometry.disc_radius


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

    heights = [_height(base, h) for h in plan.heights]
    for level in plan.levels:
        for rate in plan.rates:
            scene = replace(refined(base, level), **{"drive.disc_angular_velocity": rate})
            values = heights if level == 0 else [_height(base, h) for h in plan.refined_heights[rate]]
            up = sweep_rows(f"H_up_{rate:g}_L{level}", scene, "geometry.fill_height", values)
            if level == 0 or rate == plan.rates[0]:
                sweep_rows(f"H_down_{rate:g}_L{level}", scene, "geometry.fill_height",
                           [v for v in values[::-1] if v >= _height(base, HYSTERESIS_FROM) * (1 - 1e-9)])
                # continuity: the steepest interval sampled 8 times finer; a jump would not shrink
                a, b = steepest(up)
                sweep_rows(f"H_bisect_{rate:g}_L{level}", scene, "geometry.fill_height",
                           [_height(base, a + (b - a) * k / 8) for k in range(9)])
    if plan.paper_grid:
        grid = replace(base, **{"mesh.kind": "uniform", "mesh.cells": [72, 72], "solver.degree": 1})
        sweep_rows("H_up_0.16_paper_grid", grid, "geometry.fill_height",
                   [_height(base, h) for h in plan.heights if h >= 0.6])
    for ratio in (0.5, 0.84):
        for level in plan.levels:
            scene = replace(refined(base, level), **{"geometry.fill_height": _height(base, ratio)})
            rates = sorted(plan.width_rates + (plan.limit_rates if ratio == 0.5 else []))
            sweep_rows(f"rate_{ratio:g}_L{level}", scene, "drive.disc_angular_velocity", rates)
    # causes of a different width exponent, each the H/R_s = 0.5 rate sweep (default mesh) under one change
    open_half = replace(base, **{"geometry.fill_height": _height(base, 0.5)})
    for label, changes in exponent_causes(base).items():
        sweep_rows(f"rate_0.5_cause_{label}", replace(open_half, **changes), "drive.disc_angular_velocity",
                   plan.width_rates)
    for level in plan.levels:  # Fig. 2d, and the open surface widths at the second rate
        sweep_rows(f"fig2d_L{level}", refined(base, level), "geometry.fill_height",
                   [_height(base, h) for h in FIG2D_HEIGHTS])
        sweep_rows(f"open_{plan.rates[1]:g}_L{level}",
                   replace(refined(base, level), **{"drive.disc_angular_velocity": plan.rates[1]}),
                   "geometry.fill_height", [_height(base, h) for h in OPEN_HEIGHTS])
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


def case_qoi(out: Path, sweep_name: str, row: dict) -> dict:
    """The full quantities of interest of a sweep case (its results.json under OUT/sweeps/NAME)."""

    case = Path(row["case_dir"])
    case = case if case.is_absolute() else out / "sweeps" / sweep_name / case
    return json.loads((case / "results.json").read_text())["qoi"]


def analyse(data: dict, plan: Plan, base: Scene, out: Path) -> dict:
    s = data["sweeps"]
    res = {"transition": {}, "hysteresis": {}, "exponent": {}}
    finest = max(plan.levels)

    def error(fine, coarse):  # the discretisation error bar: finest level against the default mesh
        return difference(fine, coarse) if finest else None

    def with_error(fine, coarse) -> dict:
        return {"value": fine, "error": error(fine, coarse)}

    for rate in plan.rates:
        coarse = transition(s[f"H_up_{rate:g}_L0"])
        fine = transition(s[f"H_up_{rate:g}_L{finest}"]) if finest else coarse
        res["transition"][f"{rate:g}"] = {
            "L0": coarse, f"L{finest}": fine,
            "error": {k: difference(fine[k], coarse[k]) for k in ("start", "centre", "end", "width")} if finest else {}}
        res["hysteresis"][f"{rate:g}"] = hysteresis(s[f"H_up_{rate:g}_L0"], s[f"H_down_{rate:g}_L0"])
        if finest and f"H_down_{rate:g}_L{finest}" in s:
            res["hysteresis"][f"{rate:g} L{finest}"] = hysteresis(s[f"H_up_{rate:g}_L{finest}"],
                                                                  s[f"H_down_{rate:g}_L{finest}"])
        for level in sorted({0, finest}):
            if f"H_bisect_{rate:g}_L{level}" not in s:
                continue
            sampled = transition(s[f"H_up_{rate:g}_L{level}"])
            fine_steps = transition(s[f"H_bisect_{rate:g}_L{level}"])
            res.setdefault("continuity", {})[f"{rate:g} L{level}"] = {
                "rate": rate, "level": level, "interval": steepest(s[f"H_up_{rate:g}_L{level}"]),
                "step": sampled["largest_step"], "step_8x_finer": fine_steps["largest_step"],
                "ratio": fine_steps["largest_step"] / sampled["largest_step"] if sampled["largest_step"] else None}
    if plan.paper_grid:
        res["transition"]["0.16 paper grid"] = transition(s["H_up_0.16_paper_grid"])
    rate_unit = math.sqrt(base.drive.gravity / base.material.grain_diameter)

    def exponent(rows_by_level: dict[int, list[tuple[float, float]]]) -> dict:
        """The power law of (Omega_0, W) at the finest level, its fit error and the mesh error (L0 vs finest)."""
        fits = {level: power_law([w for w, _ in rows], [v for _, v in rows]) for level, rows in rows_by_level.items()}
        best = fits[finest]
        mesh_error = abs(best["exponent"] - fits[0]["exponent"]) if finest else math.nan
        uncertainty = math.sqrt(best["fit_error"] ** 2 + (mesh_error if finest else 0.0) ** 2)
        return {**best, "mesh_error": mesh_error, "uncertainty": uncertainty, "L0": fits[0]}

    def rate_rows(ratio, level):
        return [r for r in s[f"rate_{ratio:g}_L{level}"] if r["converged"]
                and r["values"]["drive.disc_angular_velocity"] in plan.width_rates]

    for ratio, key in ((0.5, "surface_width"), (0.84, "axis_width")):
        res["exponent"][f"{ratio:g}"] = {**exponent({
            level: [(r["values"]["drive.disc_angular_velocity"] / rate_unit, r[key])
                    for r in rate_rows(ratio, level) if r[key]] for level in plan.levels}),
            "quantity": key}
    # the rate range fitted: W(Omega_0) is not a pure power law, so alpha depends on the range
    split = plan.rates[0]
    res["exponent_ranges"] = {}
    for label, keep in ((f"<= {split:g} rad/s", lambda w: w <= split), (f">= {split:g} rad/s", lambda w: w >= split)):
        by_level = {level: [(r["values"]["drive.disc_angular_velocity"] / rate_unit, r["surface_width"])
                            for r in rate_rows(0.5, level)
                            if r["surface_width"] and keep(r["values"]["drive.disc_angular_velocity"])]
                    for level in plan.levels}
        if all(len(v) >= 2 for v in by_level.values()):
            rates = [w for w, _ in by_level[finest]]
            res["exponent_ranges"][label] = {**exponent(by_level), "rate_range": [min(rates), max(rates)]}
    pairs = sorted((r["values"]["drive.disc_angular_velocity"], r["surface_width"]) for r in rate_rows(0.5, finest)
                   if r["surface_width"])
    res["local_exponents"] = [{"rates": [a[0], b[0]], "exponent": math.log(b[1] / a[1]) / math.log(b[0] / a[0])}
                              for a, b in zip(pairs, pairs[1:])]
    # where the width is measured: the open band's erf width on lines z = f H below the surface
    bands = {level: [(r["values"]["drive.disc_angular_velocity"] / rate_unit,
                      case_qoi(out, f"rate_0.5_L{level}", r).get("depth_bands") or {}) for r in rate_rows(0.5, level)]
             for level in plan.levels}
    depths = sorted({f for rows in bands.values() for _, at in rows for f in at}, reverse=True)
    res["exponent_depth"] = {f: exponent({level: [(w, at[f]["width/R_s"]) for w, at in rows if f in at]
                                          for level, rows in bands.items()}) for f in depths}
    res["exponent_causes"] = {}
    for label in exponent_causes(base):
        rows = [r for r in s[f"rate_0.5_cause_{label}"] if r["converged"] and r["surface_width"]]
        reference = [r for r in s["rate_0.5_L0"] if r["converged"] and r["surface_width"]
                     and r["values"]["drive.disc_angular_velocity"] in plan.width_rates]
        fit = power_law([r["values"]["drive.disc_angular_velocity"] / rate_unit for r in rows],
                        [r["surface_width"] for r in rows])
        base_fit = power_law([r["values"]["drive.disc_angular_velocity"] / rate_unit for r in reference],
                             [r["surface_width"] for r in reference])
        res["exponent_causes"][label] = {"exponent": fit["exponent"], "fit_error": fit["fit_error"],
                                         "default_mesh_exponent": base_fit["exponent"]}
    by_rate = {level: {r["values"]["drive.disc_angular_velocity"]: r for r in s[f"rate_0.5_L{level}"] if r["converged"]}
               for level in plan.levels}
    slow = sorted((r for r in by_rate[finest].values() if r["surface_centre"]),
                  key=lambda r: r["values"]["drive.disc_angular_velocity"])
    res["slowest_open"] = []
    for r in slow[:2]:
        coarse = by_rate[0].get(r["values"]["drive.disc_angular_velocity"], {})
        res["slowest_open"].append({
            "rate": r["values"]["drive.disc_angular_velocity"], "surface_centre": r["surface_centre"],
            "torque_ratio": r["torque_normalised"],
            "surface_centre_error": error(r["surface_centre"], coarse.get("surface_centre")),
            "torque_ratio_error": error(r["torque_normalised"], coarse.get("torque_normalised"))})
    fast = plan.rates[1]
    res["rate_0.5_width_error"] = {  # mesh error of the H/R_s = 0.5 surface width at each rate
        f"{w:g}": error(by_rate[finest][w]["surface_width"], by_rate[0][w]["surface_width"])
        for w in by_rate[finest] if w in by_rate[0] and by_rate[finest][w]["surface_width"]}

    def open_rows(name):
        return {round(r["height_ratio"], 6): r for r in s[name]
                if r["converged"] and r["regime"] == "open" and r["surface_centre"]}

    fig2d = {level: open_rows(f"fig2d_L{level}") for level in plan.levels}
    res["fenistein"] = []
    for h, r in sorted(fig2d[finest].items()):
        coarse = fig2d[0].get(h)
        res["fenistein"].append({"height_ratio": r["height_ratio"], "ours": 1 - r["surface_centre"],
                                 "error": error(r["surface_centre"], coarse and coarse["surface_centre"]),
                                 "law": 1 - fenistein_centre(r["height_ratio"])})
    # Fig. 4 trend: the open surface width grows with H (the paper's open heights, at both levels)
    widths = {level: [r["surface_width"] for _, r in sorted(fig2d[level].items())] for level in plan.levels}
    first, last = min(fig2d[finest]), max(fig2d[finest])
    res["width_trend"] = {
        "heights": [first, last],
        "first": with_error(fig2d[finest][first]["surface_width"], fig2d[0].get(first, {}).get("surface_width")),
        "last": with_error(fig2d[finest][last]["surface_width"], fig2d[0].get(last, {}).get("surface_width")),
        "monotone": {f"L{level}": bool(np.all(np.diff(w) > 0)) for level, w in widths.items() if len(w) > 1}}
    # broadening: surface width at the fast rate over the slow one, at the heights open at the slow rate
    ratios = {}
    for level in plan.levels:
        fast_rows = {round(r["height_ratio"], 6): r for r in s[f"open_{fast:g}_L{level}"] if r["converged"]}
        ratios[level] = {h: fast_rows[h]["surface_width"] / r["surface_width"] for h, r in fig2d[level].items()
                         if h in fast_rows and fast_rows[h]["surface_width"]}
    common = sorted(set(ratios[finest]) & set(ratios[0]))
    mean = {level: float(np.mean([ratios[level][h] for h in common])) if common else None for level in plan.levels}
    res["broadening"] = {"rate": fast, "heights": common, "per_height": {f"{h:g}": ratios[finest][h] for h in common},
                         "mean": with_error(mean[finest], mean[0])}
    return res


def exponent_causes(base: Scene) -> dict[str, dict]:
    """Changes that could move the width exponent: the regularisation, the wall, the volume fraction, the
    centripetal term (the paper's model has it; it broadens the band at high rates), the paper's grid."""
    return {"eps_1e-5": {"physics.regularisation_size": 1e-5},
            "R_o_1.25": {"geometry.outer_radius": 1.25 * base.geometry.disc_radius},
            "phi_0.62": {"material.volume_fraction": 0.62},
            "no_centripetal": {"physics.centripetal_pressure": False},
            "paper_grid": {"mesh.kind": "uniform", "mesh.cells": [72, 72], "solver.degree": 1}}


def _scaled(scene: Scene, factor: float, rate: float, centripetal: bool) -> Scene:
    """The scene with every length except d multiplied by ``factor`` and Omega_0 by factor^(1/2)."""
    g, m = scene.geometry, scene.mesh
    changes = {"geometry.disc_radius": g.disc_radius * factor, "geometry.outer_radius": g.outer_radius * factor,
               "geometry.fill_height": 0.5 * g.disc_radius * factor,
               "drive.disc_angular_velocity": rate * math.sqrt(factor), "physics.centripetal_pressure": centripetal}
    if m.kind == "graded":
        changes.update({f"mesh.{k}": getattr(m, k) * factor for k in
                        ("size", "disc_edge_size", "disc_edge_zone", "band_size", "band_zone", "surface_size",
                         "surface_zone")})
    return replace(scene, **changes)


def single_solves(base: Scene, plan: Plan, results: dict, log=None) -> dict:
    """Fig. 2a-c maps, the scaling claim, and the causes tested at the transition centre."""

    out = {"maps": [], "scaling": {}, "causes": {}}
    rate_unit = math.sqrt(base.drive.gravity / base.material.grain_diameter)
    map_scene = refined(base, plan.map_level)
    for label, ratio in (("open", PAPER["open_case"]), ("transition", PAPER["transition_case"]),
                         ("closed", PAPER["closed_case"])):
        sol = solve(replace(map_scene, **{"geometry.fill_height": _height(base, ratio)}))
        r, z, f = picture_grid(sol.omega, sol.scene)
        out["maps"].append({"label": f"H = {ratio * 180:g} d (H/R_s = {ratio:.3f}): {sol.qoi['regime']}, "
                                     f"omega_p = {sol.qoi['precession']:.3f}",
                            "r": (r / base.geometry.disc_radius).tolist(), "z": (z / base.geometry.disc_radius).tolist(),
                            "field": f.tolist(), "contours": list(sol.qoi["band_contours"].values()),
                            "rate_unit": rate_unit, "precession": sol.qoi["precession"], "regime": sol.qoi["regime"],
                            "height_ratio": ratio})
    # Scaling: lengths / R_s and Omega_0 / R_s^(1/2) leave the model without the centripetal term invariant
    rr, zz = np.linspace(0, 1.5, 61), np.linspace(0, 0.5, 21)
    for rate, centripetal in ((0.16, False), (3.2, True)):
        sols = [solve(_scaled(base, factor, rate, centripetal)) for factor in (1.0, 2.0)]
        fields = [grid(s.omega, rr * s.scene.geometry.disc_radius, zz * s.scene.geometry.disc_radius)
                  / s.scene.drive.disc_angular_velocity for s in sols]
        q = [s.qoi for s in sols]
        out["scaling"][f"Omega_0 = {rate:g} rad/s, centripetal {'on' if centripetal else 'off'}"] = {
            "max |Omega/Omega_0 difference|": float(np.nanmax(np.abs(fields[0] - fields[1]))),
            "surface centre R_s=180d, 360d": [x["surface_band"]["centre/R_s"] for x in q],
            "surface width R_s=180d, 360d": [x["surface_band"]["width/R_s"] for x in q],
            "torque ratio R_s=180d, 360d": [x["torque"]["reaction/(2 pi mu_s P_bottom R_s^3)"] for x in q],
            "rate": f"{rate:g}"}
    # Causes, at our transition centre (0.16 rad/s)
    centre = results["transition"]["0.16"][f"L{max(plan.levels)}"]["centre"]
    if centre is not None:
        at = replace(base, **{"geometry.fill_height": _height(base, centre)})
        cases = {"as in the sweeps (eps 1e-4 Omega_0, R_o 1.5 R_s, phi 0.6)": {},
                 "regularisation eps = 1e-5 Omega_0": {"physics.regularisation_size": 1e-5},
                 "outer radius R_o = 1.25 R_s": {"geometry.outer_radius": 1.25 * base.geometry.disc_radius},
                 "volume fraction phi = 0.62": {"material.volume_fraction": 0.62},
                 "mesh h/2": None,
                 "paper grid (uniform P1 72 x 72)": {"mesh.kind": "uniform", "mesh.cells": [72, 72], "solver.degree": 1}}
        for label, changes in cases.items():
            scene = refined(at, 1) if changes is None else replace(at, **changes)
            out["causes"][label] = solve(scene).qoi["precession"]
        out["causes_height"] = centre
    return out


def coulomb_companion(base: Scene, plan: Plan) -> dict:
    g = base.geometry
    p = base.physics.surface_pressure / (base.material.volume_fraction * base.material.grain_density
                                         * base.drive.gravity * g.disc_radius)
    ro = g.outer_radius / g.disc_radius
    low, high = coulomb.coexistence(p, ro)
    switch = coulomb.switch_height(p, ro, coexistence_range=(low, high))
    bands = []
    for h in FIG2D_HEIGHTS:
        band = coulomb.selected(h, p, ro)
        bands.append({"height_ratio": h, "branch": band.branch, "r": band.r.tolist(), "z": band.z.tolist(),
                      "end": band.end})
    half = coulomb.open_band(0.5, p, ro)
    return {"coexistence": [low, high], "switch_height": switch, "bands": bands,
            "open_0.5": {"surface_centre": half.end, "torque_ratio": half.torque_ratio,
                         "surface_centre_error": half.end_error,
                         "torque_ratio_error": half.torque_error / (0.5 + p)}}


def draw(data: dict, res: dict, plan: Plan, base: Scene, out: Path, folder: Path) -> list[Path]:
    """All figures into ``folder`` (band contours read from OUT's stored fig2d cases)."""
    s = data["sweeps"]
    paths = figures.omega_maps(res["maps"], folder / "fig2abc_omega_maps")
    finest = max(plan.levels)
    bands = []
    for row in s[f"fig2d_L{finest}"]:
        if row["converged"]:
            qoi = case_qoi(out, f"fig2d_L{finest}", row)
            bands.append({"height_ratio": row["height_ratio"], "regime": row["regime"],
                          "contours": [c for c in qoi["band_contours"].values() if c["r/R_s"]]})
    paths += figures.band_positions(bands, folder / "fig2d_band_positions", fenistein=True,
                                    coulomb=res["coulomb"]["bands"])
    curves = []
    for rate in plan.rates:
        names = [(f"H_up_{rate:g}_L0", "o-", "increasing H"), (f"H_down_{rate:g}_L0", "x--", "decreasing H")]
        if finest:
            names.append((f"H_up_{rate:g}_L{finest}", "s-", "mesh h/2"))
        for name, style, label in names:
            rows = sorted((r for r in s[name] if r["converged"]), key=lambda r: r["height_ratio"])
            curves.append({"label": f"Omega_0 = {rate:g} rad/s, {label}", "style": style,
                           "height_ratio": [r["height_ratio"] for r in rows],
                           "precession": [r["precession"] for r in rows]})
    if "H_up_0.16_paper_grid" in s:
        rows = sorted((r for r in s["H_up_0.16_paper_grid"] if r["converged"]), key=lambda r: r["height_ratio"])
        curves.append({"label": "0.16 rad/s, paper's grid (uniform P1 72 x 72)", "style": "^:",
                       "height_ratio": [r["height_ratio"] for r in rows], "precession": [r["precession"] for r in rows]})
    paths += figures.precession(curves, folder / "fig3_precession", coulomb=res["coulomb"])
    panels = []
    for rate, colour in zip(plan.rates, ("tab:blue", "tab:red")):
        rows = sorted((r for r in s[f"H_up_{rate:g}_L0"] if r["converged"]), key=lambda r: r["height_ratio"])
        t = res["transition"][f"{rate:g}"]["L0"]
        panels.append({"label": f"Omega_0 = {rate:g} rad/s", "colour": colour,
                       "height_ratio": [r["height_ratio"] for r in rows],
                       "surface_width": [r["surface_width"] for r in rows],
                       "axis_width": [r["axis_width"] for r in rows],
                       "zone": (t["start"], t["end"]) if t["start"] is not None and t["end"] is not None else None})
    paths += figures.widths(panels, folder / "fig4_widths")
    rate_unit = math.sqrt(base.drive.gravity / base.material.grain_diameter)
    series = []
    for ratio, colour in ((0.5, "tab:blue"), (0.84, "tab:red")):
        e = res["exponent"][f"{ratio:g}"]
        rows = [r for r in s[f"rate_{ratio:g}_L{finest}"] if r["converged"] and r[e["quantity"]]
                and r["values"]["drive.disc_angular_velocity"] in plan.width_rates]
        series.append({"label": f"H/R_s = {ratio:g} ({e['quantity'].replace('_', ' ')})", "colour": colour,
                       "rate": [r["values"]["drive.disc_angular_velocity"] / rate_unit for r in rows],
                       "width": [r[e["quantity"]] for r in rows], "fit": e,
                       "partial_fits": {f"Omega_0 {k}": v for k, v in res["exponent_ranges"].items()}
                       if ratio == 0.5 else {}})
    paths += figures.widths_against_rate(series, folder / "fig5_widths_rate")
    rows = sorted((r for r in s[f"rate_0.5_L{finest}"] if r["converged"] and r["surface_centre"]),
                  key=lambda r: r["values"]["drive.disc_angular_velocity"])
    c = res["coulomb"]["open_0.5"]
    paths += figures.coulomb_limit({
        "height_ratio": 0.5, "rate": [r["values"]["drive.disc_angular_velocity"] / rate_unit for r in rows],
        "centre": [r["surface_centre"] for r in rows], "torque": [r["torque_normalised"] for r in rows],
        "coulomb_centre": c["surface_centre"], "coulomb_torque": c["torque_ratio"]}, folder / "coulomb_limit")
    return paths


# ---- the report ------------------------------------------------------------------------------------------

def _f(x, fmt=".4f"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def report(res: dict, plan: Plan, quick: bool) -> str:
    finest = max(plan.levels)
    fine = f"L{finest}"
    t16, t32 = res["transition"]["0.16"], res["transition"]["3.2"]
    e16 = t16.get("error", {})
    resolution = ("graded P2 mesh refined once (h/2; error bar = difference from the default mesh)" if finest
                  else "coarse P1 mesh (--quick: no error bars)")
    default = "coarse P1 mesh" if quick else "default graded P2 mesh, eps = 1e-4 Omega_0"
    rows = []

    def row(claim, paper, ours, used, verdict):
        rows.append(f"| {claim} | {paper} | {ours} | {used} | {verdict} |")

    c16 = t16[fine]
    row("Transition height (omega_p = 0.5), 0.16 rad/s", f"~{PAPER['transition_height']:.2f}",
        f"{_f(c16['centre'])} +- {_f(e16.get('centre'))}", resolution,
        _height_verdict(c16["centre"], e16.get("centre")))
    row("Transition width (0.03 < omega_p < 0.97), 0.16 rad/s",
        "narrow; 126.5 d (0.703) intermediate, 130 d (0.722) closed",
        f"{_f(c16['start'])} to {_f(c16['end'])}: {_f(c16['width'])} +- {_f(e16.get('width'))}", resolution,
        _width_verdict(res, c16))
    if "0.16 paper grid" in res["transition"]:
        pg = res["transition"]["0.16 paper grid"]
        row("... on the paper's grid (uniform P1 72 x 72)", "-",
            f"{_f(pg['start'])} to {_f(pg['end'])}: width {_f(pg['width'])}, centre {_f(pg['centre'])}",
            "uniform P1 72 x 72",
            "the coarse grid shifts and widens the transition" if pg["width"] and c16["width"]
            and pg["width"] > c16["width"] else "see Fig. 3")
    for c in res["continuity"].values():
        a, b = c["interval"]
        used = (f"{default}, H steps {_step(plan)}" if c["level"] == 0 else
                f"graded P2 mesh refined once (h/2), H steps {_step(plan, c['rate'])}")
        row(f"Continuity, {c['rate']:g} rad/s: largest omega_p step, and in that interval sampled 8x finer",
            "continuous", f"{c['step']:.3f} over H/R_s {a:.4f}-{b:.4f}; {c['step_8x_finer']:.3f} 8x finer (ratio "
            f"{_f(c['ratio'], '.3f')})", used,
            "continuous: the step shrinks with the sampling" if c["ratio"] is not None and c["ratio"] < 0.5
            else "a jump: the step does not shrink with the sampling")
    row("omega_p monotone in H (largest decrease)", "rising", f"{_f(c16['largest_decrease'], '.2g')}", resolution,
        "monotone" if c16["largest_decrease"] <= 1e-3 else "not monotone")
    h = res["hysteresis"]
    refined_runs = {k: v for k, v in h.items() if " L" in k}
    row("No hysteresis (max |omega_p up - down|)", "none",
        f"{_f(h['0.16'], '.2g')} (0.16), {_f(h['3.2'], '.2g')} (3.2)"
        + "".join(f"; h/2: {_f(v, '.2g')} ({k.split()[0]})" for k, v in refined_runs.items()),
        f"{default}{' and h/2' if refined_runs else ''}, warm-started sweeps both ways (from H/R_s = "
        f"{HYSTERESIS_FROM:g} down)", "none" if max(h.values()) < 1e-3 else "hysteresis")
    c32 = t32[fine]
    e32 = t32.get("error", {})
    row("Broader transition at 3.2 rad/s", "broader",
        f"{_f(c32['start'])} to {_f(c32['end'])}: width {_f(c32['width'])} +- {_f(e32.get('width'))} "
        f"(0.16 rad/s: {_f(c16['width'])}); centre {_f(c32['centre'])} +- {_f(e32.get('centre'))}", resolution,
        "broader" if c32["width"] and c16["width"] and c32["width"] > c16["width"] else
        "not broader" if c32["width"] and c16["width"] else "transition not complete in the swept range")
    fen = res["fenistein"]
    if fen:
        dev = max(abs(f["ours"] - f["law"]) for f in fen)
        row("Open band surface position (R_s - R_c)/R_s vs (H/R_s)^(5/2) (Fenistein 2004)", "follows the law",
            "; ".join(f"{f['height_ratio']:.2f}: {f['ours']:.3f} +- {_f(f['error'], '.3f')} vs {f['law']:.3f}"
                      for f in fen), resolution,
            f"below the law by {min(f['law'] - f['ours'] for f in fen):.3f}-{dev:.3f} R_s; mesh error <= "
            f"{_f(max((f['error'] for f in fen if f['error'] is not None), default=None), '.3f')}")
    wt = res["width_trend"]
    row("Open surface width grows with H", "grows",
        f"{_f(wt['first']['value'])} +- {_f(wt['first']['error'])} (H/R_s = {wt['heights'][0]:g}) -> "
        f"{_f(wt['last']['value'])} +- {_f(wt['last']['error'])} ({wt['heights'][1]:g})", resolution,
        "grows" + (" at every level" if len(wt["monotone"]) > 1 else "") if all(wt["monotone"].values())
        else "not monotone: " + ", ".join(k for k, v in wt["monotone"].items() if not v))
    b = res["broadening"]
    row(f"Bands broader at {b['rate']:g} rad/s: surface width ratio W({b['rate']:g}) / W(0.16), open heights",
        "broader", f"mean {_f(b['mean']['value'], '.3f')} +- {_f(b['mean']['error'], '.3f')} over H/R_s "
        + ", ".join(f"{h}: {v:.2f}" for h, v in b["per_height"].items()), resolution,
        "broader" if b["mean"]["value"] and b["mean"]["value"] > 1 + (b["mean"]["error"] or 0.0) else "not broader")
    for ratio in ("0.5", "0.84"):
        e = res["exponent"][ratio]
        row(f"Width exponent alpha (W ~ Omega_0^alpha), H/R_s = {ratio}", f"{PAPER['exponent']}",
            f"{e['exponent']:.3f} +- {_f(e['uncertainty'], '.3f')} (fit {_f(e['fit_error'], '.3f')}, mesh "
            f"{_f(e['mesh_error'], '.3f')})", resolution,
            _exponent_verdict(e))
    for label, e in res["exponent_ranges"].items():
        row(f"... fitted over Omega_0 {label} only (H/R_s = 0.5)", f"{PAPER['exponent']} (range not given)",
            f"{e['exponent']:.3f} +- {_f(e['uncertainty'], '.3f')} (fit {_f(e['fit_error'], '.3f')}, mesh "
            f"{_f(e['mesh_error'], '.3f')})", resolution,
            f"{_exponent_verdict(e)}; {e['exponent'] - res['exponent']['0.5']['exponent']:+.3f} from the whole range"
            + ("; local slopes " + ", ".join(f"{x['exponent']:.2f}" for x in res["local_exponents"])
               + _trend(res["local_exponents"]) if label.startswith(">") else ""))
    for f, e in res["exponent_depth"].items():
        row(f"... measured below the surface, on z = {f} H (H/R_s = 0.5)", f"{PAPER['exponent']} (at the surface)",
            f"{e['exponent']:.3f} +- {_f(e['uncertainty'], '.3f')} (fit {_f(e['fit_error'], '.3f')}, mesh "
            f"{_f(e['mesh_error'], '.3f')})", resolution,
            f"{e['exponent'] - res['exponent']['0.5']['exponent']:+.3f} from the surface value")
    a = res["exponent"]["0.5"]["exponent"]
    width_error = res["rate_0.5_width_error"]
    for label, sc in res["scaling"].items():
        row(f"R_s scaling (lengths / R_s, Omega_0 / R_s^(1/2)), {label}", "invariant without centripetal term",
            f"max field difference {sc['max |Omega/Omega_0 difference|']:.2g} Omega_0; width "
            f"{sc['surface width R_s=180d, 360d'][0]:.4f} vs {sc['surface width R_s=180d, 360d'][1]:.4f}"
            + (f" (mesh error of the width {_f(width_error.get(sc['rate']), '.1e')})"
               if "on" in label and width_error.get(sc.get("rate")) is not None else ""),
            f"R_s = 180 d and 360 d, geometrically similar meshes ({default})",
            "invariant" if sc["max |Omega/Omega_0 difference|"] < 1e-3 else "broken by the centripetal term"
            if "on" in label else "NOT invariant")
    row("W / R_s^beta, beta = 1 - alpha/2", "beta = 1 - alpha/2", f"beta = {1 - a / 2:.3f} +- {_f(res['exponent']['0.5']['uncertainty'] / 2, '.3f')} from our alpha", "-",
        "follows from the invariance above")
    causes, ec0 = res.get("causes", {}), res["exponent_causes"].get("eps_1e-5")
    base_wp = causes.get("as in the sweeps (eps 1e-4 Omega_0, R_o 1.5 R_s, phi 0.6)")
    fine_wp = causes.get("regularisation eps = 1e-5 Omega_0")
    if base_wp is not None and fine_wp is not None and ec0:
        row("Regularisation error of the numbers above (eps = 1e-4 -> 1e-5 Omega_0)", "-",
            f"omega_p at the transition centre {fine_wp - base_wp:+.1e}; alpha (H/R_s = 0.5) "
            f"{ec0['exponent'] - ec0['default_mesh_exponent']:+.1e}", default,
            _regularisation_verdict(fine_wp - base_wp, causes.get("mesh h/2"), base_wp))
    co = res["coulomb"]
    row("Coulomb limit (Unger 2004): open/closed switch, coexistence", "-",
        f"switch {co['switch_height']:.4f}; both stable {co['coexistence'][0]:.4f}-{co['coexistence'][1]:.4f}",
        "shooting (ODE tolerance 1e-11 -> 1e-12 moves them < 1e-11)",
        f"FEM centre at 0.16 rad/s: {_f(c16['centre'])} +- {_f(e16.get('centre'))}")
    c5 = co["open_0.5"]
    slow = res["slowest_open"]
    if slow:
        row("Rate-independent limit at H/R_s = 0.5 (FEM as Omega_0 -> 0 against the Coulomb band)", "-",
            "; ".join(f"Omega_0 = {r['rate']:g} rad/s: centre {r['surface_centre']:.4f} +- "
                      f"{_f(r['surface_centre_error'], '.1e')}, torque {r['torque_ratio']:.4f} +- "
                      f"{_f(r['torque_ratio_error'], '.1e')}" for r in slow)
            + f"; Coulomb (polygons N, 2N): centre {c5['surface_centre']:.4f} +- {c5['surface_centre_error']:.0e}, "
              f"torque {c5['torque_ratio']:.4f} +- {c5['torque_ratio_error']:.0e}",
            resolution, f"approaches it: centre within {abs(slow[0]['surface_centre'] - c5['surface_centre']):.1e} R_s, "
            f"torque within {abs(slow[0]['torque_ratio'] / c5['torque_ratio'] - 1):.1%} (mesh errors above)")
    ec = res["exponent_causes"]
    exponent_rows = "\n".join(
        f"| {label} | {c['exponent']:.3f} +- {_f(c['fit_error'], '.3f')} | {c['exponent'] - c['default_mesh_exponent']:+.3f} |"
        for label, c in ec.items())
    causes = "\n".join(f"| {k} | {_f(v, '.4f')} |" for k, v in res["causes"].items())
    return f"""# Reproduction of Jop, PRE 77, 032301 (2008){' (--quick: coarse mesh, qualitative only)' if quick else ''}

Written by `fem-couette reproduce{' --quick' if quick else ''}`; every number below is computed by it
(`reproduction.json` holds them all, the figures are in `figures/`). This invocation took {res['wall_s']:.0f} s,
reusing what OUT/sweeps already held; its {res['cases']} sweep cases took {res['case_seconds']:.0f} s of solves
when they were computed (run in {res['processes']} processes).

| claim | paper | ours | mesh / regularisation | verdict |
|---|---|---|---|---|
{chr(10).join(rows)}

## Causes tested at our transition centre (H/R_s = {_f(res.get('causes_height'))}, 0.16 rad/s): omega_p

| change | omega_p |
|---|---|
{causes}

## Causes tested for the width exponent at H/R_s = 0.5 ({default}; the same rates, one change each)

Without any change this mesh gives alpha = {_f(next(iter(ec.values()))['default_mesh_exponent'] if ec else None, '.3f')}.

| change | alpha | shift |
|---|---|---|
{exponent_rows}

Figures: {', '.join(res['figures'])}.
"""


def _height_verdict(centre, error) -> str:
    """The paper gives one digit (~0.7, i.e. 0.65-0.75); say where ours falls and by how much it differs."""
    if centre is None:
        return "no transition found"
    d = centre - PAPER["transition_height"]
    inside = abs(d) + (error or 0.0) < 0.05
    return (f"{'within' if inside else 'not within'} the paper's one-digit value (0.65-0.75); "
            f"difference {d:+.4f}")


def _width_verdict(res, c16) -> str:
    maps = {m["label"].split(":")[0]: m for m in res["maps"]}
    regimes = ", ".join(f"{m['height_ratio']:.3f}: {m['regime']} ({m['precession']:.3f})" for m in maps.values())
    return f"ours at the paper's heights: {regimes}"


def _exponent_verdict(e: dict) -> str:
    """Agreement with the paper's exponent within two standard uncertainties."""
    shift = e["exponent"] - PAPER["exponent"]
    u = e["uncertainty"]
    if not math.isfinite(u):
        return f"differs by {shift:+.3f} (no uncertainty)"
    return (f"agrees ({abs(shift) / u:.1f} sigma)" if abs(shift) <= 2 * u else
            f"differs by {shift:+.3f} ({abs(shift) / u:.1f} sigma)")


def _trend(local: list[dict]) -> str:
    slopes = [x["exponent"] for x in local]
    return (" (rising with Omega_0)" if all(b > a for a, b in zip(slopes, slopes[1:])) else
            " (falling with Omega_0)" if all(b < a for a, b in zip(slopes, slopes[1:])) else "")


def _regularisation_verdict(shift: float, refined_value, value) -> str:
    if refined_value is None:
        return "-"
    mesh = abs(refined_value - value)
    return (f"{'negligible' if abs(shift) < 0.1 * mesh else 'not negligible'} against the mesh error of omega_p "
            f"there ({mesh:.1e})")


def _step(plan: Plan, rate: float | None = None) -> str:
    h = np.diff(sorted(plan.heights if rate is None else plan.refined_heights[rate]))
    return f"{h.min():.3f}-{h.max():.3f}"
