"""The enriched estimate's own algebraic error: |q_h - q^(p+1)| as shipped against the degree p + 1 solve run to
round-off, on the 40 scenes of benchmarks/error_estimates at its levels 0 and -1 (80 meshes).

    python benchmarks/enriched_algebraic.py            # solve what is missing -> benchmarks/enriched_algebraic/
    python benchmarks/enriched_algebraic.py --factors  # ... and the first stage's eps factor scanned (level 0)
    python benchmarks/enriched_algebraic.py --stones   # ... and the first stage's stop scanned (level 0)
    python benchmarks/enriched_algebraic.py --report   # benchmarks/enriched_algebraic.md

The enriched estimate (studies.error_bars, steady.enriched) solves at degree p + 1 on the solve's own mesh, first
at ENRICHED_FACTOR x eps, then at eps, each stage stopped where its residual has fallen by ENRICHED_RTOLS, and
measures the field after one more Newton correction with the last factorisation. For each mesh, in one process:
the difference d = |q_h - q^(p+1)| of each quantity with the shipped stops and the correction, the same without
the correction, and the reference: the stage at eps run to round-off (rtol 0), without the correction. Scored:
|d - d_ref| / d_ref, where d_ref > 0. One JSON per scene (atomic), resumable. With --factors: on the level-0
meshes, the whole enriched solve as shipped with its first stage at each of FACTORS x eps instead of
ENRICHED_FACTOR (its Newton iterations, seconds, failures and deviation from the same reference), one JSON;
with --stones the same for the first stage's stop (ENRICHED_RTOLS[0]).
"""

from __future__ import annotations

import contextlib
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import error_estimates  # benchmarks/error_estimates.py: its scenes and levels
import resumable  # benchmarks/resumable.py

HERE = Path(__file__).resolve().parent
CASES_DIR = HERE / "enriched_algebraic"
QUANTITIES = error_estimates.QUANTITIES
VARIANTS = (("shipped", True), ("uncorrected", False))  # (name, steady.enriched's correct)
FACTORS = (3.0, 5.0, 10.0, 30.0)  # first-stage eps factors of the --factors scan
STONES = (1e-1, 3e-2, 1e-2, 1e-3)  # first-stage stops of the --stones scan


@contextlib.contextmanager
def _counted_iterations():
    """Inside the block every Newton.solve adds its iterations to the yielded counter[0] (steady.enriched does
    not return its stages)."""
    from fem_couette.solvers import newton as newton_module

    counter = [0]
    original = newton_module.Newton.solve

    def counted(self, *args, **kwargs):
        stage = original(self, *args, **kwargs)
        counter[0] += stage.iterations
        return stage

    newton_module.Newton.solve = counted
    try:
        yield counter
    finally:
        newton_module.Newton.solve = original


def _differences(fine: dict, richer) -> dict:
    """|q_h - q^(p+1)| of each quantity (None where either is missing)."""
    return {q: None if fine[q] is None or getattr(richer, q) is None else abs(fine[q] - getattr(richer, q))
            for q in QUANTITIES}


def _enriched_run(sol, fine: dict, factor: float, rtols: tuple[float, float], correct: bool, counter) -> dict:
    """One steady.enriched solve of ``sol``: its Newton iterations, seconds and differences, or why it failed."""
    from fem_couette.errors import ConvergenceError
    from fem_couette.solvers import steady

    counter[0] = 0
    t0 = time.perf_counter()
    try:
        richer, _ = steady.enriched(sol, factor, rtols, correct=correct)
    except ConvergenceError as err:
        return {"failed": str(err).splitlines()[0][:200]}
    return {"iterations": counter[0], "wall_s": time.perf_counter() - t0, "differences": _differences(fine, richer)}


def _solved(spec: dict, level: float):
    """The scene's solve at ``level`` (without error bars) and its quantities."""
    import fem_couette
    from fem_couette.model.scene import replace

    sol = fem_couette.solve(replace(error_estimates._scene(spec, level), **{"solver.error_bars": False}))
    return sol, error_estimates._values(sol)


