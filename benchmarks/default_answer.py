"""The default answer: error and wall time of `fem-couette solve SCENE` with nothing set, before and after.

    python benchmarks/default_answer.py --references        # converged references (resumable, slow)
    python benchmarks/default_answer.py --defaults before=DIR,after=
                                                           # the default solves, as CLI processes, of the code
                                                           # in each DIR (empty: this checkout), stored under
                                                           # each label, the codes in turn per scene
    python benchmarks/default_answer.py --report            # benchmarks/default_answer.{md,png}

Scenes: the three paper scenes (demos/scenes/paper_{open,transition,closed}.toml, as shipped: centripetal
pressure on) and the transition sweep H/R_s = 0.70-0.75 of paper_open.toml at 0.16 and 3.2 rad/s.

- Reference: graded P2 at levels 0 to 3 (every mesh size / 2^level; level 3 is the issue's "every mesh size
  / 8"), chained by mesh sequencing, Richardson over the last three (studies.convergence.richardson) with its
  error estimate. The 3.2 rad/s heights of the sweep, where not solved here, take the levels 0-2 of
  benchmarks/error_estimates (the same mesh family; its finest is every size / 4).
- Default: the whole process `python -m fem_couette solve SCENE --out TMP` timed from outside (wall clock,
  start-up included) and its results.json (values, wall_time). "Before" (the code of commit ba35339, checked
  out with `git worktree add DIR ba35339`) and "after" (this checkout) run in turn per scene, in one session on
  one machine, so that their ratio is measured on the same machine state.

Resumable: one JSON per case under benchmarks/default_answer/ (atomic), written as soon as it is done.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import resumable  # benchmarks/resumable.py

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CASES_DIR = HERE / "default_answer"
R_S = 0.09
PAPER = ("paper_open", "paper_transition", "paper_closed")
TRANSITION = (0.7, 0.71, 0.72, 0.73, 0.74, 0.75)
RATES = (0.16, 3.2)
REFERENCE_LEVELS = (0, 1, 2, 3)
QUANTITIES = ("precession", "surface_centre", "axis_centre", "torque")
TARGETS = {"precession": 1e-2, "surface_centre": 5e-3, "axis_centre": 5e-3}  # issue 19 (centres in R_s)
PROCESS_TARGET_S = 1.5
# the references' mesh family: the former default (expected guide, disc edge 0.5 d), refined 8 times at level 3,
# apart from the family of the new default, so that the two do not share their mesh noise
REFERENCE_MESH = {"mesh.disc_edge_size": 0.5, "mesh.band_guide": "expected"}
REPEATS = 3  # process runs per paper scene and code (the median is reported); one per transition height


def cases() -> list[dict]:
    """Every scene of the benchmark: a name, its TOML and its overrides."""
    out = [{"name": name, "toml": f"demos/scenes/{name}.toml", "overrides": {}} for name in PAPER]
    for rate in RATES:
        for ratio in TRANSITION:
            out.append({"name": f"transition_H{ratio:g}_w{rate:g}", "toml": "demos/scenes/paper_open.toml",
                        "overrides": {"geometry.fill_height": round(ratio * R_S, 10),
                                      "drive.disc_angular_velocity": rate,
                                      "physics.centripetal_pressure": False}})
    return out


def _values(sol) -> dict:
    q = sol.quantities
    return {name: getattr(q, name) for name in QUANTITIES}


def reference(spec: dict) -> dict:
    """Graded P2 at REFERENCE_LEVELS, chained, and Richardson over the finest three."""
    import fem_couette
    from fem_couette.model.scene import scale_mesh_sizes
    from fem_couette.studies.convergence import richardson

    scene = fem_couette.load_scene(ROOT / spec["toml"], {**spec["overrides"], **REFERENCE_MESH,
                                                         "solver.error_bars": False, "solver.tolerances": {}})
    row = {**spec, "levels": []}
    previous = None
    for level in REFERENCE_LEVELS:
        t0 = time.perf_counter()
        sol = fem_couette.solve(scale_mesh_sizes(scene, 2.0**-level), initial=previous)
        row["levels"].append({"level": level, "dofs": sol.dofs, "wall_s": time.perf_counter() - t0, **_values(sol)})
        previous = sol
    row["reference"] = {name: richardson([r[name] for r in row["levels"][1:]]) for name in QUANTITIES}
    return row


def run_reference(spec: dict) -> str:
    _, wall = resumable.store(CASES_DIR, f"reference_{spec['name']}", lambda: reference(spec))
    return f"reference {spec['name']}: done in {wall:.0f} s"


def default_process(spec: dict, code: Path) -> dict:
    """The default CLI solve of ``spec`` with the fem_couette package of ``code``, REPEATS times: the process's
    wall clock of each run and the median run's results.json."""
    env = {**os.environ, "PYTHONPATH": str(code)}
    args = [sys.executable, "-m", "fem_couette", "solve", str(code / spec["toml"])]  # that code's own scene
    for key, value in spec["overrides"].items():
        args += ["--set", f"{key}={json.dumps(value)}"]
    runs = []  # (wall clock, results.json) of each run
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(REPEATS if spec["name"] in PAPER else 1):
            out = Path(tmp) / f"run{i}"
            t0 = time.perf_counter()
            done = subprocess.run([*args, "--out", str(out)], env=env, cwd=tmp, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if done.returncode != 0:
                return {"failed": done.stdout[-300:] + done.stderr[-300:], "returncode": done.returncode}
            runs.append((wall, json.loads((out / "results.json").read_text())))
    runs.sort(key=lambda run: run[0])
    wall, record = runs[len(runs) // 2]  # the median run and its own record, so that its phases add up to its time
    qoi = record["quantities"]
    bars = record.get("error_bars") or {}
    return {"process_s": wall, "process_all_s": [w for w, _ in runs], "wall_time": record["wall_time"],
            "dofs": record.get("dofs"), "cells": record.get("cells"), "values": {q: qoi.get(q) for q in QUANTITIES},
            "errors": {q: (bars.get(q) or {}).get("error") for q in QUANTITIES}}


def _commit(code: Path) -> str:
    """The checkout's commit (with "+changes" where its tracked files differ from it): what the row measured,
    without a path of this machine."""
    def git(*args):
        return subprocess.run(["git", "-C", str(code), *args], capture_output=True, text=True).stdout.strip()

    return git("rev-parse", "--short", "HEAD") + ("+changes" if git("status", "--porcelain", "-uno") else "")


FLOOR = {  # processes that do only what every solve process must: the interpreter, and the imports of a solve
    "interpreter": "pass",
    "dolfinx": "import gmsh, fem_couette.cli, fem_couette._backend",  # DOLFINx, PETSc, Gmsh: no SciPy
    "imports": "import gmsh, fem_couette.cli, fem_couette._backend, fem_couette.solvers.steady",
}


def floor() -> dict:
    """The wall clock of each FLOOR process (REPEATS runs each, their median): what no solve can go below."""
    out = {}
    for name, code in FLOOR.items():
        walls = []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(ROOT)}, check=True)
            walls.append(time.perf_counter() - t0)
        out[name] = {"median_s": sorted(walls)[len(walls) // 2], "all_s": walls, "code": code}
    return out


def run_defaults(codes: dict[str, Path]) -> None:
    """Each scene's default process for each code (label -> checkout), the codes one after the other per
    scene, so that a drift of the machine's speed falls on both alike; then the floor (FLOOR) of this
    checkout."""
    for spec in cases():
        for label, code in codes.items():
            name = f"default_{label}_{spec['name']}"
            if (CASES_DIR / f"{name}.json").exists():
                continue
            row, wall = resumable.store(CASES_DIR, name, lambda spec=spec, label=label, code=code: {
                **spec, "label": label, "code": _commit(code), **default_process(spec, code)})
            print(f"{label} {spec['name']}: {row.get('process_s', 'FAILED')} s", flush=True)
    if not (CASES_DIR / "floor.json").exists():
        resumable.store(CASES_DIR, "floor", lambda: {"code": _commit(ROOT), **floor()})


def main() -> None:
    CASES_DIR.mkdir(exist_ok=True)
    if "--references" in sys.argv:
        processes = int(sys.argv[sys.argv.index("--processes") + 1]) if "--processes" in sys.argv else 1
        todo = [s for s in cases() if not (CASES_DIR / f"reference_{s['name']}.json").exists()]
        resumable.run(todo, run_reference, processes, "references")
    elif "--defaults" in sys.argv:
        pairs = [item.split("=", 1) for item in sys.argv[sys.argv.index("--defaults") + 1].split(",")]
        run_defaults({label: Path(code or ROOT).resolve() for label, code in pairs})
    elif "--report" in sys.argv:
        write_report()
    else:
        print(__doc__)
        sys.exit(2)


def best_reference(levels: list[dict], name: str) -> tuple[float | None, float | None]:
    """The reference value of ``name`` and its error: Richardson over the three finest levels where it is
    asymptotic with an order in [1, 4] (the disc edge holds P2 near 1.5), else the finest level with the larger
    of its last two changes as its error (a fit of order ~0.2 through mesh noise extrapolates far off)."""
    from fem_couette.studies.convergence import richardson

    values = [r[name] for r in levels]
    fit = richardson(values[-3:])
    if fit["asymptotic"] and 1.0 <= fit["order"] <= 4.0:
        return fit["extrapolated"], fit["error_extrapolated"]
    if values[-1] is None:
        return None, None
    changes = [abs(a - b) for a, b in zip(values[-3:], values[-2:]) if a is not None and b is not None]
    return values[-1], max(changes) if changes else None


def _seconds(value) -> str:
    return "-" if value is None else f"{value:.2f}"  # "before" had no start-up in its wall_time


def _score(row: dict, ref: dict) -> dict:
    """Each quantity's error against the reference, None where either lacks it."""
    out = {}
    for name in QUANTITIES:
        value, (reference, _) = row["values"].get(name), ref[name]
        out[name] = None if value is None or reference is None else value - reference
    return out


def write_report() -> None:
    specs = cases()
    refs = {s["name"]: json.loads(p.read_text()) for s in specs
            if (p := CASES_DIR / f"reference_{s['name']}.json").exists()}
    for s in specs:  # not solved here (time): benchmarks/error_estimates' levels 0-2 of the same mesh family
        stored = HERE / "error_estimates" / f"jop_{s['name'].removeprefix('transition_')}.json"
        if s["name"] not in refs and stored.exists():
            refs[s["name"]] = {"levels": json.loads(stored.read_text())["reference_levels"], "source": str(stored)}
    labels = sorted({json.loads(p.read_text())["label"] for p in CASES_DIR.glob("default_*.json")})
    runs = {(lab, s["name"]): json.loads(p.read_text()) for lab in labels for s in specs
            if (p := CASES_DIR / f"default_{lab}_{s['name']}.json").exists()}
    lines = ["# The default answer: error and time of `fem-couette solve SCENE` with nothing set",
             "", "Generated by `benchmarks/default_answer.py` (its docstring says how). Errors against the converged "
             "reference (graded P2 down to every mesh size / 8, former default mesh family; Richardson where "
             "asymptotic), with the reference's own error. Targets (issue 19): omega_p within "
             f"{TARGETS['precession']:g}, band centres within {TARGETS['surface_centre']:g} R_s, the whole process "
             f"within {PROCESS_TARGET_S:g} s. Process: the median of the wall clock of the whole CLI process "
             "(start-up, solve, error bars, output, exit), measured from outside. `before` and `after` ran one "
             "after the other in one session on the same machine.", ""]
    lines += ["| scene | reference omega_p | ref. surface centre | ref. axis centre | code | dofs | omega_p error "
              "| surface centre error | axis centre error | within targets | process s | solve s | startup s "
              "| error bars s | output s |", "|" + "---|" * 15]
    summary = {lab: {"met": 0, "cases": 0, "process": []} for lab in labels}
    for s in specs:
        if s["name"] not in refs:
            continue
        ref = {n: best_reference(refs[s["name"]]["levels"], n) for n in QUANTITIES}
        refs[s["name"]]["best"] = ref
        finest = 2 ** refs[s["name"]]["levels"][-1]["level"]
        cells = [f"{ref['precession'][0]:.4f} +- {ref['precession'][1]:.1g} (h/{finest})"
                 if ref["precession"][0] is not None else "-"]
        for n in ("surface_centre", "axis_centre"):
            v, e = ref[n]
            cells.append("-" if v is None or v < 0 else f"{v:.4f} +- {e:.1g}")
        for lab in labels:
            run = runs.get((lab, s["name"]))
            if run is None:
                continue
            if "failed" in run:
                lines.append(f"| {s['name']} | " + " | ".join(cells) + f" | {lab} | FAILED |" + " |" * 9)
                continue
            errors = _score(run, ref)
            met = all(errors[n] is None or abs(errors[n]) <= TARGETS[n] + (ref[n][1] or 0.0)
                      for n in TARGETS if not (n.endswith("centre") and (ref[n][0] is None or ref[n][0] < 0)))
            summary[lab]["met"] += met
            summary[lab]["cases"] += 1
            summary[lab]["process"].append(run["process_s"])
            w = run["wall_time"]
            def fmt(n, errors=errors, ref=ref):
                return "-" if errors[n] is None or (n.endswith("centre") and ref[n][0] is not None and ref[n][0] < 0) \
                    else f"{errors[n]:+.4f}"
            lines.append(f"| {s['name']} | " + " | ".join(cells) + f" | {lab} | {run['dofs']} | {fmt('precession')} "
                         f"| {fmt('surface_centre')} | {fmt('axis_centre')} | {'yes' if met else 'no'} "
                         f"| {run['process_s']:.2f} | {w['solve']:.2f} | {_seconds(w.get('startup'))} "
                         f"| {w['error_bars']:.2f} | {w['output']:.2f} |")
    lines += ["", f"Process within {PROCESS_TARGET_S:g} s: " + ", ".join(
        f"{lab} {sum(t <= PROCESS_TARGET_S for t in summary[lab]['process'])} of {len(summary[lab]['process'])}"
        for lab in labels) + "."]
    if (path := CASES_DIR / "floor.json").exists():
        f = json.loads(path.read_text())
        solve = runs.get(("after", "paper_open"), {}).get("wall_time", {})
        lines += ["", f"The floor on this machine (code {f['code']}, medians of {REPEATS} processes): the interpreter "
                  f"alone {f['interpreter']['median_s']:.2f} s; one that imports DOLFINx, PETSc and Gmsh "
                  f"(`{f['dolfinx']['code']}`) {f['dolfinx']['median_s']:.2f} s; one that imports all a solve needs, "
                  f"SciPy's optimize, special and spatial among them (`{f['imports']['code']}`) "
                  f"{f['imports']['median_s']:.2f} s"
                  + (f"; with the mesh, solve and error bars of paper_open after ("
                     f"{solve['mesh'] + solve['solve'] + solve['error_bars']:.2f} s) that is "
                     f"{f['imports']['median_s'] + solve['mesh'] + solve['solve'] + solve['error_bars']:.2f} s "
                     "before any output. Even without SciPy, error bars and output, DOLFINx's import and paper_open's "
                     f"Newton solve alone take {f['dolfinx']['median_s'] + solve['solve']:.2f} s here, "
                     f"{(f['dolfinx']['median_s'] + solve['solve']) / PROCESS_TARGET_S:.1f} times the "
                     f"{PROCESS_TARGET_S:g} s target" if solve else "") + "."]
    lines += ["", "A case is within targets when each error is within its target plus the reference's own error; "
              "a band centre the reference does not have (no band, or no surface band in the closed regime) is "
              "not scored.", "", "## Summary", "", "| code | cases within targets | median process s "
              "| process s, min-max |", "|---|---|---|---|"]
    for lab in labels:
        t = sorted(summary[lab]["process"])
        if t:
            lines.append(f"| {lab} | {summary[lab]['met']} of {summary[lab]['cases']} | {t[len(t) // 2]:.2f} "
                         f"| {t[0]:.2f}-{t[-1]:.2f} |")
    if len(labels) == 2:
        lines += ["", "## Time per scene and phase (seconds; exit: the process's time after its results.json's total)",
                  "", "| scene | code | process | startup | mesh | solve | error bars | output | exit | after / before |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for s in specs:
            pair = [runs.get((lab, s["name"])) for lab in ("before", "after")]
            if any(r is None or "failed" in r for r in pair):
                continue
            for lab, run in zip(("before", "after"), pair):
                w = run["wall_time"]
                startup = w.get("startup")
                exit_s = run["process_s"] - w["total"]  # before: total had no start-up, so this holds both
                ratio = f"{pair[1]['process_s'] / pair[0]['process_s']:.2f}" if lab == "after" else ""
                lines.append(f"| {s['name']} | {lab} | {run['process_s']:.2f} | {_seconds(startup)} | {w['mesh']:.2f} "
                             f"| {w['solve']:.2f} | {w['error_bars']:.2f} | {w['output']:.2f} "
                             f"| {exit_s:.2f}{'' if startup is not None else ' (with start-up)'} | {ratio} |")
    lines += ["", "## Why omega_p is hard between the regimes", "", "Between the coarsest and the finest level of "
              "each reference: the relative change of the disc's torque against the change of omega_p. Where the "
              "plug between two bands turns, the torque hardly depends on omega_p.", "",
              "| scene | omega_p level 0 | omega_p finest level | relative torque change | omega_p change per 1e-4 of "
              "torque |", "|---|---|---|---|---|"]
    for s in specs:
        if s["name"] in refs:
            first, last = refs[s["name"]]["levels"][0], refs[s["name"]]["levels"][-1]
            dt = abs(first["torque"] - last["torque"]) / abs(last["torque"])
            dp = abs(first["precession"] - last["precession"])
            lines.append(f"| {s['name']} | {first['precession']:.4f} | {last['precession']:.4f} | {dt:.1e} "
                         f"| {dp / dt * 1e-4 if dt > 0 else float('nan'):.3g} |")
    (HERE / "default_answer.md").write_text("\n".join(lines) + "\n")
    _plot(specs, refs, runs, labels)


def _plot(specs, refs, runs, labels) -> None:
    def draw(ax):
        for lab, marker in zip(labels, "os"):
            for rate, colour in zip(RATES, ("tab:blue", "tab:orange")):
                xs, ys = [], []
                for ratio in TRANSITION:
                    name = f"transition_H{ratio:g}_w{rate:g}"
                    run = runs.get((lab, name))
                    if run is None or "failed" in run or name not in refs:
                        continue
                    xs.append(ratio)
                    ys.append(abs(run["values"]["precession"] - refs[name]["best"]["precession"][0]))
                ax.plot(xs, ys, marker=marker, ls="-" if lab == "after" else "--", color=colour,
                            label=f"{lab}, {rate:g} rad/s")
        ax.axhline(TARGETS["precession"], color="k", lw=0.8, ls=":", label="target")
        ax.set_yscale("log")
        ax.set_xlabel("H / R_s")
        ax.set_ylabel("|omega_p - reference|")
        ax.set_title("default solve through the transition")
        ax.legend(fontsize=7)
    resumable.savefig(HERE / "default_answer.png", draw)


if __name__ == "__main__":
    print(f"# {platform.node()}", file=sys.stderr)
    main()
