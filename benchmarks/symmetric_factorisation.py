"""L D L^T against LU for the local law's Newton systems, whose Jacobian is symmetric (solvers.steady.build).

    python benchmarks/symmetric_factorisation.py            # writes benchmarks/symmetric_factorisation.{json,md,png}
    python benchmarks/symmetric_factorisation.py --report   # the report again from symmetric_factorisation.json

The stress tau = eta(|r grad Omega|, P) r grad Omega is the gradient of a potential of r grad Omega, so the
exact Jacobian is symmetric, and so is the primal-dual one (its yield term symmetrised); a symmetric
factorisation does about half the work of LU on half the factors. Two parts, one process:

1. The matrices: the last Jacobian of a solve, captured from its own Newton object (benchmarks/lu_ordering's
   capture) - P2 on paper_open's mesh at levels -2, -1, -0.5, 0, 1, 2 (level 0 as shipped, each level halving
   the cells' sizes), P3 at levels -1, -0.5, 0, 1 (the enriched error bars' system), paper_closed with its
   centripetal pressure, the annular shear cell; and, for its asymmetry only, paper_closed's non-local
   (Omega, g) system, which stays LU. Each: ||J - J^T|| / ||J|| (newton.relative_asymmetry), and every
   factorisation in turn (REPEATS rounds, alternated): LU and L D L^T by PETSc's own (serial) and by MUMPS (its
   automatic ordering and AMF; and AMF without MUMPS's scaling, ICNTL(8) = 0, as the enriched error bars'
   solve): the first factorisation (the analysis with it), the numeric refactorisations' median, and the
   solution's relative difference from MUMPS LU's.
2. Whole solves: the paper scenes as shipped (local law, enriched error bars) and paper_closed under the
   non-local model (its local start is a local solve), each as shipped (L D L^T) and with LU
   (solver.petsc_options pc_type = lu), alternated, REPEATS each after one untimed solve: wall times of the
   solve and of its error bars, PETSc's factorisation events, Newton iterations, and how far the quantities
   move.
"""

from __future__ import annotations

import platform
import sys
from pathlib import Path

import resumable  # benchmarks/resumable.py
from lu_ordering import (  # benchmarks/lu_ordering.py
    FACTORISATIONS,
    REPEATS,
    _Captured,
    _median,
    _paper,
    _timed_solve,
    _total,
    time_factorisations,
    whole_solve_rows,
)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
QUANTITIES = ("precession", "surface_centre", "surface_width", "torque")
REFERENCE = "LU, MUMPS"
UNSCALED = "L D L^T, MUMPS AMF unscaled"  # the enriched error bars' solve (newton.UNSCALED)
VARIANTS = {
    "LU, PETSc (nd)": {"pc_type": "lu", "pc_factor_mat_solver_type": "petsc", "pc_factor_mat_ordering_type": "nd"},
    "L D L^T, PETSc (nd)": {"pc_type": "cholesky", "pc_factor_mat_solver_type": "petsc",
                            "pc_factor_mat_ordering_type": "nd"},
    REFERENCE: {"pc_type": "lu", "pc_factor_mat_solver_type": "mumps"},
    "L D L^T, MUMPS": {"pc_type": "cholesky", "pc_factor_mat_solver_type": "mumps"},
    "LU, MUMPS AMF": {"pc_type": "lu", "pc_factor_mat_solver_type": "mumps", "mat_mumps_icntl_7": 2},
    "L D L^T, MUMPS AMF": {"pc_type": "cholesky", "pc_factor_mat_solver_type": "mumps", "mat_mumps_icntl_7": 2},
    UNSCALED: {"pc_type": "cholesky", "pc_factor_mat_solver_type": "mumps", "mat_mumps_icntl_7": 2,
               "mat_mumps_icntl_8": 0},
}


def matrices():
    """(name, an assembled Jacobian, whether it is factorised) of each part-1 system, in turn (each lives while
    its capture does: use it before asking for the next)."""
    import fem_couette
    from fem_couette.model.scene import replace, scale_mesh_sizes
    from fem_couette.studies import error_bars

    local = _paper("paper_open", {"solver.error_bars": False})
    for level in (-2, -1, -0.5, 0, 1, 2):
        with _Captured() as c:
            fem_couette.solve(scale_mesh_sizes(local, 2.0**-level))
            yield f"P2, paper_open level {level:g}", c.largest(), True
    for level in (-1, -0.5, 0, 1):
        sol = fem_couette.solve(scale_mesh_sizes(replace(local, **{"solver.error_bars": True}), 2.0**-level))
        with _Captured() as c:
            error_bars.enriched_errors(sol)
            yield f"P3 (enriched), paper_open level {level:g}", c.largest(), True
    with _Captured() as c:
        fem_couette.solve(_paper("paper_closed", {"solver.error_bars": False}))
        yield "P2, paper_closed, centripetal pressure", c.largest(), True
    with _Captured() as c:
        fem_couette.solve(fem_couette.load_scene(ROOT / "demos/scenes/annular_shear.toml"))
        yield "P2, annular shear cell", c.largest(), True
    with _Captured() as c:
        fem_couette.solve(_paper("paper_closed", {"solver.error_bars": False, "material.rheology": "nonlocal"}))
        yield "non-local (Omega P2, g P1), paper_closed", c.largest(), False


