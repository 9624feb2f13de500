"""The sparse LU's fill-reducing ordering: MUMPS's analysis and factorisations of fem-couette's own Jacobians.

    python benchmarks/lu_ordering.py            # writes benchmarks/lu_ordering.{json,md,png}
    python benchmarks/lu_ordering.py --report   # the report again from lu_ordering.json

Every Newton object analyses its matrix's pattern once (the ordering, ICNTL(7)) and then pays one numeric
factorisation per step, which the ordering also sets through the factors' fill. Two parts, one process:

1. The matrices: the last Jacobian of a solve, captured from the solve's own Newton object (the largest one
   the solve made) - P2 on paper_open's mesh scaled to levels -2 to 2 (level 0 as shipped, each level halving
   the cells' sizes), P3 on levels -1 to 1 (the enriched error bars' system), and the non-local (Omega P2,
   g P1) system of paper_open and paper_closed as shipped. Each is factorised by every ordering, in turn
   (REPEATS rounds, the orderings alternated): the first factorisation (the analysis with it) and the numeric
   refactorisations' median; the solution's relative difference from the automatic ordering's.
2. Whole solves: the paper scenes as shipped (local law, error bars on: the enriched estimate) and paper_closed
   under the non-local model, each with fem-couette's rule (newton.factorisation_options: AMF for the enriched solve) and
   with MUMPS's automatic ordering everywhere (LARGE_SYSTEM = 0), alternated, REPEATS each after one untimed solve: wall times of the
   solve and of its error bars, PETSc's event times of the analyses and factorisations, and how far the
   quantities move.
3. The non-local path's steps from rest on the three paper scenes as shipped with each MUMPS ordering
   (solver.petsc_options): the orderings change only the round-off of every linear solve, so the spread of the
   steps is how much of a step count, and of the cost ratio of issue 17 item 6, is round-off.
"""

from __future__ import annotations

import platform
import statistics
import sys
import time
from pathlib import Path

import resumable  # benchmarks/resumable.py

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
REPEATS = 3
ORDERINGS = {"automatic (7)": 7, "AMD (0)": 0, "AMF (2)": 2, "QAMD (6)": 6, "METIS (5)": 5, "SCOTCH (3)": 3,
             "PORD (4)": 4}
PETSC_ND = "PETSc LU, nested dissection"
FACTORISATIONS = 20  # a solve's typical count of factorisations per Newton object, for the totals
QUANTITIES = ("precession", "surface_centre", "surface_width", "torque")


def _paper(name: str, changes: dict | None = None):
    import fem_couette

    return fem_couette.load_scene(ROOT / f"demos/scenes/{name}.toml",
                                  {"solver.tolerances": {}, **(changes or {})})


class _Captured:
    """The Newton objects made inside the block (their matrices outlive the solve)."""

    def __enter__(self):
        from fem_couette.solvers import newton

        self.made, self._reset = [], newton.Newton.reset
        made, reset = self.made, self._reset

        def recording(obj):
            made.append(obj)
            reset(obj)

        newton.Newton.reset = recording
        return self

    def __exit__(self, *exc):
        from fem_couette.solvers import newton

        newton.Newton.reset = self._reset

    def largest(self):
        """The largest assembled Jacobian of the Newton objects made."""
        mats = [n.problem.A for n in self.made if n.problem.A.isAssembled()]
        return max(mats, key=lambda A: A.getSize()[0])


def matrices():
    """(name, an assembled Jacobian) of each part-1 system, in turn: each matrix lives while the Newton objects
    that _Captured holds do (the mesh's communicator with them), so use it before asking for the next."""
    import fem_couette
    from fem_couette.model.scene import replace, scale_mesh_sizes
    from fem_couette.studies import error_bars

    local = _paper("paper_open", {"solver.error_bars": False})
    for level in (-2, -1, 0, 1, 2):
        with _Captured() as c:
            fem_couette.solve(scale_mesh_sizes(local, 2.0**-level))
            yield f"P2 local, paper_open level {level}", c.largest()
    for level in (-1, 0, 1):
        sol = fem_couette.solve(scale_mesh_sizes(replace(local, **{"solver.error_bars": True}), 2.0**-level))
        with _Captured() as c:
            error_bars.enriched_errors(sol)
            yield f"P3 local (enriched), paper_open level {level}", c.largest()
    for name in ("paper_open", "paper_closed"):
        with _Captured() as c:
            fem_couette.solve(_paper(name, {"solver.error_bars": False, "material.rheology": "nonlocal"}))
            yield f"non-local (Omega P2, g P1), {name}", c.largest()


