"""How sensitive the non-local path from rest is to its constants: the default path against variants, same cases.

    python benchmarks/nonlocal_path_variants.py            # solve the missing variants -> nonlocal_path_variants/
    python benchmarks/nonlocal_path_variants.py --report   # benchmarks/nonlocal_path_variants.{md,png} again

Each variant changes one constant of solvers.fluidity or solvers.pseudo_transient (VARIANTS: the name, the
module, the value) and solves the 14 cases of benchmarks/nonlocal_cost.py from rest (its 11 cases of Jop's and
Fenistein's cells on uniform P1 cells, then the three paper scenes as shipped: P2, graded), one process, one
variant after another, the constant restored after each (fluidity.NEWTON_TAU is also the start of the re-solves
after a centripetal pressure update, which the paper scenes have). Reported per variant: the pseudo-time steps and Newton
iterations (each one Jacobian and one factorisation: what a non-local solve costs, issue 17 item 6), how many
cases converged, fewer / more steps than the default case by case, and the largest change of a quantity from
the default path's flow (the same flow, to the solves' tolerances, or the variant is wrong). Why: the defaults
were each chosen by measurement on some of these cases; this records, on all of them at once, what every
alternative costs, so that a variant that was measured is not tried again for a case it happens to suit.
Resumable: one JSON per variant (benchmarks/resumable.py).
"""

from __future__ import annotations

import math
import platform
import statistics
import sys
import time
from pathlib import Path

import nonlocal_cost  # benchmarks/nonlocal_cost.py
import resumable  # benchmarks/resumable.py

HERE = Path(__file__).resolve().parent
FOLDER = HERE / "nonlocal_path_variants"
QUANTITIES = ("precession", "surface_centre", "surface_width", "torque")

# (name, module, constant, value); the first is the default path (no change)
VARIANTS = (
    ("default", None, None, None),
    ("first stage at eps = 3e-3 of the drive", "fluidity", "PSEUDO_TRANSIENT_START", 3e-3),
    ("first stage at eps = 3e-2 of the drive", "fluidity", "PSEUDO_TRANSIENT_START", 3e-2),
    ("first and eps stages' tau0 = 0.3", "fluidity", "PSEUDO_TRANSIENT_TAU", 0.3),
    ("first and eps stages' tau0 = 10", "fluidity", "PSEUDO_TRANSIENT_TAU", 10.0),
    ("tau grows at least 3x a full step", "pseudo_transient", "GROWTH", 3.0),
    ("eps stages of 1 decade", "fluidity", "PSEUDO_TRANSIENT_DECADES", 1.0),
    ("no tangent predictor", "fluidity", "PREDICTOR", False),
    ("delta stages of 0.25 decade", "fluidity", "SMOOTHING_DECADES", 0.25),
    ("delta stages of 1 decade", "fluidity", "SMOOTHING_DECADES", 1.0),
    ("delta stages start at tau = 1e4", "fluidity", "NEWTON_TAU", 1e4),
    ("delta stages' budget 20 steps", "fluidity", "SMOOTHING_BUDGET", 20),
    ("divergence at 2x the least ||F||", "pseudo_transient", "DIVERGENCE", 2.0),
    ("divergence at 5x the least ||F||", "pseudo_transient", "DIVERGENCE", 5.0),
    ("first and eps stages' smoothing 30 b I_drive", "fluidity", "SMOOTHING_START", 30.0),
    ("first and eps stages' smoothing 300 b I_drive", "fluidity", "SMOOTHING_START", 300.0),
)


def slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name).strip("_")


def specs() -> list[dict]:
    return [{"name": slug(name), "label": name, "module": module, "constant": constant, "value": value}
            for name, module, constant, value in VARIANTS]


def cases() -> list[dict]:
    return nonlocal_cost.cases() + nonlocal_cost.paper_cases()


def _solve(case: dict) -> dict:
    import fem_couette
    from fem_couette.errors import ConvergenceError

    t0 = time.perf_counter()
    try:
        sol = fem_couette.solve(nonlocal_cost.scene(case))
    except ConvergenceError as err:
        return {"case": case["name"], "converged": False, "wall_s": time.perf_counter() - t0,
                "diagnosis": str(err).splitlines()[0][:200]}
    q = sol.quantities
    return {"case": case["name"], "converged": True, "wall_s": time.perf_counter() - t0,
            "steps": sol.continuation.iterations, "stages": [s.iterations for s in sol.continuation.stages],
            **{name: getattr(q, name) for name in QUANTITIES}}


def solve_variant(spec: dict) -> dict:
    """Every case solved with the variant's constant in place (restored afterwards)."""
    from fem_couette.solvers import fluidity, pseudo_transient

    module = {"fluidity": fluidity, "pseudo_transient": pseudo_transient}.get(spec["module"])
    saved = getattr(module, spec["constant"]) if module else None
    if module:
        setattr(module, spec["constant"], type(saved)(spec["value"]))
    try:
        rows = [_solve(case) for case in cases()]
    finally:
        if module:
            setattr(module, spec["constant"], saved)
    return {**spec, "rows": rows, "python": platform.python_version(), "machine": platform.machine()}


