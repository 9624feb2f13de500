"""Where a non-local warm start converges: fem_couette.solve(target, initial=a converged non-local Solution).

    python benchmarks/nonlocal_warm_starts.py            # -> benchmarks/nonlocal_warm_starts.{json,md}
    python benchmarks/nonlocal_warm_starts.py --report   # the .md from the stored .json

The paper scenes open and transition (non-local, their shipped meshes, no tolerances, no error bars), each
solved from rest; then each target below solved twice in the same process, in turn: warm, from that Solution
(solvers.fluidity.warm_start at the target eps and delta, and the path from rest where it fails), and from rest.
Targets: the same scene, the amplitude A x 1.1, the fill height H + 0.005 R_s, the drive x 1.2, and every mesh
size halved. Reported: the warm start's outcome and steps (from its log line), both solves' steps and wall
time, and how far their flows are apart.

Then a non-local sweep of paper_open in H (SWEEP_HEIGHTS, error bars on, no tolerances) three ways in turn,
each into a fresh folder: from rest (`--cold`), warm (the default: a chain goes cold after a failed non-local
warm start, studies/sweep/chain._gone_cold) and warm throughout (that rule switched off, as before it), twice
over, alternated. Reported: each case's start, its steps and wall time, and the sweep's time in solves.
docs/model.md cites both parts.
"""

from __future__ import annotations

import json
import platform
import re
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
JSON, REPORT = HERE / "nonlocal_warm_starts.json", HERE / "nonlocal_warm_starts.md"
SCENES = ("paper_open", "paper_transition")
WARM_LINE = re.compile(r"non-local warm start: (\w+) in (\d+) steps")


def targets(scene) -> dict:
    """The neighbours a warm start is tried from, by name."""
    from fem_couette.model.scene import replace, scale_mesh_sizes

    g, d, m = scene.geometry, scene.drive, scene.material
    return {"the same scene": scene,
            "A x 1.1": replace(scene, **{"material.nonlocal_amplitude": 1.1 * m.nonlocal_amplitude}),
            "H + 0.005 R_s": replace(scene, **{"geometry.fill_height": g.fill_height + 0.005 * g.disc_radius}),
            "drive x 1.2": replace(scene, **{"drive.disc_angular_velocity": 1.2 * d.disc_angular_velocity}),
            "cells twice as fine": scale_mesh_sizes(scene, 0.5)}


def _timed(scene, initial=None) -> tuple[object, float, list[str]]:
    import fem_couette

    lines: list[str] = []
    t0 = time.perf_counter()
    sol = fem_couette.solve(scene, initial=initial, log=lines.append)
    return sol, time.perf_counter() - t0, lines


def run() -> list[dict]:
    import fem_couette
    from fem_couette.model.scene import replace

    rows = []
    for name in SCENES:
        scene = fem_couette.load_scene(ROOT / f"demos/scenes/{name}.toml", {"material.rheology": "nonlocal"})
        scene = replace(scene, **{"solver.tolerances": {}, "solver.error_bars": False})
        base = fem_couette.solve(scene)
        for label, target in targets(scene).items():
            warm, warm_s, lines = _timed(target, base)
            rest, rest_s, _ = _timed(target)
            attempts = [WARM_LINE.search(line) for line in lines]
            attempt = next((a for a in attempts if a), None)
            q, r = warm.quantities, rest.quantities
            rows.append({
                "scene": name, "target": label, "dofs": rest.dofs,
                "warm_reason": attempt.group(1) if attempt else None,
                "warm_steps": int(attempt.group(2)) if attempt else None,
                "warm_converged": bool(attempt and attempt.group(1).startswith("CONVERGED")),
                "warm_s": warm_s, "warm_iterations": warm.continuation.iterations,
                "rest_s": rest_s, "rest_iterations": rest.continuation.iterations,
                "d_precession": abs(q.precession - r.precession), "d_torque": abs(q.torque / r.torque - 1)})
            print(rows[-1], flush=True)
    return rows


SWEEP_HEIGHTS = "geometry.fill_height=0.55:0.64:0.03*R_s"  # paper_open's H/R_s = 0.583 among them
SWEEP_ROUNDS = 2


