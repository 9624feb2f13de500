"""Error bars of the non-local model (issue 18 for issue 17's model): what they cost, their parts, and how
well the two-level estimate's effectivity holds on a mesh sequence of it.

    python benchmarks/nonlocal_error_bars.py            # solve what is missing -> benchmarks/nonlocal_error_bars/
    python benchmarks/nonlocal_error_bars.py --report   # benchmarks/nonlocal_error_bars.{md,png} from the stored

Cost: cases of benchmarks/nonlocal_cost.py (the same scenes and names), each solved from rest by
fem_couette.solve and given its error bars by studies.error_bars.attach, in one process, in turn; the ratio is
the estimate's wall time over the solve's (issue 18's target: at most 1.5). Resumable: one JSON per case.

Polish: the algebraic part (one more Newton correction) with and without the solve's last stage, Newton
steps kept where they lower ||F|| (solvers.pseudo_transient.polish): the three paper scenes as shipped and the
hard cases of paper/NONLOCAL.md at A = 0.1 and 1, each solved both ways in one process, in turn.

Effectivity on the paper scenes as shipped: each solved from rest with its error bars, then on its mesh with every
size halved and quartered (warm from the level before), the finest the reference (``solve_shipped_case``).

Effectivity on a mesh sequence: no new solve. The two-level estimate |q_h - q_2h| / (2^p - 1) (p = 1 for P1, what
studies.error_bars.assumed_order gives) of the stored P1 meshes of paper/NONLOCAL.md's objectivity group
(Jop's cell, d = 1 mm, 0.016 rad/s, uniform cells of h = 2, 1.4, 1, 0.7, 0.5 grains; benchmarks/nonlocal_study/),
against the finest P2 solve (h = 0.7) as the reference; a case is scored only where its true error exceeds 3
times the reference's own error bound |q_P2(0.7) - q_P2(1)|, as benchmarks/error_estimates.py does.
"""

from __future__ import annotations

import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import nonlocal_cost  # benchmarks/nonlocal_cost.py
import nonlocal_study as study  # benchmarks/nonlocal_study.py
import resumable  # benchmarks/resumable.py

HERE = Path(__file__).resolve().parent
CASES_DIR = HERE / "nonlocal_error_bars"
COST_TARGET = 1.5  # issue 18: the estimate at most 1.5x the solve
QUANTITIES = ("precession", "surface_centre", "surface_width", "torque")
COST_CASES = ("jop_nonlocal_h2_disc_angular_velocity0.16_fill_height0.045",
              "jop_nonlocal_h1_disc_angular_velocity0.16_fill_height0.027",
              "jop_nonlocal_h1_disc_angular_velocity0.16_fill_height0.045",
              "jop_nonlocal_h1_disc_angular_velocity0.16_fill_height0.063",
              "fenistein_nonlocal_h1_fill_height0.02")
OBJECTIVITY = "jop_nonlocal_u{h}{degree}_disc_angular_velocity0.016_fill_height0.045_grain_diameter0.001"
PAIRS = (("1", "2"), ("0.7", "1.4"), ("0.5", "1"))  # (h, 2h), P1


def polish_cases() -> list[dict]:
    """The paper scenes as shipped (nonlocal_cost.paper_cases) and the hard cases at A = 0.1 and 1."""
    hard = [c for c in study.cases() if c["group"] == "hard" and "nonlocal_amplitude" in c["name"]]
    return [{**c, "name": f"polish_{c['name']}", "kind": "polish"} for c in nonlocal_cost.paper_cases() + hard]


def shipped_cases() -> list[dict]:
    """The paper scenes as shipped (nonlocal_cost.paper_cases), for the effectivity on their own meshes."""
    return [{**c, "name": f"shipped_{c['name']}", "kind": "shipped"} for c in nonlocal_cost.paper_cases()]


def cases() -> list[dict]:
    return [c for c in nonlocal_cost.cases() if c["name"] in COST_CASES] + polish_cases() + shipped_cases()


REFERENCE_LEVELS = (1, 2)  # a shipped case's reference meshes: every size / 2, / 4