def _solver(A, options: dict, prefix: str):
    from fem_couette._backend import PETSc

    database = PETSc.Options()
    for key, value in options.items():
        database.setValue(prefix + key, value)
    ksp = PETSc.KSP().create(A.comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(A)
    ksp.setFromOptions()  # the options stay in the database: MUMPS reads its own at setUp (prefixes are unique)
    return ksp


def time_factorisations(A, variants: dict, reference: str, prefix: str) -> dict:
    """Each variant's (label -> its KSP options) first factorisation of A and its numeric refactorisations,
    alternated (REPEATS rounds), and its solution's relative difference from the ``reference`` variant's."""
    b = A.createVecLeft()
    b.setRandom()
    rows = {label: {"first_s": [], "numeric_s": []} for label in variants}
    solutions = {}
    for round_ in range(REPEATS):
        for i, (label, options) in enumerate(variants.items()):
            ksp = _solver(A, {"ksp_type": "preonly", **options}, f"{prefix}_{round_}_{i}_")
            x = b.duplicate()
            t0 = time.perf_counter()
            ksp.setUp()
            ksp.solve(b, x)
            rows[label]["first_s"].append(time.perf_counter() - t0)
            for _ in range(REPEATS):
                A.assemble()  # a new state of the same values: setUp factorises again, numerically only
                ksp.setOperators(A)
                t0 = time.perf_counter()
                ksp.setUp()
                rows[label]["numeric_s"].append(time.perf_counter() - t0)
            solutions[label] = x
            ksp.destroy()
    for label, x in solutions.items():
        rows[label]["difference"] = (x - solutions[reference]).norm() / solutions[reference].norm()
    return rows


def factorise(A) -> dict:
    """Every ordering's first factorisation and numeric refactorisations of A, alternated (REPEATS rounds)."""
    variants = {label: {"pc_type": "lu", "pc_factor_mat_solver_type": "mumps", "mat_mumps_icntl_7": value}
                for label, value in ORDERINGS.items()}
    if A.comm.size == 1:
        variants[PETSC_ND] = {"pc_type": "lu", "pc_factor_mat_solver_type": "petsc",
                              "pc_factor_mat_ordering_type": "nd"}
    rows = time_factorisations(A, variants, "automatic (7)", "lu_ordering")
    info = A.getInfo()
    return {"unknowns": A.getSize()[0], "nonzeros": int(info["nz_used"]), "variants": rows}


def _timed_solve(scene) -> dict:
    import fem_couette
    from fem_couette._backend import PETSc
    from fem_couette.studies import error_bars

    def events():
        return {name: PETSc.Log.Event(name).getPerfInfo()["time"]
                for name in ("MatLUFactorSym", "MatLUFactorNum", "MatCholFctrSym", "MatCholFctrNum")}

    e0 = events()
    t0 = time.perf_counter()
    sol = fem_couette.solve(scene)
    wall = time.perf_counter() - t0
    estimate = sol.qoi.get("_error_bars_s", 0.0)
    if scene.solver.error_bars and scene.material.rheology == "local":
        t1 = time.perf_counter()
        error_bars.enriched_errors(sol)  # what the solve's error bars computed (fem_couette.solve left it out)
        estimate += time.perf_counter() - t1
    e1 = events()
    q = sol.quantities
    return {"solve_s": wall - sol.qoi.get("_error_bars_s", 0.0), "estimate_s": estimate,
            "analysis_s": sum(e1[k] - e0[k] for k in ("MatLUFactorSym", "MatCholFctrSym")),
            "factorisation_s": sum(e1[k] - e0[k] for k in ("MatLUFactorNum", "MatCholFctrNum")),
            "newton_iterations": sol.continuation.iterations, **{n: getattr(q, n) for n in QUANTITIES}}


def whole_solves() -> dict:
    from fem_couette.solvers import newton

    cases = {f"{name} (local, error bars)": _paper(name, {"solver.error_bars": True,
                                                           "solver.error_estimate": "enriched"})
             for name in ("paper_open", "paper_transition", "paper_closed")}
    cases["paper_closed (non-local)"] = _paper("paper_closed", {"solver.error_bars": False,
                                                                 "material.rheology": "nonlocal"})
    cases["paper_closed (local)"] = _paper("paper_closed", {"solver.error_bars": False})
    rules = {"fem-couette's rule": newton.LARGE_SYSTEM, "automatic everywhere": 0}
    runs = {rule: {name: [] for name in cases} for rule in rules}
    for large in rules.values():  # once untimed each: the process's first solves load the kernels
        newton.LARGE_SYSTEM = large
        for scene in cases.values():
            _timed_solve(scene)
    for _ in range(REPEATS):
        for rule, large in rules.items():
            newton.LARGE_SYSTEM = large
            for name, scene in cases.items():
                runs[rule][name].append(_timed_solve(scene))
    newton.LARGE_SYSTEM = rules["fem-couette's rule"]
    return runs


def path_steps() -> dict:
    """scene -> ordering label -> the non-local solve's steps from rest and its torque."""
    import fem_couette

    out = {}
    for name in ("paper_open", "paper_transition", "paper_closed"):
        out[name] = {}
        for label, value in ORDERINGS.items():
            sol = fem_couette.solve(_paper(name, {"solver.error_bars": False, "material.rheology": "nonlocal",
                                                  "solver.petsc_options": {"mat_mumps_icntl_7": value}}))
            out[name][label] = {"steps": sol.continuation.iterations, "torque": sol.quantities.torque,
                                "precession": sol.quantities.precession}
    return out


def run() -> dict:
    from fem_couette._backend import PETSc
    from fem_couette.solvers import newton

    PETSc.Log.begin()
    return {"machine": f"{platform.machine()}, Python {platform.python_version()}", "repeats": REPEATS,
            "local_factorisation": "L D L^T", "small_symmetric_system": newton.SMALL_SYMMETRIC_SYSTEM,
            "matrices": {name: factorise(A) for name, A in matrices()}, "solves": whole_solves(),
            "path_steps": path_steps()}


def _median(values) -> float:
    return statistics.median(values)


def _total(variant: dict) -> float:
    """A Newton object's FACTORISATIONS factorisations: the first (its analysis with it) and the others."""
    return min(variant["first_s"]) + (FACTORISATIONS - 1) * _median(variant["numeric_s"])


def whole_solve_rows(solves: dict):
    """(case, rule, its runs, median solve s, median error bars s, the quantities' largest relative difference
    from the last rule's first run) of stored whole solves (rule -> case -> runs), case by case."""
    rules = list(solves)
    for name in solves[rules[0]]:
        ref = solves[rules[-1]][name][0]
        for rule in rules:
            rows = solves[rule][name]
            diff = max(abs(rows[0][q] - ref[q]) / max(abs(ref[q]), 1e-300) for q in QUANTITIES
                       if ref[q] is not None)
            yield (name, rule, rows, _median(r["solve_s"] for r in rows), _median(r["estimate_s"] for r in rows),
                   diff)


def _factorisation_note(data: dict) -> str:
    """What the whole solves factorised the local law's systems with when the data were made: data made before
    the local law's L D L^T (commit c4ebbef) record neither."""
    if data.get("local_factorisation") == "L D L^T":
        return (f"The whole solves (section 2) factorise the local law's systems as L D L^T, PETSc's own below "
                f"{data['small_symmetric_system']} unknowns (benchmarks/symmetric_factorisation.md); section 1 is "
                "LU throughout.\n")
    return ("Measured at commit c4ebbef, when every system was factorised by LU (PETSc's own below 2000 "
            "unknowns); the local law's systems are now L D L^T (benchmarks/symmetric_factorisation.md), which "
            "changes the whole solves' times of section 2, not the orderings' comparison.\n")


def report(data: dict) -> None:
    from fem_couette.solvers import newton

    labels = list(next(iter(data["matrices"].values()))["variants"])
    lines = ["# Fill-reducing ordering of the sparse LU (generated by benchmarks/lu_ordering.py)", "",
             f"Machine: {data['machine']}. One process. Times in ms: each ordering's first factorisation (MUMPS's "
             "analysis, the ordering's own cost, with it) and the median of its numeric refactorisations "
             f"({data['repeats']} rounds, the orderings alternated; {data['repeats']} refactorisations a round), "
             f"and first + {FACTORISATIONS - 1} refactorisations: a Newton object's {FACTORISATIONS} "
             "factorisations. Difference: the solution's relative difference from the automatic ordering's "
             "(round-off).", "", _factorisation_note(data),
             "## 1. The orderings on fem-couette's Jacobians", "",
             "| system | unknowns | nonzeros | " + " | ".join(labels) + " |",
             "|---|---|---|" + "---|" * len(labels)]
    for name, m in data["matrices"].items():
        cells = []
        totals = {}
        for label in labels:
            v = m["variants"][label]
            totals[label] = _total(v)
            cells.append((min(v["first_s"]), _median(v["numeric_s"]), totals[label], v["difference"]))
        best = min(totals, key=totals.get)
        row = [f"{1e3 * f:.0f} / {1e3 * n:.1f} / {1e3 * t:.0f}{' (least)' if label == best else ''}; {d:.0e}"
               for label, (f, n, t, d) in zip(labels, cells)]
        lines.append(f"| {name} | {m['unknowns']} | {m['nonzeros']} | " + " | ".join(row) + " |")
    lines += ["", "Each cell: first / numeric / first + 19 numeric (ms); difference.", ""]
    lines += ["## 2. Whole solves: fem-couette's rule against MUMPS's automatic ordering everywhere", "",
              "fem-couette's rule (newton.factorisation_options): MUMPS with AMF for the enriched error bars' "
              f"degree p + 1 solve below {newton.LARGE_SYSTEM} unknowns, its automatic ordering elsewhere; PETSc's "
              "own factorisation below newton.SMALL_SYSTEM unknowns in serial. Medians of "
              f"{data['repeats']} solves each, alternated. Error bars: the enriched estimate's time (a degree p + 1 "
              "solve on the same mesh); cost = error bars / solve.", "",
              "| case | ordering | Newton | solve s | error bars s | cost | analyses s | factorisations s | "
              "largest relative difference of the quantities |", "|---|---|---|---|---|---|---|---|---|"]
    rules = list(data["solves"])
    for name, rule, rows, solve, bars, diff in whole_solve_rows(data["solves"]):
        lines.append(f"| {name} | {rule} | {rows[0]['newton_iterations']} | {solve:.2f} | "
                     f"{bars:.2f} | {bars / solve:.2f} | {_median(r['analysis_s'] for r in rows):.3f} | "
                     f"{_median(r['factorisation_s'] for r in rows):.2f} | {diff:.1e} |")
    lines += ["", "Non-local over local, paper_closed as shipped (issue 17, item 6; target 5), medians of the same "
              "run:", ""]
    for rule in rules:
        runs = data["solves"][rule]
        nonlocal_, local = (_median(r["solve_s"] for r in runs[f"paper_closed ({kind})"])
                            for kind in ("non-local", "local"))
        lines.append(f"- {rule}: {nonlocal_ / local:.2f}")
    lines += ["", "## 3. The non-local path's steps from rest under each ordering (round-off)", "",
              "The paper scenes as shipped, non-local, each MUMPS ordering set by solver.petsc_options; the "
              "quantities' "
              "largest relative spread over the orderings beside.", "",
              "| scene | " + " | ".join(ORDERINGS) + " | range | torque, relative spread |",
              "|---|" + "---|" * (len(ORDERINGS) + 2)]
    for name, rows in data["path_steps"].items():
        steps = [rows[label]["steps"] for label in ORDERINGS]
        torques = [rows[label]["torque"] for label in ORDERINGS]
        spread = (max(torques) - min(torques)) / abs(statistics.median(torques))
        lines.append(f"| {name} | " + " | ".join(str(k) for k in steps) + f" | {min(steps)}-{max(steps)} | "
                     f"{spread:.1e} |")
    (HERE / "lu_ordering.md").write_text("\n".join(lines) + "\n")

    def draw(ax):
        names = list(data["matrices"])
        sizes = [data["matrices"][n]["unknowns"] for n in names]
        for label in ("automatic (7)", "AMF (2)", "AMD (0)", "METIS (5)"):
            totals = [_total(data["matrices"][n]["variants"][label]) for n in names]
            auto = [_total(data["matrices"][n]["variants"]["automatic (7)"]) for n in names]
            order = sorted(range(len(names)), key=lambda k: sizes[k])
            ax.semilogx([sizes[k] for k in order], [totals[k] / auto[k] for k in order], "o-", label=label, ms=3)
        ax.axvline(newton.LARGE_SYSTEM, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("unknowns")
        ax.set_ylabel(f"first + {FACTORISATIONS - 1} factorisations / automatic's")
        ax.legend(fontsize=7)

    resumable.savefig(HERE / "lu_ordering.png", draw, (6, 3.4))


if __name__ == "__main__":
    resumable.single(HERE / "lu_ordering.json", run, report, sys.argv[1:])
