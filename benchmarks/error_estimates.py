"""How good are the error bars? Effectivity (estimated / true error) of studies.error_bars over many scenes.

    python benchmarks/error_estimates.py [--processes 2]   # solve what is missing -> benchmarks/error_estimates/
    python benchmarks/error_estimates.py --report          # benchmarks/error_estimates.{md,png}
    python benchmarks/error_estimates.py --enriched        # the enriched estimate added to the stored scenes
    python benchmarks/error_estimates.py --enriched --again  # ... and made again where it is stored already
    python benchmarks/error_estimates.py --bars-again      # the two-level estimate made again on the stored scenes

Scenes (40): Jop's cell (demos/scenes/paper_open.toml with its graded P2 mesh as shipped, the computed band guide
included, its tolerances off so that each solve is scored on its own mesh) at H/R_s from 0.3 to 0.9 at 0.16 and
3.2 rad/s (open, two-band and closed), five heights at 0.05 rad/s, and hard cases: slow drives (0.016 and
0.0016 rad/s), a deep closed flow (H/R_s = 1) and the ends of the hard-case suite (H/R_s 0.39 and 0.84). For
each scene:

- the reference: graded P2 at levels 0, 1, 2 (every mesh size / 2^level), Richardson where the three are
  asymptotic (studies.convergence.richardson), else the finest, with that estimate's own error;
- at levels 0 (the default mesh) and -1: the solve, its error bars (the two-level estimate: a warm
  solve on a mesh twice as coarse that follows the fine solve's bands), and one more level twice as coarse
  again (following the coarse solve's bands), so that the report can also score the three-level alternative
  (observed order) on the same solves; and the enriched estimate (solver.error_estimate = "enriched": a warm
  solve of degree 3 on the same mesh, the default of a local solve at P2), with its time and whether it failed.

Resumable: one JSON per scene (benchmarks/error_estimates/NAME.json, atomic), written as soon as it is done.
Centripetal pressure off (the reference's meshes would each need the fixed point).
"""

from __future__ import annotations

import json
import math
import platform
import sys
import time
from pathlib import Path

import resumable  # benchmarks/resumable.py

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CASES_DIR = HERE / "error_estimates"
SCENE = ROOT / "demos/scenes/paper_open.toml"
R_S = 0.09
HEIGHTS = (0.3, 0.4, 0.5, 0.6, 0.65, 0.7, 0.71, 0.72, 0.73, 0.74, 0.75, 0.8, 0.9)  # open, two-band, closed
TRANSITION = (0.7, 0.71, 0.72, 0.73, 0.74, 0.75)  # H/R_s of the --tolerance sweep through the transition
TRANSITION_TOLERANCE = 1e-2  # on omega_p
RATES = (0.16, 3.2)
MIDDLE = (0.05, (0.5, 0.7, 0.72, 0.74, 0.8))  # a third rate: (rad/s, H/R_s)
# (H/R_s, rad/s): slow drives, a deep closed flow, the ends of the hard-case suite's heights
HARD = ((0.5, 0.016), (0.72, 0.016), (0.75, 0.016), (0.9, 0.016), (0.5, 0.0016), (0.72, 0.0016), (1.0, 0.16),
        (0.39, 0.16), (0.84, 0.16))
LEVELS = (0, -1)  # where the estimates are scored
REFERENCE_LEVELS = (0, 1, 2)
QUANTITIES = ("precession", "surface_centre", "surface_width", "axis_centre", "axis_width", "torque")
ORDER_SCAN = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0)  # assumed orders the report scores the two-level estimate with
SCALE_SCAN = (1.0, 1.5, 2.0, 2.5, 3.0)  # and the orders s of the enriched estimate's p-version scale
# the paper scene's mesh as shipped; its tolerances off, so that each level is one solve on its own mesh
SHIPPED_MESH = {"solver.tolerances": {}}


def scenes() -> list[dict]:
    out = [{"height_ratio": h, "rate": w} for w in RATES for h in HEIGHTS]
    out += [{"height_ratio": h, "rate": MIDDLE[0]} for h in MIDDLE[1]]
    out += [{"height_ratio": h, "rate": w, "hard": True} for h, w in HARD]
    for s in out:
        s["name"] = f"jop_H{s['height_ratio']:g}_w{s['rate']:g}"
    return out


def _scene(spec: dict, level: float):
    import fem_couette
    from fem_couette.model.scene import scale_mesh_sizes

    # the two-level estimate's records are this scene's; the enriched ones ask for their method by name
    scene = fem_couette.load_scene(SCENE, {**SHIPPED_MESH, "geometry.fill_height": spec["height_ratio"] * R_S,
                                           "drive.disc_angular_velocity": spec["rate"],
                                           "physics.centripetal_pressure": False, "solver.error_bars": False,
                                           "solver.error_estimate": "two-level"})
    return scale_mesh_sizes(scene, 2.0**-level)


def _values(sol) -> dict:
    q = sol.quantities
    return {name: getattr(q, name) for name in QUANTITIES}


def solve_scene(spec: dict) -> dict:
    """The record of one scene: reference levels, and per scored level the solve, its bars and the 4h solve."""
    import fem_couette
    from fem_couette.errors import ConvergenceError
    from fem_couette.model.scene import replace
    from fem_couette.solvers import steady
    from fem_couette.studies import error_bars
    from fem_couette.studies.convergence import richardson

    row = {**spec, "reference_levels": [], "levels": {}}
    try:
        previous = None
        for level in REFERENCE_LEVELS:
            t0 = time.perf_counter()
            sol = fem_couette.solve(_scene(spec, level), initial=previous)
            row["reference_levels"].append({"level": level, "dofs": sol.dofs, "wall_s": time.perf_counter() - t0,
                                            **_values(sol)})
            previous = sol
        row["reference"] = {name: richardson([r[name] for r in row["reference_levels"]]) for name in QUANTITIES}
        for level in LEVELS:
            # with the error bars on, as a user's solve: the parts computed in the solve are the estimate's time
            t0 = time.perf_counter()
            sol = fem_couette.solve(replace(_scene(spec, level), **{"solver.error_bars": True}))
            solve_s = time.perf_counter() - t0 - sol.qoi["_error_bars_s"]
            bars = error_bars.estimate(sol)
            estimate_s = bars.wall_s
            # the estimate's coarse solve again (the same mesh: its guide is sol's bands), and one level coarser
            coarse = steady.solve(error_bars.coarsened(sol.scene, error_bars.COARSENING), initial=sol, guide=sol)
            coarser = steady.solve(error_bars.coarsened(coarse.scene, error_bars.COARSENING), initial=coarse,
                                   guide=coarse)
            row["levels"][str(level)] = {
                "dofs": sol.dofs, "solve_s": solve_s, "estimate_s": estimate_s, "values": _values(sol),
                "bars": bars.row(), "coarse": _values(coarse), "coarser": _values(coarser),
                "ratios": [error_bars.mesh_ratio(sol, coarse), error_bars.mesh_ratio(coarse, coarser)],
                "enriched": enriched_record(sol), "method": error_bars.METHOD}
        row["ok"] = True
    except ConvergenceError as err:
        row.update(ok=False, diagnosis=" ".join(str(err).splitlines()))
    return row