def sweeps() -> list[dict]:
    """paper_open (non-local) swept in H: cold, warm, warm throughout; SWEEP_ROUNDS rounds, in turn."""
    import contextlib
    import tempfile
    from unittest import mock

    import fem_couette
    from fem_couette.studies import sweep
    from fem_couette.studies.sweep import chain

    scene = fem_couette.load_scene(ROOT / "demos/scenes/paper_open.toml",
                                   {"material.rheology": "nonlocal", "solver.tolerances": {}})
    vary = [sweep.parse_vary(SWEEP_HEIGHTS, scene)]
    out = []
    for round_ in range(SWEEP_ROUNDS):
        for policy in ("cold", "warm", "warm throughout"):
            with tempfile.TemporaryDirectory() as folder:
                with (mock.patch.object(chain, "_gone_cold", lambda *a: False) if policy == "warm throughout"
                      else contextlib.nullcontext()):
                    t0 = time.perf_counter()
                    rows = sweep.run(scene, vary, Path(folder) / "sweep", warm=policy != "cold")
                    total = time.perf_counter() - t0
            out.append({"round": round_, "policy": policy, "total_s": total,
                        "cases": [{k: r[k] for k in ("height_ratio", "warm", "warm_fallback", "newton_iterations",
                                                     "wall_s", "precession", "converged")} for r in rows]})
            print(out[-1], flush=True)
    return out


def report(rows: list[dict], sweep_runs: list[dict]) -> None:
    lines = ["# Non-local warm starts: where they converge",
             "", f"Generated by `python benchmarks/nonlocal_warm_starts.py` ({platform.machine()}, "
             f"{platform.python_version()}); its docstring says how. Each target solved warm (from the scene's "
             "converged non-local Solution; where the warm start fails, the path from rest follows in the same "
             "solve) and from rest, in one process, in turn. Steps: pseudo-time steps and Newton iterations of the "
             "non-local solve, its local start not included.", "",
             "| scene | target | dofs | warm start | its steps | warm: steps (a failed start's included), s | "
             "from rest: steps, s | warm / rest "
             "time | d omega_p | d torque (relative) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['target']} | {r['dofs']} | {r['warm_reason']} | {r['warm_steps']} | "
                     f"{r['warm_iterations']}, {r['warm_s']:.1f} | {r['rest_iterations']}, {r['rest_s']:.1f} | "
                     f"{r['warm_s'] / r['rest_s']:.2f} | {r['d_precession']:.1e} | {r['d_torque']:.1e} |")
    converged = [r for r in rows if r["warm_converged"]]
    failed = [r for r in rows if not r["warm_converged"]]

    def ratios(group):
        values = sorted(r["warm_s"] / r["rest_s"] for r in group)
        return (f"median {statistics.median(values):.2f} ({values[0]:.2f} to {values[-1]:.2f})" if values
                else "none")

    lines += ["", f"Warm starts that converged: {len(converged)} of {len(rows)} "
              f"({', '.join(sorted({r['target'] for r in converged}))}); time warm / from rest {ratios(converged)}. "
              f"Where the warm start failed: {ratios(failed)} (its failed steps, then the path from rest, whose "
              "step count can differ from the solve from rest's: the local start differs within its tolerance)."]
    lines += ["", "## A non-local sweep in H", "",
              f"paper_open (non-local, error bars on, no tolerances), `{SWEEP_HEIGHTS}`, each way into a fresh "
              "folder, in turn, twice: from rest (`--cold`); warm, the default (after a case whose non-local warm "
              "start failed, the rest of the chain starts from rest); warm throughout (that rule off). Per case: "
              "how it started (cold, warm, warm + fallback: the warm start failed and the path from rest followed), "
              "steps (a failed start's included) and wall s.", "",
              "| round | sweep | cases: start, steps, s | s of solves | / cold |", "|---|---|---|---|---|"]
    for run in sweep_runs:
        cold = next(r for r in sweep_runs if r["round"] == run["round"] and r["policy"] == "cold")
        solves = sum(c["wall_s"] for c in run["cases"])
        cells = "; ".join(f"{'warm + fallback' if c['warm_fallback'] else 'warm' if c['warm'] else 'cold'}, "
                          f"{c['newton_iterations']}, {c['wall_s']:.1f}" for c in run["cases"])
        lines.append(f"| {run['round'] + 1} | {run['policy']} | {cells} | {solves:.1f} | "
                     f"{solves / sum(c['wall_s'] for c in cold['cases']):.2f} |")
    REPORT.write_text("\n".join(lines) + "\n")
    print(f"wrote {REPORT}")


def main() -> None:
    from fem_couette.output.folders import json_text, write_atomic

    if "--report" not in sys.argv:
        write_atomic(JSON, json_text({"rows": run(), "sweeps": sweeps()}))
    stored = json.loads(JSON.read_text())
    report(stored["rows"], stored.get("sweeps", []))


if __name__ == "__main__":
    main()
