"""Work-precision: error of each quantity of interest against wall time, on the three paper scenes, one run.

    python benchmarks/work_precision.py [--quick]   # -> benchmarks/work_precision.{json,md,png}

Methods (all with the default solver: primal-dual Newton, one-jump continuation from rest):
  uniform P1 / P2 / P3 on n x n grids over [0, R_o] x [0, H] (the paper's grid is P1 72 x 72, the anchor),
  graded P1 / P2 / P3 (meshes/split_bottom.geo, refined along the expected band), guided P1 / P2 (the same
  sizes, refined along the band contours of a first solve on 4x coarser meshes: mesh.band_guide = "computed"),
  and adaptive P2 from a coarse uniform grid (fem_couette.adapt, wall time accumulated over the loop).
  Reference: graded P2 on three meshes halving h, Richardson-extrapolated where the sequence is asymptotic (its
  own error estimate is reported), else the finest solve.
Targets (issue 4), per scene and quantity: the best method reaches the 72 x 72 P1 error >= 10x faster, and
at <= the 72 x 72 P1 wall time it is >= 10x more accurate.
"""

import sys
import time
from pathlib import Path

import numpy as np

import fem_couette
from fem_couette.analysis.quantities import Quantities
from fem_couette.model.scene import replace
from fem_couette.output.files import write_json, write_solution
from fem_couette.studies.adaptive import adaptive
from fem_couette.studies.convergence import refined, richardson

HERE = Path(__file__).resolve().parent
QUICK = "--quick" in sys.argv
ANCHOR = "uniform P1 72x72"


def quantities(qoi: dict) -> dict:
    q = Quantities.from_qoi(qoi)
    return {"precession": q.precession, "surface_centre": q.surface_centre, "axis_centre": q.axis_centre,
            "torque": q.torque}


def record(method, scene_name, sol, wall, **extra):
    t = sol.timings
    guide = sol.band_guide or {"newton_iterations": 0}  # a computed band guide's first solve counts too
    return {"scene": scene_name, "method": method, "dofs": sol.dofs, "wall_s": wall,
            "newton_iterations": sol.continuation.iterations + guide["newton_iterations"], **quantities(sol.qoi),
            "timings": {k: getattr(t, k) for k in vars(t)}, **extra}


def runs(scene):
    """(method label, scene) for every fixed-mesh solve."""
    grids = ({1: [12, 18, 24, 36, 72, 144], 2: [12, 16, 24, 36, 72], 3: [12, 24, 48]} if not QUICK
             else {1: [12, 36, 72], 2: [24], 3: [24]})
    for degree, sizes in grids.items():
        for n in sizes:
            yield (f"uniform P{degree} {n}x{n}",
                   replace(scene, **{"mesh.kind": "uniform", "mesh.cells": [n, n], "solver.degree": degree}))
    for level in (-2.0, 0.0):
        yield f"graded P3 level {level:g}", replace(refined(scene, level), **{"solver.degree": 3})
    for level in (-3.0, -2.5, -2.0, -1.5, -1.0, -0.5, -0.25):  # coarser graded meshes (sizes x 8 ... x 2^0.25)
        yield f"graded P2 level {level:g}", refined(scene, level)
    for level in (-3.0, -2.5, -2.0, -1.5, -1.0, 0.0):  # the range of the P2 family and the reference level
        yield f"graded P1 level {level:g}", replace(refined(scene, level), **{"solver.degree": 1})
    # refined along the band contours of a first solve on 4x coarser meshes (its time included)
    for degree, levels in ((2, (-1.5, -1.0, -0.75, -0.5, -0.25, 0.0)), (1, (-2.0, -1.5, -1.0, -0.5, 0.0))):
        for level in levels:
            yield (f"guided P{degree} level {level:g}",
                   replace(refined(scene, level), **{"solver.degree": degree, "mesh.band_guide": "computed"}))