def enriched_record(sol) -> dict:
    """The enriched estimate of ``sol`` (solver.error_estimate = "enriched": a warm solve of degree p + 1 on the
    same mesh), its parts and time, or why it failed (a solve that uses it falls back to the two-level one).
    Its time includes the parts the solve computed for the error bars (the Newton correction and the tangent in
    eps, its regularisation part)."""
    from fem_couette.errors import ConvergenceError
    from fem_couette.studies import error_bars

    t0 = time.perf_counter() - sol.qoi.get("_error_bars_s", 0.0)
    method = error_bars.ENRICHED_METHOD
    try:
        discretisation, regularisation = error_bars.enriched_errors(sol)
    except ConvergenceError as err:
        return {"failed": str(err).splitlines()[0][:200], "wall_s": time.perf_counter() - t0, "method": method}
    return {"discretisation": discretisation, "regularisation": regularisation, "wall_s": time.perf_counter() - t0,
            "method": method, "scale": error_bars.enriched_scale(sol.scene)}


def add_enriched(spec: dict) -> str:
    """The enriched estimate added to a stored scene's levels (the same solves again: their values must agree
    with the stored ones), for records stored before it existed, by another version of it (its method text
    differs) or where it failed; the record is written again, atomically."""
    import fem_couette
    from fem_couette.model.scene import replace
    from fem_couette.output.folders import write_json
    from fem_couette.studies import error_bars

    path = CASES_DIR / f"{spec['name']}.json"
    row = json.loads(path.read_text())

    def done(data):  # a failed enriched solve is tried again; --again: every one
        rich = data.get("enriched", {})
        return (rich and "failed" not in rich and rich.get("method") == error_bars.ENRICHED_METHOD
                and "--again" not in sys.argv)

    if not row.get("ok") or all(done(data) for data in row["levels"].values()):
        return f"{spec['name']}: nothing to add"
    for level, data in row["levels"].items():
        if done(data):
            continue
        # with the error bars on, as a user's solve: their parts computed in it are the estimate's time
        t0 = time.perf_counter()
        sol = fem_couette.solve(replace(_scene(spec, float(level)), **{"solver.error_bars": True,
                                                                        "solver.error_estimate": "enriched"}))
        solve_s = time.perf_counter() - t0 - sol.qoi["_error_bars_s"]
        _check_values(spec, level, _values(sol), data["values"])
        data["enriched"] = {**enriched_record(sol), "solve_s": solve_s}
    write_json(path, row)
    return f"{spec['name']}: enriched estimate added"


def bars_again(spec: dict) -> str:
    """The two-level estimate made again on a stored scene's levels, by the current code (the same solves again,
    with the error bars on, as a user's solve: their values must agree with the stored ones): its bars and its
    cost, the parts computed inside the solve (the correction and the regularisation tangent) counted in the
    estimate's time, not the solve's. The record is written again, atomically."""
    import fem_couette
    from fem_couette.model.scene import replace
    from fem_couette.output.folders import write_json
    from fem_couette.studies import error_bars

    path = CASES_DIR / f"{spec['name']}.json"
    row = json.loads(path.read_text())
    if not row.get("ok"):
        return f"{spec['name']}: not solved"
    for level, data in row["levels"].items():
        t0 = time.perf_counter()
        sol = fem_couette.solve(replace(_scene(spec, float(level)), **{"solver.error_bars": True}))
        solve_s = time.perf_counter() - t0 - sol.qoi["_error_bars_s"]
        _check_values(spec, level, _values(sol), data["values"])
        bars = error_bars.estimate(sol)
        data.update(solve_s=solve_s, estimate_s=bars.wall_s, bars=bars.row(), method=error_bars.METHOD)
    write_json(path, row)
    return f"{spec['name']}: two-level estimate made again"


def _check_values(spec: dict, level: str, values: dict, stored: dict) -> None:
    for name, value in values.items():
        if (value is None) != (stored[name] is None) or (value is not None and
                                                         abs(value - stored[name]) > 1e-6 * max(abs(stored[name]), 1e-3)):
            raise RuntimeError(f"{spec['name']} level {level}: {name} {value} against the stored {stored[name]}")


# --tolerance against fixed meshes: the oracle (the fastest graded level that meets the tolerance, known only
# afterwards) and uniform refinement, in the same run
TOLERANCE_CASES = (("jop_H0.5_w0.16", ("precession", "surface_centre"), (1e-2, 1e-3)),
                   ("jop_H0.7_w0.16", ("precession", "surface_centre"), (1e-2, 3e-3)),
                   ("jop_H0.9_w0.16", ("precession", "axis_centre"), (1e-2, 3e-3)))
LADDER = (-2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0)  # graded levels
UNIFORM = (12, 24, 48, 96, 192, 384)  # cells per side, P2 (to 384: at 96 none met the tighter tolerances, and
# a comparison needs the uniform mesh that does)
# the error bars that --tolerance trusts (solver.error_estimate), and the record key of each one's runs
ESTIMATES = (("two-level", "tolerance"), ("enriched", "tolerance_enriched"))