def solve_shipped_case(spec: dict) -> dict:
    """A paper scene as shipped, solved from rest with its error bars; then on its mesh refined twice
    (REFERENCE_LEVELS), each solve warm from the one before (a coarser mesh's flow, solvers.fluidity.warm_start;
    from rest where that fails): the reference of its effectivity."""
    import fem_couette
    from fem_couette.model.scene import scale_mesh_sizes
    from fem_couette.studies import error_bars

    scene = nonlocal_cost.scene(spec)
    t0 = time.perf_counter()
    sol = error_bars.attach(fem_couette.solve(scene))
    row = {**spec, "dofs": sol.dofs, "wall_s": time.perf_counter() - t0, "method": error_bars.METHOD,
           "bars": {name: getattr(sol.error_bars, name).row() for name in QUANTITIES}, "levels": []}
    previous = sol
    for level in REFERENCE_LEVELS:
        t0 = time.perf_counter()
        fine = fem_couette.solve(scale_mesh_sizes(scene, 2.0**-level), initial=previous)
        row["levels"].append({"level": level, "dofs": fine.dofs, "wall_s": time.perf_counter() - t0,
                              "newton_iterations": fine.continuation.iterations,
                              **{name: getattr(fine.quantities, name) for name in QUANTITIES}})
        previous = fine
    return row


def _polish_scene(spec: dict):
    from fem_couette.model.scene import replace

    return replace(nonlocal_cost.scene(spec), **{"solver.error_bars": True})


def solve_polish_case(spec: dict) -> dict:
    """The case solved with the polish off (fluidity.polish a no-op) and on, in turn: Newton iterations, the
    polish's steps, wall time, the quantities and their algebraic parts."""
    import fem_couette
    from fem_couette.solvers import fluidity

    scene, row = _polish_scene(spec), dict(spec)
    polish = fluidity.polish
    for label in ("off", "on"):
        if label == "off":
            fluidity.polish = lambda *args, **kwargs: None
        t0 = time.perf_counter()
        try:
            sol = fem_couette.solve(scene)
        finally:
            fluidity.polish = polish
        last = sol.continuation.stages[-1]
        row[label] = {"wall_s": time.perf_counter() - t0, "newton_iterations": sol.continuation.iterations,
                      "polish_steps": last.iterations if label == "on" else 0,
                      "polish_kept": len(last.residuals) - 1 if label == "on" else 0,
                      "polish_reason": last.reason if label == "on" else None,
                      "values": {name: getattr(sol.quantities, name) for name in QUANTITIES},
                      "algebraic": {name: sol.qoi["_algebraic"][name] for name in QUANTITIES}}
    return row


def solve_case(spec: dict) -> dict:
    import fem_couette
    from fem_couette.studies import error_bars

    if spec.get("kind") == "polish":
        return solve_polish_case(spec)
    if spec.get("kind") == "shipped":
        return solve_shipped_case(spec)
    scene = study._load(spec["scene"], spec["changes"])
    t0 = time.perf_counter()
    sol = fem_couette.solve(scene)
    # the parts the solve computes for the error bars (the correction, the tangents) are the estimate's time
    solve_s = time.perf_counter() - t0 - sol.qoi["_error_bars_s"]
    error_bars.attach(sol)
    return {**spec, "dofs": sol.dofs, "solve_s": solve_s, "error_bars_s": sol.error_bars.wall_s,
            "coarse_dofs": sol.error_bars.coarse_dofs, "note": sol.error_bars.note, "method": error_bars.METHOD,
            "bars": {name: getattr(sol.error_bars, name).row() for name in QUANTITIES}}


def run_and_store(spec: dict) -> str:
    row, wall = resumable.store(CASES_DIR, spec["name"], lambda: solve_case(spec))
    if spec.get("kind") == "polish":
        return f"{spec['name']}: polish kept {row['on']['polish_kept']} of {row['on']['polish_steps']} ({wall:.0f} s)"
    if spec.get("kind") == "shipped":
        dofs = ", ".join(str(level["dofs"]) for level in row["levels"])
        return f"{spec['name']}: reference levels of {dofs} dofs ({wall:.0f} s)"
    return f"{spec['name']}: estimate / solve {row['error_bars_s'] / row['solve_s']:.2f} ({wall:.0f} s)"


def _objectivity_row(h: str, degree: int) -> dict:
    path = HERE / "nonlocal_study" / (OBJECTIVITY.format(h=h, degree="" if degree == 1 else f"_P{degree}") + ".json")
    return json.loads(path.read_text())


def effectivities() -> list[dict]:
    """The scored (h, quantity) cases of the P1 sequence: estimate, true error, effectivity."""
    reference, neighbour = _objectivity_row("0.7", 2), _objectivity_row("1", 2)
    out = []
    for h, coarse_h in PAIRS:
        fine, coarse = _objectivity_row(h, 1), _objectivity_row(coarse_h, 1)
        for name in QUANTITIES:
            bound = abs(reference[name] - neighbour[name])
            true = abs(fine[name] - reference[name])
            estimate = abs(fine[name] - coarse[name]) / (2.0**1 - 1)
            out.append({"h": float(h), "quantity": name, "estimate": estimate, "true": true, "reference_bound": bound,
                        "scored": true > 3 * bound, "effectivity": estimate / true if true > 0 else math.nan})
    return out