REPEATS = 5  # rounds over the solves shorter than REPEAT_BELOW seconds; each keeps its fastest round
REPEAT_BELOW = 3.0


def scene_rows(name):
    scene = fem_couette.load_scene(HERE.parent / f"demos/scenes/paper_{name}.toml")
    reference_levels = 2 if QUICK else 3
    methods = [(f"graded P2 level {k}", refined(scene, k)) for k in range(reference_levels)] + list(runs(scene))
    best, walls = {}, {}
    # Rounds rather than repeats back to back: the machine's speed drifts by tens of per cent over minutes, and
    # a ratio is only fair when both of its solves were timed in the same windows. The fastest round is kept, as
    # timeit does: noise only adds time.
    for round_ in range(REPEATS):
        for label, s in methods:
            if round_ and best[label][1] >= REPEAT_BELOW:
                continue
            t0 = time.perf_counter()
            sol = fem_couette.solve(s)
            wall = time.perf_counter() - t0
            walls.setdefault(label, []).append(wall)
            if label not in best or wall < best[label][1]:
                best[label] = (sol, wall)
            print(f"{name} {label} (round {round_ + 1}): {sol.dofs} dofs, {wall:.3f} s, "
                  f"omega_p {sol.qoi['precession']:.6f}", flush=True)
    rows = [record(label, name, *best[label], round_walls=walls[label]) for label, _ in methods]
    graded = [best[f"graded P2 level {k}"][0] for k in range(reference_levels)]
    t0 = time.perf_counter()
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        write_solution(graded[-1], Path(tmp) / "out")
    rows[reference_levels - 1]["timings"]["output"] = time.perf_counter() - t0
    del best
    start = replace(scene, **{"mesh.kind": "uniform", "mesh.cells": [36, 24]})
    t0 = time.perf_counter()
    result = adaptive(start, steps=3 if QUICK else 6)
    elapsed = 0.0
    for k, step in enumerate(result.steps):
        elapsed += step.wall_s
        rows.append({"scene": name, "method": f"adaptive P2 step {k}", "dofs": step.dofs, "wall_s": elapsed,
                     "newton_iterations": step.newton_iterations, "estimate": step.estimate,
                     **quantities(step.qoi)})
    print(f"{name} adaptive: {time.perf_counter() - t0:.1f} s", flush=True)

    reference = {}
    for key in ("precession", "surface_centre", "axis_centre", "torque"):
        values = [quantities(s.qoi)[key] for s in graded]
        if any(v is None for v in values):
            continue
        rich = richardson(values)
        reference[key] = {"value": rich["extrapolated"], "asymptotic": rich["asymptotic"],
                          "error": rich["error_extrapolated"] if rich["asymptotic"] else rich["error_finest"]}
    for row in rows:
        for key, ref in reference.items():
            if row.get(key) is not None:
                row[f"{key}_error"] = abs(row[key] - ref["value"])
    return rows, reference