def tolerance_runs(spec: dict, names: tuple, tolerances: tuple) -> dict:
    """The fixed meshes' values and times, and solve_to_tolerance at each tolerance, for one scene."""
    import fem_couette
    from fem_couette.errors import ConvergenceError
    from fem_couette.model.scene import replace
    from fem_couette.studies import error_bars

    out = {"scene": spec["name"], "names": list(names), "ladder": [], "uniform": [], "tolerance": []}
    for level in LADDER:
        t0 = time.perf_counter()
        sol = fem_couette.solve(_scene(spec, level))
        out["ladder"].append({"level": level, "wall_s": time.perf_counter() - t0, "dofs": sol.dofs, **_values(sol)})
    for n in UNIFORM:
        scene = replace(_scene(spec, 0), **{"mesh.kind": "uniform", "mesh.cells": [n, n]})
        t0 = time.perf_counter()
        try:
            sol = fem_couette.solve(scene)
            out["uniform"].append({"cells": n, "wall_s": time.perf_counter() - t0, "dofs": sol.dofs, **_values(sol)})
        except ConvergenceError as err:
            out["uniform"].append({"cells": n, "wall_s": time.perf_counter() - t0, "failed": str(err)[:200]})
    for estimate, key in ESTIMATES:
        out[key] = []
        for tolerance in tolerances:
            scene = replace(_scene(spec, 0), **{"solver.error_estimate": estimate})
            t0 = time.perf_counter()
            try:
                sol = error_bars.solve_to_tolerance(scene, dict.fromkeys(names, tolerance))
                out[key].append({"tolerance": tolerance, "wall_s": time.perf_counter() - t0, "dofs": sol.dofs,
                                 "steps": sol.tolerance_steps, **_values(sol),
                                 "errors": {n: getattr(sol.error_bars, n).error for n in names}})
            except ConvergenceError as err:
                out[key].append({"tolerance": tolerance, "wall_s": time.perf_counter() - t0,
                                 "failed": " ".join(str(err).splitlines())[:300]})
    return out


def run_tolerance(case) -> str:
    name, names, tolerances = case
    spec = next(s for s in scenes() if s["name"] == name)
    _, wall = resumable.store(CASES_DIR, f"tolerance_{name}", lambda: tolerance_runs(spec, names, tolerances))
    return f"tolerance {name}: done in {wall:.0f} s"


def transition_runs() -> dict:
    """solve_to_tolerance on omega_p at each height of TRANSITION (0.16 rad/s): what a sweep case with
    --tolerance precession=TRANSITION_TOLERANCE runs (from rest here, so that each point stands alone)."""
    from fem_couette.errors import ConvergenceError
    from fem_couette.model.scene import replace
    from fem_couette.studies import error_bars

    out = {"tolerance": TRANSITION_TOLERANCE}
    for estimate, key in ESTIMATES:
        points = out["points" if key == "tolerance" else "points_enriched"] = []
        for ratio in TRANSITION:
            spec = {"height_ratio": ratio, "rate": 0.16}
            scene = replace(_scene(spec, 0), **{"solver.error_estimate": estimate})
            t0 = time.perf_counter()
            try:
                sol = error_bars.solve_to_tolerance(scene, {"precession": TRANSITION_TOLERANCE})
                bar = sol.error_bars.precession
                points.append({"height_ratio": ratio, "value": bar.value, "error": bar.error,
                               "steps": sol.tolerance_steps, "dofs": sol.dofs, "wall_s": time.perf_counter() - t0})
            except ConvergenceError as err:
                points.append({"height_ratio": ratio, "failed": " ".join(str(err).splitlines())[:300],
                               "wall_s": time.perf_counter() - t0})
    return out


DEMO_SCENES = ("paper_open", "paper_transition", "paper_closed", "fenistein2004", "annular_shear")
DEMO_REPEATS = 3  # timed solves of each scene and estimate (the median is reported), after an untimed one


def demo_scene_costs() -> dict:
    """The error bars' cost on the demo scenes as a user solves them (as shipped, centripetal pressure included,
    their tolerances off): for each estimate a solve with its error bars, DEMO_REPEATS times after an untimed
    one, in one process; the medians of the solve's time (without the parts it computed for the bars) and of the
    estimate's (with them), and the bars of the last."""
    import statistics

    import fem_couette
    from fem_couette.model.scene import replace
    from fem_couette.studies import error_bars

    out = {}
    for name in DEMO_SCENES:
        scene = fem_couette.load_scene(ROOT / "demos/scenes" / f"{name}.toml", {"solver.tolerances": {}})
        row = {}
        for estimate in ("two-level", "enriched"):
            chosen = replace(scene, **{"solver.error_estimate": estimate})
            error_bars.attach(fem_couette.solve(chosen))  # untimed: the process's first solve loads the forms
            runs = []
            for _ in range(DEMO_REPEATS):
                t0 = time.perf_counter()
                sol = fem_couette.solve(chosen)
                solve_s = time.perf_counter() - t0 - sol.qoi["_error_bars_s"]
                bars = error_bars.estimate(sol)
                runs.append((solve_s, bars.wall_s))
            row[estimate] = {"solve_s": statistics.median(r[0] for r in runs),
                             "estimate_s": statistics.median(r[1] for r in runs), "dofs": sol.dofs,
                             "bars": bars.row(), "note": bars.note}
        out[name] = row
    return out


def demo_report() -> list[str]:
    path = CASES_DIR / "demo_scenes.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    lines = ["## The demo scenes as a user solves them", "",
             f"demos/scenes as shipped (the paper scenes with their centripetal pressure), tolerances off: each "
             f"solved with either estimate's error bars, {DEMO_REPEATS} times after an untimed solve, in one "
             "process; the medians. Estimate / solve: its time (with the parts the solve computed for it) over the "
             "solve's (without them).", "",
             "| scene | dofs | solve s | two-level s | estimate / solve | enriched s | estimate / solve | "
             "torque: enriched error | two-level error | note |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, row in data.items():
        two, rich = row["two-level"], row["enriched"]
        note = "; ".join(n for n in (two["note"], rich["note"]) if n) or "-"
        lines.append(f"| {name} | {rich['dofs']} | {rich['solve_s']:.2f} | {two['estimate_s']:.2f} | "
                     f"{two['estimate_s'] / two['solve_s']:.2f} | {rich['estimate_s']:.2f} | "
                     f"{rich['estimate_s'] / rich['solve_s']:.2f} | {rich['bars']['torque']['error']:.1e} | "
                     f"{two['bars']['torque']['error']:.1e} | {note} |")
    return lines + [""]