def run_and_store(spec: dict) -> str:
    data, wall = resumable.store(FOLDER, spec["name"], lambda: solve_variant(spec))
    steps = sum(r.get("steps", 0) for r in data["rows"])
    return f"{spec['label']}: {steps} steps ({wall:.0f} s)"


def _short(case: str) -> str:
    """A case's name without the study's prefix and the drive's key names."""
    for long, short in (("jop_nonlocal_", "jop "), ("fenistein_nonlocal_", "fenistein "), ("_shipped", ""),
                        ("disc_angular_velocity", "w"), ("fill_height", "H"), ("nonlocal_amplitude", "A")):
        case = case.replace(long, short)
    return case


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.1e}"


def summary(variant: dict, default: dict) -> dict:
    """Totals of a variant and its comparison with the default path, case by case."""
    base = {r["case"]: r for r in default["rows"]}
    rows = variant["rows"]
    converged = [r for r in rows if r["converged"]]
    paper = [r for r in converged if r["case"].endswith("_shipped")]
    both = [(r, base[r["case"]]) for r in converged if base.get(r["case"], {}).get("converged")]
    ratios = [r["steps"] / b["steps"] for r, b in both]
    change, where = 0.0, "-"
    for r, b in both:
        for name in QUANTITIES:
            if r[name] is not None and b[name] is not None:
                moved = abs(r[name] - b[name]) / max(abs(b[name]), 1e-3)
                if moved > change:
                    change, where = moved, f"{_short(r['case'])}: {name}"
    return {"label": variant["label"], "converged": len(converged), "cases": len(rows),
            "steps": sum(r["steps"] for r in converged), "paper": [r["steps"] for r in paper],
            "fewer": sum(x < 1 for x in ratios), "more": sum(x > 1 for x in ratios),
            "median_ratio": statistics.median(ratios) if ratios else math.nan, "change": change, "where": where,
            "wall_s": sum(r["wall_s"] for r in converged), "ratios": ratios}


def report() -> None:
    stored = resumable.load(specs(), FOLDER)
    if not stored or stored[0]["name"] != "default":
        print("no default path stored: nothing to report")
        return
    default = stored[0]
    rows = [summary(v, default) for v in stored]
    lines = ["# The non-local path from rest: its constants against variants", "",
             f"Generated by `python benchmarks/nonlocal_path_variants.py --report` from "
             f"benchmarks/nonlocal_path_variants/ ({len(stored)} variants; {default['machine']}, "
             f"{default['python']}); its docstring says how. Steps: pseudo-time steps and Newton iterations of "
             "the non-local solves (each a Jacobian and a factorisation), over the cases that converged. Change: "
             "the largest difference of omega_p, R_c, W or the torque from the default path's flow, relative "
             "(absolute below 1e-3), and where it is largest. Wall s: the converged solves' total, on a shared machine "
             "(steps are the firmer measure).", "",
             "| variant | converged | steps | paper scenes (open, transition, closed) | fewer / more than default "
             "| median steps / default | change | where | wall s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in rows:
        label = s["label"].replace("|", "\\|")  # ||F|| in a table cell
        lines.append(f"| {label} | {s['converged']} of {s['cases']} | {s['steps']} | "
                     f"{' / '.join(str(n) for n in s['paper']) or '-'} | {s['fewer']} / {s['more']} | "
                     f"{s['median_ratio']:.2f} | {_fmt(s['change'])} | {s['where']} | {s['wall_s']:.0f} |")
    best = min(rows, key=lambda s: (s["cases"] - s["converged"], s["steps"]))
    lines += ["", f"- Fewest steps with every case converged: {best['label']} ({best['steps']}).",
              "- Where a variant fails a case, its steps exclude that case: compare it by its converged count first.",
              "", "![steps of each case over the default path's](nonlocal_path_variants.png)", ""]
    (HERE / "nonlocal_path_variants.md").write_text("\n".join(lines))

    def draw(ax):
        for k, s in enumerate(rows[1:], start=1):
            ax.scatter([k] * len(s["ratios"]), s["ratios"], s=12)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_yscale("log")
        from matplotlib.ticker import NullFormatter, ScalarFormatter

        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_yticks([0.5, 0.75, 1.0, 1.5, 2.0])
        ax.set_xticks(range(1, len(rows)), [s["label"] for s in rows[1:]], rotation=60, ha="right", fontsize=7)
        ax.set_ylabel("steps / default path's, per case")

    resumable.savefig(HERE / "nonlocal_path_variants.png", draw, size=(7, 5))
    print("\n".join(lines))


if __name__ == "__main__":
    resumable.main(specs, FOLDER, run_and_store, report, sys.argv)