def solve_scene(spec: dict) -> dict:
    """The three enriched solves of one scene at each level of error_estimates.LEVELS."""
    from fem_couette.errors import ConvergenceError
    from fem_couette.studies import error_bars

    runs = [(name, error_bars.ENRICHED_RTOLS, correct) for name, correct in VARIANTS]
    runs.append(("round-off", (error_bars.ENRICHED_RTOLS[0], 0.0), False))
    row = {**spec, "levels": {}}
    with _counted_iterations() as counter:
        try:
            for level in error_estimates.LEVELS:
                sol, fine = _solved(spec, level)
                entry = {"dofs": sol.dofs, "values": fine}
                for name, rtols, correct in runs:
                    entry[name] = _enriched_run(sol, fine, error_bars.ENRICHED_FACTOR, rtols, correct, counter)
                row["levels"][str(level)] = entry
            row["ok"] = True
        except ConvergenceError as err:
            row.update(ok=False, diagnosis=" ".join(str(err).splitlines()))
    return row


# the --factors and --stones scans: kind -> (what varies, its values, value -> (eps factor, first stop); None
# keeps the shipped one)
SCANS = {"factors": ("the first stage's eps factor", FACTORS, lambda v: (v, None)),
         "stones": ("the first stage's stop (rtol of its first residual)", STONES, lambda v: (None, v))}


def scan(kind: str) -> dict:
    """The enriched solve as shipped with one of its settings (SCANS[kind]) at each value, on every scene's
    level-0 mesh, against the stage at eps run to round-off."""
    from fem_couette.studies import error_bars

    _, values, setting = SCANS[kind]
    rows = []
    with _counted_iterations() as counter:
        for spec in error_estimates.scenes():
            sol, fine = _solved(spec, 0)
            reference = _enriched_run(sol, fine, error_bars.ENRICHED_FACTOR, (error_bars.ENRICHED_RTOLS[0], 0.0),
                                      False, counter)
            row = {"name": spec["name"], "reference": reference["differences"], kind: {}}
            for value in values:
                factor, stone = setting(value)
                factor = error_bars.ENRICHED_FACTOR if factor is None else factor
                rtols = error_bars.ENRICHED_RTOLS if stone is None else (stone, error_bars.ENRICHED_RTOLS[1])
                row[kind][f"{value:g}"] = _enriched_run(sol, fine, factor, rtols, True, counter)
            rows.append(row)
            print(f"{kind} {spec['name']}: done", flush=True)
    return {"rows": rows}


def scan_report(kind: str) -> list[str]:
    path = CASES_DIR / f"{kind}.json"
    if not path.exists():
        return []
    what, values, _ = SCANS[kind]
    rows = json.loads(path.read_text())["rows"]
    lines = [f"## {what[0].upper() + what[1:]} (level 0, {len(rows)} meshes)", "",
             f"The whole enriched solve as shipped (stops and correction) with {what} at each value "
             "(studies.error_bars.ENRICHED_FACTOR and ENRICHED_RTOLS ship), against the same reference. Deviation: "
             "the largest over every quantity and mesh.", "",
             "| value | Newton iterations | median per mesh | largest on a mesh | seconds | failed | largest "
             "deviation | meshes where it takes the fewest iterations |", "|---|---|---|---|---|---|---|---|"]
    for value in values:
        key = f"{value:g}"
        done = [r for r in rows if "iterations" in r[kind].get(key, {})]
        devs = [abs(d - ref) / ref for r in done for q in QUANTITIES
                if (d := r[kind][key]["differences"][q]) is not None and (ref := r["reference"][q])]
        fewest = sum(1 for r in done if r[kind][key]["iterations"] == min(
            v["iterations"] for v in r[kind].values() if "iterations" in v))
        each = [r[kind][key]["iterations"] for r in done]
        lines.append(f"| {key} | {sum(each)} | {statistics.median(each):g} | {max(each)} | "
                     f"{sum(r[kind][key]['wall_s'] for r in done):.1f} | {len(rows) - len(done)} | "
                     f"{max(devs, default=0.0):.3f} | {fewest} |")
    return lines + [""]


def run_and_store(spec: dict) -> str:
    _, wall = resumable.store(CASES_DIR, spec["name"], lambda: solve_scene(spec))
    return f"{spec['name']}: done in {wall:.0f} s"