def run_and_store(spec: dict) -> str:
    row, wall = resumable.store(CASES_DIR, spec["name"], lambda: solve_scene(spec))
    return f"{spec['name']}: {'done' if row['ok'] else 'FAILED'} in {wall:.0f} s"


def missing() -> list[dict]:
    return resumable.missing(scenes(), CASES_DIR)


def load() -> list[dict]:
    return resumable.load(scenes(), CASES_DIR)


# ------------------------------------------------------------------------------------------------ report

def three_level(values: list, ratios: list, degree: int = 2):
    """The alternative scored beside the two-level estimate: the observed order of three meshes (h, 2h, 4h),
    kept within [1, 2 degree], e = |q_h - q_2h| / (2^p - 1); where the changes do not shrink with one sign,
    the larger change."""
    if values[0] is None or values[1] is None:
        return None
    d1 = values[0] - values[1]
    if values[2] is None:
        return abs(d1) / (ratios[0] ** degree - 1)
    d2 = values[1] - values[2]
    if d1 == 0 or d1 * d2 < 0 or abs(d2) <= abs(d1):
        return max(abs(d1), abs(d2))
    p = min(2.0 * degree, max(1.0, math.log(abs(d2) / abs(d1)) / math.log(math.sqrt(ratios[0] * ratios[1]))))
    return abs(d1) / (ratios[0] ** p - 1)


def _exact_order(fine, coarse, ratio: float, true: float) -> dict:
    """|q_h - q_H|, H/h, and the order p* for which the two-level estimate would equal the true error."""
    if coarse is None or true <= 0:
        return {"difference": None, "ratio": ratio, "exact_order": None}
    difference = abs(fine - coarse)
    exact = math.log1p(difference / true) / math.log(ratio) if difference > 0 else 0.0
    return {"difference": difference, "ratio": ratio, "exact_order": exact}


def regime(omega_p):
    if omega_p is None:
        return "-"
    return "open" if omega_p < 0.03 else "closed" if omega_p > 0.97 else "two-band"


def scores(rows: list[dict]) -> list[dict]:
    """One entry per (scene, level, quantity) with a finite true error above the reference's own error."""
    from fem_couette.studies.error_bars import discretisation_errors

    out = []
    for row in rows:
        if not row.get("ok"):
            continue
        for level, data in row["levels"].items():
            for name in QUANTITIES:
                ref = row["reference"][name]
                value = data["values"][name]
                if value is None or ref["extrapolated"] is None:
                    continue
                true = abs(value - ref["extrapolated"])
                ref_error = ref["error_finest"] or 0.0
                bar = data["bars"][name]
                out.append({
                    "scene": row["name"], "level": int(level), "quantity": name, "rate": row["rate"],
                    "height_ratio": row["height_ratio"], "regime": regime(row["levels"]["0"]["values"]["precession"]),
                    "value": value, "true": true, "reference_error": ref_error, "resolved": true > 3 * ref_error,
                    # the two-level estimate (its coarse solve is the stored "coarse": the same mesh and start)
                    "two_level": bar["discretisation"],
                    "two_level_p2": discretisation_errors(data["values"], data["coarse"], data["ratios"][0],
                                                          2.0)[name],
                    "total": bar["error"],
                    "three_level": three_level([value, data["coarse"][name], data["coarser"][name]], data["ratios"]),
                    **_exact_order(value, data["coarse"][name], data["ratios"][0], true),
                    "cost": data["estimate_s"] / data["solve_s"],
                    **_enriched_entry(data, name)})
    return out


def _enriched_entry(data: dict, name: str) -> dict:
    """The discretisation and regularisation parts of one quantity's bar under solver.error_estimate =
    "enriched": the enriched estimate, or the two-level one where its solve failed (as a solve falls back), and
    whether it failed (None: no enriched estimate stored)."""
    rich = data.get("enriched")
    if rich is None:
        return {"enriched": None, "enriched_failed": None, "enriched_regularisation": None, "enriched_raw": None}
    failed = "failed" in rich
    if failed:  # the two-level bar the solve falls back to
        discretisation, regularisation = (data["bars"][name][k] for k in ("discretisation", "regularisation"))
        raw = None
    else:
        discretisation, regularisation = rich["discretisation"][name], rich["regularisation"][name]
        # |q_h - q_h^(p+1)| itself, without the p-version scale (records made before it have none)
        raw = None if discretisation is None else discretisation / rich.get("scale", 1.0)
    return {"enriched": discretisation, "enriched_failed": failed, "enriched_regularisation": regularisation,
            "enriched_raw": raw}


H_P_ORDERS = (0.5, 6.0)  # the range of s that h_p_combined solves for


def h_p_combined(entry: dict) -> float | None:
    """The two-level and the enriched estimate combined (enriched_report says why): s solves
    ((H/h)^s - 1) / (1 - (2/3)^(2 s)) = |q_h - q_H| / |q_h - q_h^3| within H_P_ORDERS, and
    e_h = |q_h - q_H| / ((H/h)^s - 1)."""
    difference, enriched, ratio = entry["difference"], entry["enriched_raw"], entry["ratio"]
    if difference is None or enriched is None:
        return None
    if enriched == 0:
        return difference / (ratio ** 2 - 1)

    def gap(s):
        return (ratio ** s - 1) / (1 - (2 / 3) ** (2 * s)) - difference / enriched

    from scipy.optimize import brentq

    low, high = H_P_ORDERS  # gap increases with s
    s = low if gap(low) >= 0 else high if gap(high) <= 0 else brentq(gap, low, high, xtol=1e-12)
    return difference / (ratio ** s - 1)


def _fraction(entries, key):
    good = [e for e in entries if e[key] is not None and e["true"] > 0 and 1 / 3 <= e[key] / e["true"] <= 3]
    return len(good), len([e for e in entries if e[key] is not None])