def factorise(A) -> dict:
    """Every variant's first factorisation and numeric refactorisations of A, alternated (REPEATS rounds)."""
    variants = {k: v for k, v in VARIANTS.items() if A.comm.size == 1 or "PETSc" not in k}
    return {"variants": time_factorisations(A, variants, REFERENCE, "symmetric_factorisation")}


def whole_solves() -> dict:
    from fem_couette.model.scene import replace

    cases = {f"{name} (local, error bars)": _paper(name, {"solver.error_bars": True,
                                                           "solver.error_estimate": "enriched"})
             for name in ("paper_open", "paper_transition", "paper_closed")}
    cases["paper_closed (local)"] = _paper("paper_closed", {"solver.error_bars": False})
    cases["paper_closed (non-local)"] = _paper("paper_closed", {"solver.error_bars": False,
                                                                 "material.rheology": "nonlocal"})
    rules = {"L D L^T (shipped)": {}, "LU": {"pc_type": "lu"}}
    scenes = {rule: {name: replace(scene, **{"solver.petsc_options": {**scene.solver.petsc_options, **options}})
                     for name, scene in cases.items()} for rule, options in rules.items()}
    for rule in rules:  # once untimed each: the process's first solves load the kernels
        for scene in scenes[rule].values():
            _timed_solve(scene)
    runs = {rule: {name: [] for name in cases} for rule in rules}
    for _ in range(REPEATS):
        for rule in rules:
            for name, scene in scenes[rule].items():
                runs[rule][name].append(_timed_solve(scene))
    return runs


def run() -> dict:
    from fem_couette._backend import PETSc
    from fem_couette.solvers import newton

    PETSc.Log.begin()
    systems = {}
    for name, A, factorised in matrices():
        info = A.getInfo()
        systems[name] = {"unknowns": A.getSize()[0], "nonzeros": int(info["nz_used"]),
                         "asymmetry": newton.relative_asymmetry(A), **(factorise(A) if factorised else {})}
    return {"machine": f"{platform.machine()}, Python {platform.python_version()}", "repeats": REPEATS,
            "matrices": systems, "solves": whole_solves()}


def _factorisations(run: dict) -> float:
    """A solve's analyses and numeric factorisations, s (stored apart by lu_ordering._timed_solve)."""
    return run["analysis_s"] + run["factorisation_s"]


def numeric_ratio(m: dict, package: str) -> float:
    """L D L^T's numeric refactorisation over LU's, one package (its automatic ordering)."""
    v = m["variants"]
    suffix = "PETSc (nd)" if package == "PETSc" else "MUMPS"
    return _median(v[f"L D L^T, {suffix}"]["numeric_s"]) / _median(v[f"LU, {suffix}"]["numeric_s"])


