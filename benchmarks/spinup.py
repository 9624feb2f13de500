"""Time stepping from rest against the steady Newton continuation, on the three paper scenes, in one run.

    python benchmarks/spinup.py        # writes benchmarks/spinup.{json,md}
"""

import time
from pathlib import Path

import numpy as np

import fem_couette
from fem_couette.output.files import write_json
from fem_couette.solvers.transient import spinup

HERE = Path(__file__).resolve().parent


def main() -> None:
    rows = []
    for name in ("open", "transition", "closed"):
        scene = fem_couette.load_scene(HERE.parent / f"demos/scenes/paper_{name}.toml")
        t0 = time.perf_counter()
        steady = fem_couette.solve(scene)
        t_newton = time.perf_counter() - t0
        t0 = time.perf_counter()
        transient = spinup(scene)
        t_spinup = time.perf_counter() - t0
        omega0 = scene.drive.disc_angular_velocity
        rows.append({
            "scene": scene.name, "dofs": steady.dofs,
            "newton_wall_s": t_newton, "newton_iterations": steady.continuation.iterations,
            "spinup_wall_s": t_spinup, "spinup_newton_iterations": transient.newton_iterations,
            "spinup_steps": transient.accepted, "spinup_rejected": transient.rejected,
            "steady_reached": transient.steady, "physical_time_s": transient.history[-1]["t"],
            "wall_ratio_spinup/newton": t_spinup / t_newton,
            "max|dOmega|/Omega_0": float(np.max(np.abs(transient.solution.omega.x.array - steady.omega.x.array))) / omega0,
            "precession_newton": steady.qoi["precession"], "precession_spinup": transient.solution.qoi["precession"],
        })
        print(rows[-1], flush=True)
    write_json(HERE / "spinup.json", {"rows": rows})
    keys = list(rows[0])
    lines = ["# Spin-up (BDF2, adaptive) against steady Newton with continuation, same run", "",
             "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(f"{r[k]:.4g}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |"
              for r in rows]
    (HERE / "spinup.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
