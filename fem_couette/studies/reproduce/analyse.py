"""The paper's numbers from the stored sweeps, one function per study, each with its error bar (the finest
level against the default mesh)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from fem_couette.model.laws import fenistein_centre
from fem_couette.model.scene import Scene
from fem_couette.studies.reproduce.measures import difference, hysteresis, power_law, steepest, transition
from fem_couette.studies.reproduce.plan import Plan, exponent_causes


def case_qoi(out: Path, sweep_name: str, row: dict) -> dict:
    """The full quantities of interest of a sweep case (its results.json under OUT/sweeps/NAME)."""

    case = Path(row["case_dir"])
    case = case if case.is_absolute() else out / "sweeps" / sweep_name / case
    return json.loads((case / "results.json").read_text())["qoi"]


class Levels:
    """The mesh levels of a plan: the finest, and the error bar of a number there (its difference from the
    default mesh, None when the plan has one level)."""

    def __init__(self, plan: Plan):
        self.finest = max(plan.levels)

    def error(self, fine, coarse):
        """The error bar of ``fine``: |fine - coarse|, or None on a one-level plan."""
        return difference(fine, coarse) if self.finest else None

    def with_error(self, fine, coarse) -> dict:
        """{value, error} of a number of the finest level."""
        return {"value": fine, "error": self.error(fine, coarse)}


def analyse(data: dict, plan: Plan, base: Scene, out: Path) -> dict:
    """Every number of the report, from the sweeps of ``data`` (and the stored cases under OUT/sweeps)."""
    s = data["sweeps"]
    return {**transitions(s, plan), **exponents(s, plan, base, out), **rate_limit(s, plan),
            **open_bands(s, plan)}


def transitions(s: dict, plan: Plan) -> dict:
    """The open -> closed transition at each rate (start, centre, end, width), its hysteresis between the
    increasing and decreasing sweeps, its continuity (the steepest interval sampled 8x finer), and on the
    paper's grid."""
    res = {"transition": {}, "hysteresis": {}}
    finest = Levels(plan).finest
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
    return res


def exponents(s: dict, plan: Plan, base: Scene, out: Path) -> dict:
    """The width exponent alpha (W ~ Omega_0^alpha) at H/R_s = 0.5 and 0.84, over parts of the rate range,
    measured below the surface, locally between neighbouring rates, and under each tested cause."""
    res = {"exponent": {}}
    finest = Levels(plan).finest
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
    return res


def rate_limit(s: dict, plan: Plan) -> dict:
    """The slowest open cases at H/R_s = 0.5 (towards the rate-independent limit) and the mesh error of the
    surface width at each rate."""
    levels = Levels(plan)
    finest, error = levels.finest, levels.error
    res = {}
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
    res["rate_0.5_width_error"] = {  # mesh error of the H/R_s = 0.5 surface width at each rate
        f"{w:g}": error(by_rate[finest][w]["surface_width"], by_rate[0][w]["surface_width"])
        for w in by_rate[finest] if w in by_rate[0] and by_rate[finest][w]["surface_width"]}

    return res


def open_bands(s: dict, plan: Plan) -> dict:
    """The open bands of Fig. 2d against the Fenistein law, the growth of their width with H, and their
    broadening at the second rate."""
    levels = Levels(plan)
    finest, error, with_error = levels.finest, levels.error, levels.with_error
    fast = plan.rates[1]
    res = {}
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