def report(data: dict) -> None:
    from fem_couette.solvers import newton

    labels = list(VARIANTS)
    lines = ["# L D L^T against LU for the local law's Jacobians (generated by benchmarks/symmetric_factorisation.py)",
             "", f"Machine: {data['machine']}. One process. Times in ms: each factorisation's first (the analysis with "
             f"it) / the median of its numeric refactorisations ({data['repeats']} rounds, the variants alternated; "
             f"{data['repeats']} refactorisations a round) / first + {FACTORISATIONS - 1} refactorisations (a Newton "
             "object's typical count); then the solution's relative difference from MUMPS LU's (round-off). "
             "Asymmetry: ||J - J^T||_F / ||J||_F of the captured Jacobian.", "",
             "## 1. The factorisations on fem-couette's Jacobians", "",
             "| system | unknowns | nonzeros | asymmetry | " + " | ".join(labels) + " |",
             "|---|---|---|---|" + "---|" * len(labels)]
    for name, m in data["matrices"].items():
        if "variants" not in m:
            lines.append(f"| {name} | {m['unknowns']} | {m['nonzeros']} | {m['asymmetry']:.1e} | "
                         + " | ".join("not symmetric: LU" for _ in labels) + " |")
            continue
        totals = {label: _total(v) for label, v in m["variants"].items()}
        best = min(totals, key=totals.get)
        cells = []
        for label in labels:
            v = m["variants"].get(label)
            cells.append("serial only" if v is None else
                         f"{1e3 * min(v['first_s']):.1f} / {1e3 * _median(v['numeric_s']):.2f} / "
                         f"{1e3 * totals[label]:.0f}{' (least)' if label == best else ''}; {v['difference']:.0e}")
        lines.append(f"| {name} | {m['unknowns']} | {m['nonzeros']} | {m['asymmetry']:.1e} | " + " | ".join(cells)
                     + " |")
    factorised = [m for m in data["matrices"].values() if "variants" in m]
    mumps = [numeric_ratio(m, "MUMPS") for m in factorised]
    petsc = [numeric_ratio(m, "PETSc") for m in factorised if "L D L^T, PETSc (nd)" in m["variants"]]
    lines += ["", f"L D L^T's numeric refactorisation over LU's: MUMPS {min(mumps):.2f}-{max(mumps):.2f} (median "
              f"{_median(mumps):.2f}), PETSc's own {min(petsc):.2f}-{max(petsc):.2f} (median {_median(petsc):.2f}). "
              f"fem-couette's rule (newton.factorisation_options): L D L^T for the local law, PETSc's own below "
              f"newton.SMALL_SYMMETRIC_SYSTEM = {newton.SMALL_SYMMETRIC_SYSTEM} unknowns in serial, else MUMPS "
              "(AMF for the enriched error bars' solve, benchmarks/lu_ordering.md); LU for the non-local system, "
              f"PETSc's own below newton.SMALL_SYSTEM = {newton.SMALL_SYSTEM}.", ""]
    unscaled = {name: _median(m["variants"][UNSCALED]["numeric_s"])
                / _median(m["variants"]["L D L^T, MUMPS AMF"]["numeric_s"]) for name, m in data["matrices"].items()
                if "variants" in m}
    p3 = [r for name, r in unscaled.items() if name.startswith("P3")]
    lines += [f"MUMPS's L D L^T (AMF) without its scaling (newton.UNSCALED, the enriched error bars' solve) over "
              f"with it, numeric refactorisations: {min(p3):.2f}-{max(p3):.2f} on the P3 systems, "
              f"{min(unscaled.values()):.2f}-{max(unscaled.values()):.2f} on all.", ""]
    lines += ["## 2. Whole solves: L D L^T (shipped) against LU", "",
              f"Medians of {data['repeats']} solves each, alternated. Error bars: the enriched estimate's time (a "
              "degree p + 1 solve on the same mesh); cost = error bars / solve; factorisations: PETSc's events "
              "(analyses and numeric factorisations).", "",
              "| case | factorisation | Newton | solve s | error bars s | cost | factorisations s | "
              "largest relative difference of the quantities |", "|---|---|---|---|---|---|---|---|"]
    rules = list(data["solves"])
    for name, rule, rows, solve, bars, diff in whole_solve_rows(data["solves"]):
        cost = f"{bars / solve:.2f}" if bars > 0 else "-"
        lines.append(f"| {name} | {rule} | {rows[0]['newton_iterations']} | {solve:.2f} | {bars:.2f} | {cost} | "
                     f"{_median(_factorisations(r) for r in rows):.2f} | {diff:.1e} |")
    lines += ["", "Speed-ups in the same run (LU's median over L D L^T's):", ""]
    for name in data["solves"][rules[0]]:
        shipped, lu = (data["solves"][rule][name] for rule in rules)
        parts = [f"solve {_median(r['solve_s'] for r in lu) / _median(r['solve_s'] for r in shipped):.2f}"]
        if _median(r["estimate_s"] for r in shipped) > 0:
            ratio = _median(r["estimate_s"] for r in lu) / _median(r["estimate_s"] for r in shipped)
            parts.append(f"error bars {ratio:.2f}")
        lines.append(f"- {name}: " + ", ".join(parts))
    (HERE / "symmetric_factorisation.md").write_text("\n".join(lines) + "\n")

    def draw(ax):
        names = [n for n in data["matrices"] if "variants" in data["matrices"][n]]
        sizes = [data["matrices"][n]["unknowns"] for n in names]
        order = sorted(range(len(names)), key=lambda k: sizes[k])
        for package in ("MUMPS", "PETSc"):
            points = [(sizes[k], numeric_ratio(data["matrices"][names[k]], package)) for k in order
                      if package == "MUMPS" or "L D L^T, PETSc (nd)" in data["matrices"][names[k]]["variants"]]
            ax.semilogx(*zip(*points), "o", label=f"{package}", ms=4)
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.axvline(newton.SMALL_SYMMETRIC_SYSTEM, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("unknowns")
        ax.set_ylabel("L D L^T numeric / LU numeric")
        ax.set_ylim(0, 1.2)
        ax.legend(fontsize=7)

    resumable.savefig(HERE / "symmetric_factorisation.png", draw, (6, 3.4))


if __name__ == "__main__":
    resumable.single(HERE / "symmetric_factorisation.json", run, report, sys.argv[1:])
