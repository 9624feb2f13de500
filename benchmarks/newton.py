"""Newton iterations of the whole continuation against one warm-started Newton solve, on the paper scenes.

    python benchmarks/newton.py      # -> benchmarks/newton.{json,md}

Cold: from rest (Omega = 0 inside), for primal Newton (exact Jacobian, bt line search) and primal-dual Newton
through the continuation from eps = Omega_0, each with the old factor 0.1 and 1e-4, and the default: primal-dual
straight at the target regularisation (solver.start_at_target). Warm: the default solver
started from the converged field of a neighbouring problem (H 1 % lower, and the mesh twice as coarse),
which goes straight to the target regularisation: "one Newton solve from a good initial guess".
Target (issue 4): cold continuation <= 3 x warm.
"""

import time
from pathlib import Path

import fem_couette
from fem_couette.model.scene import replace
from fem_couette.output.files import write_json
from fem_couette.studies.cases import write_table
from fem_couette.studies.convergence import refined

HERE = Path(__file__).resolve().parent
CONTINUATION = {"solver.start_at_target": False}
VARIANTS = {
    "primal, factor 0.1": {"solver.newton": "primal", "solver.continuation_factor": 0.1},
    "primal, factor 1e-4": {"solver.newton": "primal"},
    "primal-dual, factor 0.1": {**CONTINUATION, "solver.continuation_factor": 0.1},
    "primal-dual, factor 1e-4": CONTINUATION,
    "primal-dual, at the target from rest (default)": {},
}


def timed(scene, **kwargs):
    t0 = time.perf_counter()
    sol = fem_couette.solve(scene, **kwargs)
    return sol, time.perf_counter() - t0


def row(scene_name, label, sol, wall):
    return {"scene": scene_name, "run": label, "newton_iterations": sol.continuation.iterations,
            "stages": " ".join(str(s.iterations) for s in sol.continuation.stages), "wall_s": wall,
            "precession": sol.qoi["precession"], "torque": sol.qoi["torque"]["reaction"]}


def main() -> None:
    rows = []
    for name in ("open", "transition", "closed"):
        scene = fem_couette.load_scene(HERE.parent / f"demos/scenes/paper_{name}.toml")
        for label, changes in VARIANTS.items():
            try:
                sol, wall = timed(replace(scene, **changes))
                rows.append(row(name, f"cold: {label}", sol, wall))
            except fem_couette.ConvergenceError as err:
                rows.append({"scene": name, "run": f"cold: {label}", "diagnosis": str(err)[:200]})
            print(rows[-1], flush=True)
        default = rows[-1]
        lower = fem_couette.solve(replace(scene, **{"geometry.fill_height": 0.99 * scene.geometry.fill_height}))
        sol, wall = timed(scene, initial=lower.omega)
        rows.append(row(name, "warm: from H - 1 %", sol, wall))
        coarse = fem_couette.solve(refined(scene, -1))
        sol, wall = timed(scene, initial=coarse.omega)
        rows.append(row(name, "warm: from the 2x coarser mesh", sol, wall))
        for r in rows[-2:]:
            r["cold/warm iterations"] = default["newton_iterations"] / r["newton_iterations"]
            print(r, flush=True)
    write_json(HERE / "newton.json", {"rows": rows})
    write_table(rows, ["scene", "run", "newton_iterations", "stages", "wall_s", "precession", "torque",
                       "cold/warm iterations", "diagnosis"], HERE / "newton.md",
                "Newton iterations: cold solves from rest against one warm-started solve (paper scenes, "
                "P2 graded mesh, eps = 1e-4 Omega_0; one run, one machine)")


if __name__ == "__main__":
    main()