def deviations(rows: list[dict], variant: str) -> list[tuple[float, str, str, str]]:
    """(|d - d_ref| / d_ref, scene, level, quantity) over every mesh where both solves converged and d_ref > 0."""
    out = []
    for row in rows:
        for level, entry in row.get("levels", {}).items():
            run, ref = entry.get(variant, {}), entry.get("round-off", {})
            if "differences" not in run or "differences" not in ref:
                continue
            for q in QUANTITIES:
                d, d_ref = run["differences"][q], ref["differences"][q]
                if d is not None and d_ref:
                    out.append((abs(d - d_ref) / d_ref, row["name"], level, q))
    return out


def write_report(rows: list[dict]) -> None:
    meshes = sum(len(r.get("levels", {})) for r in rows)
    lines = ["# The enriched estimate's own algebraic error (generated by benchmarks/enriched_algebraic.py --report)",
             "", f"Machine: Python {platform.python_version()}, {platform.platform()}. {len(rows)} scenes of "
             f"benchmarks/error_estimates, levels {', '.join(str(v) for v in error_estimates.LEVELS)}: {meshes} "
             "meshes. On each, d = |q_h - q^(p+1)| with the enriched solve's stages stopped as shipped "
             "(studies.error_bars.ENRICHED_RTOLS), with and without the closing Newton correction "
             "(steady.enriched's ``correct``), against the stage at eps run to round-off. Deviation: "
             "|d - d_ref| / d_ref.", "",
             "| quantity | meshes | shipped: largest deviation | above 5 % | above 2 % | uncorrected: largest "
             "| above 5 % | above 2 % |", "|---|---|---|---|---|---|---|---|"]
    shipped, uncorrected = deviations(rows, "shipped"), deviations(rows, "uncorrected")
    for q in QUANTITIES:
        a, b = [v[0] for v in shipped if v[3] == q], [v[0] for v in uncorrected if v[3] == q]
        if not a:
            continue
        lines.append(f"| {q} | {len(a)} | {max(a):.3f} | {sum(v > 0.05 for v in a)} | {sum(v > 0.02 for v in a)} "
                     f"| {max(b):.3f} | {sum(v > 0.05 for v in b)} | {sum(v > 0.02 for v in b)} |")
    cost = {name: [0, 0.0, 0] for name in ("shipped", "uncorrected", "round-off")}
    for row in rows:
        for entry in row.get("levels", {}).values():
            for name, acc in cost.items():
                if "iterations" in entry.get(name, {}):
                    acc[0] += entry[name]["iterations"]
                    acc[1] += entry[name]["wall_s"]
                    acc[2] += 1
    lines += ["", "Newton iterations and seconds over the meshes (the correction is no iteration: one residual and "
              "one back substitution): " + "; ".join(f"{name} {n} iterations, {t:.1f} s on {m} meshes"
                                                     for name, (n, t, m) in cost.items()) + ".", ""]
    worst = sorted(shipped, reverse=True)[:5]
    lines += ["Largest deviations as shipped (scene, level, quantity): "
              + "; ".join(f"{name}, {level}, {q}: {v:.3f}" for v, name, level, q in worst) + ".", ""]
    failed = [(row["name"], level, name) for row in rows for level, entry in row.get("levels", {}).items()
              for name in cost if "failed" in entry.get(name, {})]
    lines += ["Failed enriched solves: " + (", ".join(f"{n} {lv} ({v})" for n, lv, v in failed) or "none") + ".",
              ""]
    lines += scan_report("factors") + scan_report("stones")
    (HERE / "enriched_algebraic.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    specs = error_estimates.scenes()
    if "--report" in sys.argv:
        write_report(resumable.load(specs, CASES_DIR))
        return
    CASES_DIR.mkdir(exist_ok=True)
    resumable.run(resumable.missing(specs, CASES_DIR), run_and_store, 1, "scenes")
    for kind in SCANS:
        if f"--{kind}" in sys.argv and not (CASES_DIR / f"{kind}.json").exists():
            _, wall = resumable.store(CASES_DIR, kind, lambda kind=kind: scan(kind))
            print(f"{kind}: done in {wall:.0f} s", flush=True)


if __name__ == "__main__":
    main()