def targets(rows, reference):
    """Per quantity: speed-up to the anchor's error and accuracy gain at the anchor's time; under "together",
    the speed-up of the fastest method that reaches the anchor's error in omega_p and every band centre at once."""
    anchor = next(r for r in rows if r["method"] == ANCHOR)
    out = {}
    keys = [k for k in ("precession", "surface_centre", "axis_centre") if k in reference
            and anchor.get(f"{k}_error") is not None]
    together = [r for r in rows if r["method"] != ANCHOR and not r["method"].startswith("graded P2 level 2")
                and all(r.get(f"{k}_error") is not None and r[f"{k}_error"] <= anchor[f"{k}_error"] for k in keys)]
    best = min(together, key=lambda r: r["wall_s"]) if together else None
    # the same ratio round by round (both solves of a round ran within seconds of each other): its spread is
    # the machine's, which the fastest rounds hide
    rounds = ([a / b for a, b in zip(anchor.get("round_walls", []), best.get("round_walls", []))]
              if best else [])
    out["together"] = {"quantities": keys, "anchor_wall_s": anchor["wall_s"],
                       "speedup": anchor["wall_s"] / best["wall_s"] if best else None,
                       "speedup_method": best["method"] if best else None,
                       "speedup_by_round": rounds}
    for key in reference:
        e0, t0 = anchor.get(f"{key}_error"), anchor["wall_s"]
        others = [r for r in rows if r["method"] != ANCHOR and r.get(f"{key}_error") is not None
                  and not r["method"].startswith("graded P2 level 2")]  # the reference's own finest solve
        faster = [r for r in others if r[f"{key}_error"] <= e0]
        best_fast = min(faster, key=lambda r: r["wall_s"]) if faster else None
        cheaper = [r for r in others if r["wall_s"] <= t0]
        best_acc = min(cheaper, key=lambda r: r[f"{key}_error"]) if cheaper else None
        out[key] = {
            "anchor_error": e0, "anchor_wall_s": t0, "reference_error": reference[key]["error"],
            "speedup": t0 / best_fast["wall_s"] if best_fast else None,
            "speedup_method": best_fast["method"] if best_fast else None,
            "accuracy_gain": e0 / max(best_acc[f"{key}_error"], 1e-300) if best_acc else None,
            "accuracy_method": best_acc["method"] if best_acc else None,
            "accuracy_gain_resolved": (e0 / max(best_acc[f"{key}_error"], reference[key]["error"] or 0, 1e-300)
                                       if best_acc else None),
        }
    return out