def write_report(rows: list[dict]) -> None:
    import numpy as np

    from fem_couette.studies.error_bars import SINGULAR_ORDER

    entries = scores(rows)
    resolved = [e for e in entries if e["resolved"]]
    lines = ["# Error bars: effectivity over many scenes (generated by benchmarks/error_estimates.py --report)", "",
             f"Machine: Python {sys.version.split()[0]}, {platform.platform()}. {len(rows)} scenes "
             f"({sum(bool(r.get('ok')) for r in rows)} solved on every mesh), estimates scored at levels "
             f"{', '.join(map(str, LEVELS))} (0: the scene's default graded P2 mesh; -1: twice as coarse). "
             "Jop's cell from demos/scenes/paper_open.toml, centripetal pressure off.", "",
             "Effectivity = estimated / true discretisation error; the true error is |q_h - q*| with q* the "
             "Richardson reference of levels 0, 1, 2 (or the finest where not asymptotic). Only cases whose true "
             "error exceeds 3 times the reference's own error are scored (else the reference cannot tell); "
             f"{len(resolved)} of {len(entries)} (scene, mesh, quantity) cases are.", "",
             "A solve's default (solver.error_estimate = \"auto\") is the enriched estimate for this local law at P2 (its "
             "section follows); first three two-level estimates of the same solves: the one solver.error_estimate = "
             "\"two-level\" makes (order p = 1.5 on this no-slip bottom, "
             "studies.error_bars.assumed_order; its coarse level follows the fine solve's bands), the same with "
             "the smooth-solution order p = 2, and three levels (h, 2h, 4h) with the observed order.", "",
             "| quantity | cases | two-level, p = 1.5 in [1/3, 3] | under (< 1/3) | median effectivity | "
             "two-level, p = 2 in [1/3, 3] | under | three-level in [1/3, 3] |", "|---|---|---|---|---|---|---|---|"]
    for name in QUANTITIES:
        group = [e for e in resolved if e["quantity"] == name]
        if not group:
            continue
        a, n = _fraction(group, "two_level")
        c, k = _fraction(group, "two_level_p2")
        b, m = _fraction(group, "three_level")
        eff = [e["two_level"] / e["true"] for e in group if e["two_level"] is not None and e["true"] > 0]
        eff2 = [e["two_level_p2"] / e["true"] for e in group if e["two_level_p2"] is not None and e["true"] > 0]
        lines.append(f"| {name} | {n} | {a}/{n} = {a / max(n, 1):.0%} | {sum(x < 1 / 3 for x in eff)} | "
                     f"{np.median(eff):.2f} | {c}/{k} = {c / max(k, 1):.0%} | {sum(x < 1 / 3 for x in eff2)} | "
                     f"{b}/{m} = {b / max(m, 1):.0%} |")
    lines += enriched_report(rows, resolved)
    orders = [row["reference"][q]["order"] for row in rows if row.get("ok") for q in QUANTITIES
              if row["reference"][q]["order"] is not None]
    if orders:
        q1, q2, q3 = np.percentile(orders, [25, 50, 75])
        lines += ["", f"Observed orders of the references' asymptotic triples (levels 0, 1, 2; {len(orders)} of them): "
                      f"median {q2:.2f}, quartiles {q1:.2f}-{q3:.2f}. The two-level estimate assumes "
                      f"{SINGULAR_ORDER:g} on a no-slip bottom, where the velocity jump at the disc's edge holds P2 "
                      "below its smooth order (median 1.56 on the former mesh, 0.5 d at the disc's edge against 0.05 d "
                      "here: this report of commit f699e7c); an order assumed too low over-estimates the error, one too high under-estimates it."]
    lines += ["", "Could another assumed order do better? The fraction in [1/3, 3] of the same two-level estimate "
              "with each order p, and the order p* that would have made each case exact ((H/h)^p* - 1 = "
              "|q_h - q_H| / true error; its 10th, 50th and 90th percentiles):", "",
              "| quantity | " + " | ".join(f"p = {p:g}" for p in ORDER_SCAN) + " | p* 10% | p* 50% | p* 90% |",
              "|---|" + "---|" * (len(ORDER_SCAN) + 3)]
    for name in QUANTITIES:
        group = [e for e in resolved if e["quantity"] == name and e["exact_order"] is not None]
        if not group:
            continue
        cells = []
        for order in ORDER_SCAN:
            inside = sum(1 / 3 <= e["difference"] / (e["ratio"] ** order - 1) / e["true"] <= 3 for e in group)
            cells.append(f"{inside / len(group):.0%}")
        lows = np.percentile([e["exact_order"] for e in group], [10, 50, 90])
        lines.append(f"| {name} | " + " | ".join(cells) + " | " + " | ".join(f"{v:.2f}" for v in lows) + " |")
    lines += ["", "By mesh (level 0 is the scene's default mesh), in [1/3, 3]:", "",
              "| quantity | " + " | ".join(f"{what}, level {lev}" for what in ("two-level", "enriched")
                                         for lev in LEVELS) + " |",
              "|---|" + "---|" * 2 * len(LEVELS)]
    for name in QUANTITIES:
        cells = []
        for key in ("two_level", "enriched"):
            for lev in LEVELS:
                a, n = _fraction([e for e in resolved if e["quantity"] == name and e["level"] == lev], key)
                cells.append(f"{a}/{n}" + (f" = {a / n:.0%}" if n else ""))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "By regime (every quantity), in [1/3, 3]:", "", "| regime | cases | two-level | enriched |",
              "|---|---|---|---|"]
    for reg in ("open", "two-band", "closed"):
        group = [e for e in resolved if e["regime"] == reg]
        a, n = _fraction(group, "two_level")
        b, m = _fraction(group, "enriched")
        if n:
            lines.append(f"| {reg} | {n} | {a / n:.0%} | {b / max(m, 1):.0%} |")
    costs = [e["cost"] for e in entries if e["quantity"] == "torque"]
    if costs:
        from fem_couette.studies import error_bars

        levels = [data for row in rows if row.get("ok") for data in row["levels"].values()]
        current = sum(data.get("method") == error_bars.METHOD for data in levels)
        lines += ["", f"Cost of the two-level estimate (its coarse solve, and the Newton correction and the "
                      f"regularisation's tangent computed in the solve) over the solve: median {np.median(costs):.2f}, range "
                      f"{min(costs):.2f}-{max(costs):.2f} (target: at most 1.5); made by the current version of "
                      f"the method on {current} of {len(levels)} meshes.", ""]
    lines += tolerance_report({r["name"]: r for r in rows})
    lines += transition_report({r["name"]: r for r in rows})
    lines += demo_report()
    failed = [r for r in rows if not r.get("ok")]
    if failed:
        lines += ["Scenes that failed:", ""] + [f"- {r['name']}: {r.get('diagnosis', '')[:300]}" for r in failed] + [""]
    lines += ["## Every scored case", "", "| scene | level | regime | quantity | value error (true) | reference error | "
              "two-level | effectivity | three-level | effectivity |", "|---|---|---|---|---|---|---|---|---|---|"]
    for e in entries:
        def eff(key, e=e):
            return "-" if e[key] is None or e["true"] == 0 else f"{e[key] / e['true']:.2f}"
        lines.append(f"| {e['scene']} | {e['level']} | {e['regime']} | {e['quantity']} | {e['true']:.2e} | "
                     f"{e['reference_error']:.1e}{'' if e['resolved'] else ' (not scored)'} | "
                     f"{e['two_level'] if e['two_level'] is None else format(e['two_level'], '.2e')} | "
                     f"{eff('two_level')} | "
                     f"{e['three_level'] if e['three_level'] is None else format(e['three_level'], '.2e')} | "
                     f"{eff('three_level')} |")
    (HERE / "error_estimates.md").write_text("\n".join(lines) + "\n")
    _plot(resolved)