def shipped_effectivities(rows: list[dict]) -> list[dict]:
    """Per shipped case and quantity: the estimate on the shipped mesh, its true error against the finest
    reference level, the reference's own bound (its distance from the level before), scored where the true error
    exceeds 3 times that bound (as ``effectivities``)."""
    out = []
    for row in rows:
        finest, before = row["levels"][-1], row["levels"][-2]
        for name in QUANTITIES:
            bar = row["bars"][name]
            if bar["value"] is None or bar["error"] is None or finest[name] is None or before[name] is None:
                continue
            true, bound = abs(bar["value"] - finest[name]), abs(finest[name] - before[name])
            out.append({"scene": row["name"].removeprefix("shipped_"), "quantity": name, "value": bar["value"],
                        "estimate": bar["error"], "discretisation": bar["discretisation"],
                        "levels": [level[name] for level in row["levels"]], "true": true, "reference_bound": bound,
                        "scored": true > 3 * bound, "effectivity": bar["error"] / true if true > 0 else math.nan})
    return out


def shipped_report(rows: list[dict]) -> list[str]:
    """The section on the effectivity on the paper scenes' own meshes."""
    if not rows:
        return []
    scored = shipped_effectivities(rows)
    sizes = "; ".join(f"{r['name'].removeprefix('shipped_')} {r['dofs']} -> "
                      + " -> ".join(str(level["dofs"]) for level in r["levels"]) for r in rows)
    lines = ["", "## Effectivity on the paper scenes as shipped", "",
             "Each paper scene (P2, its graded mesh, the non-local model) solved from rest with its error bars (the "
             "bar: its whole error, discretisation, regularisation and algebraic parts together), then on its mesh "
             f"with every size / 2 and / 4, each solve warm from the one before (dofs: {sizes}). True error: "
             "against the finest; reference bound: the finest's distance from the one before; scored where the "
             "true error exceeds 3 times the bound.", "",
             "| scene | quantity | value | estimate | sizes / 2 | sizes / 4 | true error | reference bound | scored | "
             "effectivity |", "|---|---|---|---|---|---|---|---|---|---|"]
    for case in scored:
        lines.append(f"| {case['scene']} | {case['quantity']} | {case['value']:.5g} | {case['estimate']:.1e} | "
                     + " | ".join(f"{v:.5g}" for v in case["levels"])
                     + f" | {case['true']:.1e} | {case['reference_bound']:.1e} | {'yes' if case['scored'] else 'no'}"
                     f" | {case['effectivity']:.2f} |")
    kept = [c for c in scored if c["scored"]]
    outside = [f"{c['scene']} {c['quantity']} ({c['effectivity']:.2f})" for c in kept
               if not 1 / 3 <= c["effectivity"] <= 3]
    lines += ["", f"In [1/3, 3]: {len(kept) - len(outside)} of {len(kept)} scored cases"
                  + (f"; outside: {', '.join(outside)}." if outside else ".")]
    return lines