def plot(all_rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys(r["scene"] for r in all_rows))
    keys = ["precession", "surface_centre", "axis_centre", "torque"]
    fig, axes = plt.subplots(len(scenes), len(keys), figsize=(13, 3.1 * len(scenes)), squeeze=False)
    for i, scene in enumerate(scenes):
        rows = [r for r in all_rows if r["scene"] == scene]
        families = dict.fromkeys(" ".join(r["method"].split()[:2]) for r in rows)  # e.g. "graded P2"
        for j, key in enumerate(keys):
            ax = axes[i][j]
            for family in families:
                pts = sorted((r["wall_s"], r[f"{key}_error"]) for r in rows
                      if " ".join(r["method"].split()[:2]) == family and r.get(f"{key}_error"))
                if pts:
                    t, e = np.array(pts).T
                    ax.loglog(t, e, "o-", ms=3, label=family)
            anchor = next(r for r in rows if r["method"] == ANCHOR)
            if not any(r.get(f"{key}_error") for r in rows):
                ax.axis("off")  # e.g. no axis band in an open flow
                continue
            if anchor.get(f"{key}_error"):
                ax.loglog([anchor["wall_s"]], [anchor[f"{key}_error"]], "k*", ms=12, label="72x72 P1 (paper)")
            ax.set_title(f"paper_{scene}: {key}", fontsize=9)
            ax.set_xlabel("wall time (s)")
            ax.set_ylabel("|q - q_ref|")
        axes[i][0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(all_rows, summary, references):
    lines = ["# Work-precision on the paper scenes (one run, one machine: compare the ratios; forms compiled beforehand)", "",
             "Reference per scene: graded P2, three meshes halving h, Richardson where asymptotic.", ""]
    for scene, ref in references.items():
        lines.append(f"- paper_{scene}: " + ", ".join(
            f"{k} = {v['value']:.6g} +- {v['error']:.2g}" + ("" if v["asymptotic"] else " (finest, not asymptotic)")
            for k, v in ref.items()))
    lines += ["", "## Targets (ratios within this run)", "",
              "| scene | quantity | 72x72 P1 error | its wall s | reference error | speed-up to its error | by | "
              "error gain at its time | by | gain limited by reference error |", "|" + "---|" * 10]
    for scene, per in summary.items():
        for key, s in per.items():
            if key == "together":
                continue

            def f(x, fmt=".3g"):
                return "-" if x is None else format(x, fmt)
            lines.append(f"| {scene} | {key} | {f(s['anchor_error'])} | {f(s['anchor_wall_s'])} | "
                         f"{f(s['reference_error'])} | {f(s['speedup'])} | {s['speedup_method'] or '-'} | "
                         f"{f(s['accuracy_gain'])} | {s['accuracy_method'] or '-'} | {f(s['accuracy_gain_resolved'])} |")
    lines += ["", "Reaching the 72x72 P1 error in omega_p and every band centre at once (the stricter reading):", ""]
    for scene, per in summary.items():
        t = per["together"]
        by_round = t.get("speedup_by_round") or []
        spread = (f" (round by round {min(by_round):.3g}-{max(by_round):.3g}x, median {np.median(by_round):.3g}x)"
                  if len(by_round) > 1 else "")
        lines.append(f"- {scene} ({', '.join(t['quantities'])}): " + (
            f"{t['speedup']:.3g}x faster, by {t['speedup_method']}{spread}" if t["speedup"] else "no method"))
    lines += ["", (f"Wall times: the fastest of {REPEATS} rounds over all solves under {REPEAT_BELOW:g} s (each round "
                   "runs every method once, so that the anchor and the methods share the machine's slow and fast "
                   "spells; noise only adds time), one run otherwise; the adaptive loop once."), ""]
    lines += ["", "## Every solve", "",
              "| scene | method | dofs | Newton its | wall s | omega_p | err | surface centre | err | axis centre | err "
              "| torque | err |", "|" + "---|" * 13]
    for r in all_rows:
        def g(k, r=r):
            v = r.get(k)
            return "-" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)
        lines.append("| " + " | ".join([r["scene"], r["method"], g("dofs"), g("newton_iterations"), g("wall_s"),
                                        g("precession"), g("precession_error"), g("surface_centre"),
                                        g("surface_centre_error"), g("axis_centre"), g("axis_centre_error"),
                                        g("torque"), g("torque_error")]) + " |")
    lines += ["", "## Cost breakdown of the finest solve (graded P2, finest level) and one factorisation per size",
              "", "| scene | method | dofs | total | mesh | setup (forms, JIT) | residual assembly | Jacobian assembly "
              "| factorisation | substitutions | analysis | output | one numeric LU |", "|" + "---|" * 13]
    for r in all_rows:
        t = r.get("timings")
        if not t:
            continue
        cells = [t.get(k) for k in ("total", "mesh", "setup", "residual_assembly", "jacobian_assembly",
                                    "factorisation", "linear_solve", "analysis", "output", "one_factorisation")]
        lines.append(f"| {r['scene']} | {r['method']} | {r['dofs']} | " + " | ".join(
            "-" if c is None else f"{c:.3g}" for c in cells) + " |")
    return "\n".join(lines) + "\n"


def warm_up():
    """Compile (or load) every form once, so that no timed solve pays for the JIT."""
    scene = fem_couette.load_scene(HERE.parent / "demos/scenes/paper_open.toml")
    for degree in (1, 2, 3):
        fem_couette.solve(replace(scene, **{"mesh.kind": "uniform", "mesh.cells": [12, 12], "solver.degree": degree}))


def main():
    warm_up()
    all_rows, summary, references = [], {}, {}
    for name in ("open", "transition", "closed"):
        rows, reference = scene_rows(name)
        all_rows += rows
        references[name] = reference
        summary[name] = targets(rows, reference)
        print(name, summary[name], flush=True)
    stem = "work_precision_quick" if QUICK else "work_precision"
    write_json(HERE / f"{stem}.json", {"rows": all_rows, "reference": references, "targets": summary})
    (HERE / f"{stem}.md").write_text(markdown(all_rows, summary, references))
    plot(all_rows, HERE / f"{stem}.png")


if __name__ == "__main__":
    main()