def _methods(levels: list[dict]) -> str:
    """How many of the stored enriched estimates the current version of the method made."""
    from collections import Counter

    from fem_couette.studies import error_bars

    counts = Counter(data["enriched"].get("method") == error_bars.ENRICHED_METHOD for data in levels)
    return f"the current version: {counts[True]} of {len(levels)} meshes"


def _costs_by_level(rows: list[dict]) -> str:
    """The enriched estimate's cost over the solve on each scored level: its median, and how many within 1.5."""
    import numpy as np

    parts = []
    for lev in LEVELS:
        costs = [data["enriched"]["wall_s"] / data["enriched"].get("solve_s", data["solve_s"]) for row in rows
                 if row.get("ok") for key, data in row["levels"].items() if int(key) == lev
                 and "enriched" in data and "failed" not in data["enriched"]]
        if costs:
            parts.append(f"level {lev}: median {np.median(costs):.2f}, {sum(c <= 1.5 for c in costs)} of {len(costs)} "
                         "within 1.5")
    return "; ".join(parts)


def enriched_report(rows: list[dict], resolved: list[dict]) -> list[str]:
    """The enriched estimate against the two-level one on the same scored cases, its failures (where a
    solve falls back to the two-level estimate) and its cost."""
    import numpy as np

    levels = [data for row in rows if row.get("ok") for data in row["levels"].values() if "enriched" in data]
    if not levels:
        return []
    failed = [data for data in levels if "failed" in data["enriched"]]
    costs = [data["enriched"]["wall_s"] / data["enriched"].get("solve_s", data["solve_s"]) for data in levels
             if "failed" not in data["enriched"]]
    from fem_couette.studies.error_bars import SINGULAR_ORDER

    lines = ["", "The enriched estimate (solver.error_estimate = \"enriched\": |q_h - q_h^(p+1)| / (1 - (p / (p + 1))^(2 s)), "
             "a warm solve of degree p + 1 = 3 on the same mesh, from 10 eps to eps, s the order the two-level estimate "
             f"assumes ({SINGULAR_ORDER:g} here: the scale is {1 / (1 - (2 / 3) ** (2 * SINGULAR_ORDER)):.3f}); its "
             "regularisation part from the tangent of the solve's Newton system, as the two-level one's), on the same "
             "scored cases, each estimated by the "
             f"version of the method this report's records name ({_methods(levels)}). Its solve failed on {len(failed)} "
             f"of {len(levels)} meshes (a solve then falls back to the two-level estimate, and so is it scored here). "
             f"Its cost over the solve: median {np.median(costs):.2f}, range {min(costs):.2f}-{max(costs):.2f}, where it "
             f"converged (target: 1.5); {_costs_by_level(rows)}.", "",
             "Covers: the estimate is at least the true error (the bar contains the converged value). Unscaled: "
             "|q_h - q_h^(p+1)| alone, the estimate before its p-version scale. h-p: both estimates combined "
             "(h_p_combined; not shipped, it would cost both).", "",
             "| quantity | cases | enriched (fallback included) in [1/3, 3] | under (< 1/3) | over (> 3) | median "
             "effectivity | covers | unscaled in [1/3, 3] | covers | median | two-level in [1/3, 3] | covers "
             "| h-p in [1/3, 3] | covers | median |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in QUANTITIES:
        group = [e for e in resolved if e["quantity"] == name and e["enriched_failed"] is not None]
        if not group:
            continue
        eff = [e["enriched"] / e["true"] for e in group if e["enriched"] is not None]
        raw = [e["enriched_raw"] / e["true"] for e in group if e["enriched_raw"] is not None]
        inside = sum(1 / 3 <= x <= 3 for x in eff)
        a, n = _fraction(group, "two_level")
        covers = sum(e["two_level"] >= e["true"] for e in group if e["two_level"] is not None)
        combined = [h_p_combined(e) / e["true"] for e in group if not e["enriched_failed"]
                    and h_p_combined(e) is not None]
        lines.append(f"| {name} | {len(eff)} | {inside}/{len(eff)} = {inside / max(len(eff), 1):.0%} | "
                     f"{sum(x < 1 / 3 for x in eff)} | {sum(x > 3 for x in eff)} | {np.median(eff):.2f} | "
                     f"{sum(x >= 1 for x in eff)} | {sum(1 / 3 <= x <= 3 for x in raw)}/{len(raw)} | "
                     f"{sum(x >= 1 for x in raw)} | {np.median(raw):.2f} | "
                     f"{a}/{n} = {a / max(n, 1):.0%} | {covers} | "
                     f"{sum(1 / 3 <= x <= 3 for x in combined)}/{len(combined)} | {sum(x >= 1 for x in combined)} | "
                     f"{np.median(combined):.2f} |")
    lines += ["", "The unscaled difference almost never contains the converged value: the degree p + 1 solution's own "
              "error has the sign of the degree p one's and a good part of its size wherever the velocity jump at the "
              "disc's edge or an unresolved yield surface limits both degrees alike, so |q_h - q_h^(p+1)| = "
              "(1 - c) e_h with 0 < c < 1. If q converges as h^s under refinement, the p-version's rate on a fixed "
              "mesh is twice the h-version's (Babuska & Suri, SIAM J. Numer. Anal. 24, 1987): c = (p / (p + 1))^(2 s). "
              "The shipped scale takes for s the order the two-level estimate assumes (chosen from the observed "
              "orders below before this scale existed, not from this table). The h-p column measures s instead, "
              "case by case: the two estimates' ratio |q_h - q_H| / |q_h - q_h^(p+1)| = ((H/h)^s - 1) / (1 - c) "
              "gives s (kept within [0.5, 6]) and then e_h = |q_h - q_H| / ((H/h)^s - 1); the two-level "
              "difference's mesh noise comes with it, at the cost of both estimates (about 1.9 times the solve).", "",
              "How much the scale's s matters (the enriched estimate with each s in the scale, same cases: in "
              "[1/3, 3], and covers):", "",
              "| quantity | " + " | ".join(f"s = {order:g}" for order in SCALE_SCAN) + " |",
              "|---|" + "---|" * len(SCALE_SCAN)]
    for name in QUANTITIES:
        raw = [e["enriched_raw"] / e["true"] for e in resolved if e["quantity"] == name
               and e["enriched_raw"] is not None]
        if not raw:
            continue
        cells = []
        for order in SCALE_SCAN:
            scaled = [x / (1 - (2 / 3) ** (2 * order)) for x in raw]
            cells.append(f"{sum(1 / 3 <= x <= 3 for x in scaled)}/{len(raw)}, {sum(x >= 1 for x in scaled)}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "![effectivity of the enriched estimate](error_estimates_enriched.png)"]
    under = sorted((e["scene"], e["level"], e["value"], e["true"], e["enriched_regularisation"]) for e in resolved
                   if e["quantity"] == "precession" and not e["enriched_failed"] and e["enriched"] is not None
                   and e["enriched"] / e["true"] < 1 / 3)
    if under:
        creep = [u for u in under if u[4] is not None and u[4] > 3 * u[3]]
        lines += ["", "Where the enriched precession is under 1/3 of the true error (scene, level: omega_p, its true "
                  "discretisation error, its estimated regularisation error): "
                  + "; ".join(f"{scene}, {level}: {value:.1e}, {true:.1e}, {reg:.1e}" if reg is not None else
                              f"{scene}, {level}: {value:.1e}, {true:.1e}, -" for scene, level, value, true, reg
                              in under) + ".",
                  "", f"In {len(creep)} of these {len(under)} the estimated regularisation error is more than 3 times "
                  "the true discretisation error: there omega_p is the creep of the regularised plug above the disc "
                  "(open regime), which vanishes with eps (its estimated regularisation error is "
                  + (f"{min(u[4] / abs(u[2]) for u in creep):.2f}-{max(u[4] / abs(u[2]) for u in creep):.2f}"
                     if creep else "-")
                  + " times omega_p itself). The error bar as a whole (discretisation + regularisation) is larger "
                  "than the true discretisation error in each; the effectivity above scores the discretisation part "
                  "alone, and so counts these as failures."]
    return lines


def _true_errors(row: dict, ref: dict) -> dict:
    return {n: abs(row[n] - v) if row.get(n) is not None and v is not None else math.inf for n, v in ref.items()}


def _fastest(rows: list[dict], ref: dict, tolerance: float | dict) -> float | None:
    """The least time of the fixed meshes whose true errors are within ``tolerance`` (one for every quantity,
    or one each)."""
    bound = tolerance if isinstance(tolerance, dict) else dict.fromkeys(ref, tolerance)
    ok = [r for r in rows if "failed" not in r and all(e <= bound[n] for n, e in _true_errors(r, ref).items())]
    return min((r["wall_s"] for r in ok), default=None)


def tolerance_report(by_name: dict) -> list[str]:
    lines = ["## --tolerance against fixed meshes (same run)", "",
             "The oracle is the fastest of the graded levels " + ", ".join(f"{v:g}" for v in LADDER) + " whose true "
             "errors (against the scene's reference above) are all within the tolerance, known only afterwards; "
             "uniform: P2 on " + ", ".join(f"{n} x {n}" for n in UNIFORM) + " cells, the fastest that meets it; "
             "uniform, same errors: the fastest of them whose true errors are all within those the --tolerance "
             "solve reached (mostly well inside the tolerance: the same accuracy, a work-precision comparison).", "",
             "| scene | quantities | tolerance | estimate | --tolerance wall s | meshes | true errors | met | oracle s "
             "| ratio | uniform s | ratio | uniform s, same errors | ratio |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, names, _ in TOLERANCE_CASES:
        path = CASES_DIR / f"tolerance_{name}.json"
        if not path.exists() or name not in by_name or not by_name[name].get("ok"):
            continue
        data = json.loads(path.read_text())
        ref = {n: by_name[name]["reference"][n]["extrapolated"] for n in names}
        for estimate, run in ((e, r) for e, key in ESTIMATES for r in data.get(key, [])):
            tol = run["tolerance"]
            oracle, uniform = _fastest(data["ladder"], ref, tol), _fastest(data["uniform"], ref, tol)
            cells = [f"{name}", ", ".join(names), f"{tol:g}", estimate, f"{run['wall_s']:.2f}"]
            same = None
            if "failed" in run:
                cells += ["-", f"failed: {run['failed'][:120]}", "no"]
            else:
                true = _true_errors(run, ref)
                cells += [str(run["steps"]), ", ".join(f"{v:.1e}" for v in true.values()),
                          "yes" if max(true.values()) <= tol else "NO"]
                same = _fastest(data["uniform"], ref, true)
            for t in (oracle, uniform):
                cells += ["none meets it" if t is None else f"{t:.2f}",
                          "-" if t is None else f"{run['wall_s'] / t:.2f}"]
            slowest = max(r["wall_s"] for r in data["uniform"])
            cells += ([f"none to {UNIFORM[-1]} x {UNIFORM[-1]}", f"< {run['wall_s'] / slowest:.3f}"]
                      if same is None and "failed" not in run else
                      ["-", "-"] if same is None else [f"{same:.2f}", f"{run['wall_s'] / same:.3f}"])
            lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def transition_report(by_name: dict) -> list[str]:
    path = CASES_DIR / "transition.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    tol = data["tolerance"]
    lines = ["## A --tolerance sweep through the transition (0.16 rad/s)", "",
             f"omega_p with --tolerance precession={tol:g} at each height, against the reference of that scene "
             "(its own error beside it): within means |omega_p - reference| <= tolerance + the reference's error. "
             "Each height with either error estimate (solver.error_estimate), in the same run.",
             "", "| H/R_s | estimate | omega_p | estimated error | reference | reference error | true error | within | "
             "meshes | wall s |", "|---|---|---|---|---|---|---|---|---|---|"]
    series = {}
    for estimate, key in ESTIMATES:
        points = series[estimate] = []
        for p in data.get("points" if key == "tolerance" else "points_enriched", []):
            ref = by_name.get(f"jop_H{p['height_ratio']:g}_w0.16", {}).get("reference", {}).get("precession")
            if "failed" in p:
                lines.append(f"| {p['height_ratio']:g} | {estimate} | failed: {p['failed'][:120]} | - | - | - | - | "
                             f"no | - | {p['wall_s']:.1f} |")
                continue
            if ref is None or ref["extrapolated"] is None:
                continue
            true = abs(p["value"] - ref["extrapolated"])
            within = true <= tol + (ref["error_finest"] or 0.0)
            points.append((p, ref))
            lines.append(f"| {p['height_ratio']:g} | {estimate} | {p['value']:.4f} | {p['error']:.1e} | "
                         f"{ref['extrapolated']:.4f} | {ref['error_finest']:.1e} | {true:.1e} | "
                         f"{'yes' if within else 'NO'} | {p['steps']} | {p['wall_s']:.1f} |")
    for estimate, points in series.items():
        if points:
            lines.append(f"\n{estimate}: {sum(p['wall_s'] for p, _ in points):.1f} s over the sweep.")
    if any(series.values()):
        def draw(ax):
            for k, (estimate, points) in enumerate(series.items()):
                ax.errorbar([p["height_ratio"] + 0.002 * k for p, _ in points], [p["value"] for p, _ in points],
                            yerr=[p["error"] for p, _ in points], fmt="o^"[k], capsize=4,
                            label=f"--tolerance precession={tol:g}, {estimate}")
            points = next(points for points in series.values() if points)
            ax.errorbar([p["height_ratio"] + 0.004 for p, _ in points], [r["extrapolated"] for _, r in points],
                        yerr=[r["error_finest"] or 0 for _, r in points], fmt="s", capsize=4, mfc="none",
                        label="reference (graded P2, levels 0-2)")
            ax.set_xlabel("H / R_s")
            ax.set_ylabel("omega_p")
            ax.legend(fontsize=8)
            ax.set_title("the transition at 0.16 rad/s, with error bars")

        resumable.savefig(HERE / "error_estimates_transition.png", draw)
        lines += ["", "![omega_p through the transition](error_estimates_transition.png)", ""]
    return lines


def _plot(entries):
    resumable.savefig(HERE / "error_estimates.png", lambda ax: _draw_effectivity(ax, entries, "two_level"), (7, 4.5))
    resumable.savefig(HERE / "error_estimates_enriched.png", lambda ax: _draw_effectivity(ax, entries, "enriched"),
                      (7, 4.5))


def _draw_effectivity(ax, entries, key: str):
    markers = {"precession": "o", "surface_centre": "s", "surface_width": "^", "axis_centre": "v",
               "axis_width": "<", "torque": "D"}
    for name, marker in markers.items():
        group = [e for e in entries if e["quantity"] == name and e.get(key) is not None and e["true"] > 0]
        if group:
            ax.scatter([e["true"] for e in group], [e[key] / e["true"] for e in group], marker=marker,
                       label=name, alpha=0.7)
    ax.axhspan(1 / 3, 3, color="0.9", zorder=0)
    ax.axhline(1, color="0.5", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("true error (against the Richardson reference)")
    what = {"two_level": "two-level estimate", "enriched": "enriched estimate (degree + 1, the default)"}[key]
    ax.set_ylabel(f"effectivity ({what.split(' (')[0]} / true)")
    ax.legend(fontsize=7)
    ax.set_title(f"{what}: the default and twice-coarser meshes")


def main() -> None:
    if "--report" in sys.argv:
        write_report(load())
        return
    if "--enriched" in sys.argv:  # the enriched estimate added to the stored scenes, one at a time
        for spec in scenes():
            print(add_enriched(spec), flush=True)
        return
    if "--bars-again" in sys.argv:  # the two-level estimate made again on the stored scenes
        for spec in scenes():
            print(bars_again(spec), flush=True)
        return
    processes = int(sys.argv[sys.argv.index("--processes") + 1]) if "--processes" in sys.argv else 1
    CASES_DIR.mkdir(exist_ok=True)
    resumable.run(missing(), run_and_store, processes, "scenes")
    for case in TOLERANCE_CASES:  # one at a time: their wall times are compared
        if not (CASES_DIR / f"tolerance_{case[0]}.json").exists():
            print(run_tolerance(case), flush=True)
    if not (CASES_DIR / "transition.json").exists():
        _, wall = resumable.store(CASES_DIR, "transition", transition_runs)
        print(f"transition: done in {wall:.0f} s", flush=True)
    if not (CASES_DIR / "demo_scenes.json").exists():
        _, wall = resumable.store(CASES_DIR, "demo_scenes", demo_scene_costs)
        print(f"demo scenes: done in {wall:.0f} s", flush=True)


if __name__ == "__main__":
    main()