def polish_report(rows: list[dict]) -> list[str]:
    """The section on the polish: per case, its steps and time both ways and the algebraic parts."""
    lines = ["", "## The algebraic part, with and without the polish", "",
             "Each case solved from rest with error bars (solver.error_bars), the polish off, then on (the default), "
             "in one process. The polish: the solve's last stage, at most "
             "solvers.pseudo_transient.POLISH_STEPS Newton steps, each kept only where it (or one of its halvings) lowers ||F||. "
             "Algebraic: |q(u - J^-1 F(u)) - q(u)|, one more Newton correction (R_s for the centre and width, "
             "relative for the torque and the precession's |value|).", "",
             "| case | Newton iterations off / on | polish steps (kept) | wall s off / on | quantity | value off | "
             "value on | algebraic off | algebraic on |", "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        off, on = row["off"], row["on"]
        first = True
        for name in QUANTITIES:
            if off["values"][name] is None:
                continue
            scale = abs(off["values"][name]) if name in ("torque", "precession") else 1.0
            head = (f"| {row['name'].removeprefix('polish_')} | {off['newton_iterations']} / {on['newton_iterations']} | "
                    f"{on['polish_steps']} ({on['polish_kept']}) | {off['wall_s']:.2f} / {on['wall_s']:.2f} |"
                    if first else "| | | | |")
            first = False
            lines.append(f"{head} {name} | {off['values'][name]:.9g} | {on['values'][name]:.9g} | "
                         f"{off['algebraic'][name] / scale:.1e} | {on['algebraic'][name] / scale:.1e} |")
    return lines


def report() -> None:
    every = resumable.load(cases(), CASES_DIR)
    rows = [r for r in every if r.get("kind") not in ("polish", "shipped")]
    lines = ["# Error bars of the non-local model", "",
             f"Generated by `python benchmarks/nonlocal_error_bars.py --report` ({platform.machine()}, "
             f"{platform.python_version()}). The method: studies.error_bars (docs/studies.md#error-bars): two levels "
             "for the mesh, the tangents of the solve's Newton system in eps and in delta for the regularisation, one "
             "more Newton correction for the algebraic part.", "",
             "## Cost", "",
             f"Each case solved from rest (fem_couette.solve), then given its error bars (studies.error_bars.attach), "
             f"one process, in turn. Target (issue 18): the estimate at most {COST_TARGET:g} x the solve.", "",
             "| case | dofs | coarse dofs | solve s | estimate s | estimate / solve | note |", "|---|---|---|---|---|---|---|"]
    ratios = []
    for row in rows:
        ratio = row["error_bars_s"] / row["solve_s"]
        ratios.append(ratio)
        lines.append(f"| {row['name']} | {row['dofs']} | {row['coarse_dofs']} | {row['solve_s']:.3g} | "
                     f"{row['error_bars_s']:.3g} | {ratio:.2f} | {row['note'] or '-'} |")
    if ratios:
        lines += ["", f"Median estimate / solve {statistics.median(ratios):.2f} (range {min(ratios):.2f} to "
                      f"{max(ratios):.2f}) over {len(ratios)} cases."]
    lines += ["", "## The parts of each bar", "",
              "| case | quantity | value | error | discretisation | regularisation | algebraic |",
              "|---|---|---|---|---|---|---|"]
    for row in rows:
        for name in QUANTITIES:
            bar = row["bars"][name]
            if bar["error"] is None:
                continue
            lines.append(f"| {row['name']} | {name} | {bar['value']:.6g} | " + " | ".join(
                f"{bar[k]:.1e}" for k in ("error", "discretisation", "regularisation", "algebraic")) + " |")
    scored = effectivities()
    lines += ["", "## Effectivity on a mesh sequence (stored solves, no new one)", "",
              "Jop's cell, d = 1 mm, 0.016 rad/s, P1 on uniform cells of h grains (paper/NONLOCAL.md, section 2); "
              "estimate |q_h - q_2h| / (2^1 - 1); the true error against P2 on h = 0.7; scored where it exceeds 3 "
              "times the reference's bound |q_P2(0.7) - q_P2(1)|.", "",
              "| h | quantity | estimate | true error | reference bound | scored | effectivity |",
              "|---|---|---|---|---|---|---|"]
    for case in scored:
        lines.append(f"| {case['h']:g} | {case['quantity']} | {case['estimate']:.2e} | {case['true']:.2e} | "
                     f"{case['reference_bound']:.1e} | {'yes' if case['scored'] else 'no'} | "
                     f"{case['effectivity']:.2f} |")
    kept = [c for c in scored if c["scored"]]
    within = [c for c in kept if 1 / 3 <= c["effectivity"] <= 3]
    lines += ["", f"In [1/3, 3]: {len(within)} of {len(kept)} scored cases "
                  f"({', '.join(sorted({c['quantity'] for c in kept if c not in within})) or 'none'} outside). "
                  "One cell, one rate and one rheology's P1 sequence: an indication, not issue 18's 40-scene "
                  "measurement (benchmarks/error_estimates.md, local law)."]
    lines += shipped_report([r for r in every if r.get("kind") == "shipped"])
    lines += polish_report([r for r in every if r.get("kind") == "polish"])
    (HERE / "nonlocal_error_bars.md").write_text("\n".join(lines) + "\n")

    def draw(ax):
        for name, marker in zip(QUANTITIES, "osd^"):
            points = [c for c in kept if c["quantity"] == name]
            ax.plot([c["h"] for c in points], [c["effectivity"] for c in points], marker, label=name)
        ax.axhspan(1 / 3, 3, color="0.9", label="[1/3, 3]")
        ax.set_xlabel("h / d (P1)")
        ax.set_ylabel("effectivity (estimate / true error)")
        ax.set_yscale("log")
        ax.legend(fontsize=7)

    resumable.savefig(HERE / "nonlocal_error_bars.png", draw)
    print(f"wrote {HERE / 'nonlocal_error_bars.md'}")


if __name__ == "__main__":
    resumable.main(cases, CASES_DIR, run_and_store, report, sys.argv)
