"""Cost of a non-local solve from rest: the pseudo-transient path against the continuations alone, same run.

    python benchmarks/nonlocal_cost.py            # solve what is missing -> benchmarks/nonlocal_cost/
    python benchmarks/nonlocal_cost.py --report   # benchmarks/nonlocal_cost.{md,png} from the stored cases

Each case is one scene of paper/NONLOCAL.md's study (benchmarks/nonlocal_study.py's cases, the same names)
solved three times in one process, in turn: the local mu(I) law on the same mesh (after an untimed solve of it,
the median of LOCAL_REPEATS timed ones: the reference of the cost ratio, issue 17 item 6: target 5x), the
non-local model with solvers.fluidity.PSEUDO_TRANSIENT = False (the continuations in eps and delta alone, as
before) and with it True (the default: pseudo-transient stages, falling back to the continuations where they
fail), both after an untimed non-local solve (``_warmed``), as the local one is timed after an untimed one.
Reported: Newton iterations (a pseudo-transient step is one Jacobian and one factorisation, as a Newton
iteration) and wall time of fem_couette.solve, set-up included, and how far the two non-local flows are apart
(both converged to the same tolerances). Then the three paper scenes as shipped (P2, graded), each solved with
the local law and with the non-local model's fluidity of degree 1 (the default under P2 Omega) and 2
(``paper_cases``).
Resumable: one JSON per case (benchmarks/resumable.py).
"""

from __future__ import annotations

import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import nonlocal_study as study  # benchmarks/nonlocal_study.py
import resumable  # benchmarks/resumable.py
from nonlocal_report import _fmt  # benchmarks/nonlocal_report.py

HERE = Path(__file__).resolve().parent
CASES_DIR = HERE / "nonlocal_cost"
R_S = study.R_S_JOP
TARGET = 5.0  # issue 17, item 6: a non-local solve within 5x the local one


def cases() -> list[dict]:
    """Jop's cell on cells of 2 and 1 grains through the three regimes (H/R_s 0.3-0.8), slow and fast
    drives (reference drive + drive continuation), a larger A, and Fenistein's cell."""
    out = [study.case("cost", "jop", "nonlocal", h=2.0, **{"drive.disc_angular_velocity": 0.16}),
           study.case("cost", "jop", "nonlocal", h=2.0, **{"drive.disc_angular_velocity": 0.016})]
    for height in (0.3, 0.5, 0.65, 0.7, 0.8):
        out.append(study.case("cost", "jop", "nonlocal", **{"geometry.fill_height": round(height * R_S, 6)}))
    out += [study.case("cost", "jop", "nonlocal", **{"drive.disc_angular_velocity": 0.0016}),
            study.case("cost", "jop", "nonlocal", **{"drive.disc_angular_velocity": 3.2,
                                                      "geometry.fill_height": round(0.6 * R_S, 6)}),
            study.case("cost", "jop", "nonlocal", **{"material.nonlocal_amplitude": 1.0}),
            study.case("cost", "fenistein", "nonlocal", **{"geometry.fill_height": 0.02})]
    return out


FLUIDITY_DEGREES = (1, 2)  # of g under P2 Omega: the default (one below Omega's) and the former (Omega's own)


def paper_cases() -> list[dict]:
    """The three paper scenes as shipped (P2 on their graded mesh: 3 d along the band, 8 d far from it, 0.05 d
    at the disc's edge; nonlocal_study.PAPER_SCENES), under the non-local model: issue 17, item 6's "each paper
    scene on its default mesh". Their error-bar refinement (solver.tolerances) is left out: fem_couette.solve
    is one solve."""
    return [{"name": f"{name}_shipped", "kind": "paper", "scene": f"demos/scenes/{name}.toml",
             "changes": {"material.rheology": "nonlocal"}} for name in study.PAPER_SCENES]


def scene(spec: dict):
    """A case's scene: a paper scene as shipped (``paper_cases``, no study group) or a case of paper/NONLOCAL.md's
    study (nonlocal_study's mesh and changes)."""
    import fem_couette

    if "group" not in spec:
        return fem_couette.load_scene(study.ROOT / spec["scene"], spec["changes"])
    return study._load(spec["scene"], spec["changes"])


def _timed(scene):
    import fem_couette
    from fem_couette.errors import ConvergenceError

    t0 = time.perf_counter()
    try:
        sol = fem_couette.solve(scene)
    except ConvergenceError as err:
        return {"converged": False, "wall_s": time.perf_counter() - t0, "diagnosis": str(err)[:300]}
    q = sol.quantities
    return {"converged": True, "wall_s": time.perf_counter() - t0, "newton_iterations": sol.continuation.iterations,
            "stages": [[s.reason, s.iterations] for s in sol.continuation.stages], "dofs": sol.dofs,
            "precession": q.precession, "surface_centre": q.surface_centre, "surface_width": q.surface_width,
            "torque": q.torque, "regime": q.regime}


LOCAL_REPEATS = 3  # timed local solves of a case, their median the ratios' reference
# timed non-local solves of a paper scene by the default path (the rows of issue 17, item 6), their median
NONLOCAL_REPEATS = 3


def _warmed(scene, repeats: int = 1) -> dict:
    """``_timed(scene)`` after an untimed solve of it: a process's first solve of a model also loads (or, after a
    change of the forms, compiles) its kernels, which the local solve is timed without (``_with_local``); the
    median of ``repeats`` timed solves, wall_s_each all of them. Measured with the kernels already on disk:
    paper_open's first and second non-local solves in one process took 3.09 and 3.00 s, its local ones 1.37 and
    0.57 s; after a change of the forms the first solve compiles them too (seconds)."""
    first = _timed(scene)
    if not first["converged"]:
        return first
    runs = [_timed(scene) for _ in range(repeats)]
    times = [r["wall_s"] for r in runs]
    return {**runs[-1], "wall_s": statistics.median(times), "wall_s_each": times}


def _with_local(spec: dict, scene) -> dict:
    """The case's row so far: its spec and the local solve of ``scene``, timed LOCAL_REPEATS times (after an
    untimed one), wall_s their median. One timing of it varied by 30-50 % between two runs an hour apart, where
    the non-local solve's varied by 15 %: the ratio carried the noise of its denominator."""
    from fem_couette.model.scene import replace

    local = replace(scene, **{"material.rheology": "local"})
    _timed(local)  # once untimed: the process's first solve also loads the compiled forms
    runs = [_timed(local) for _ in range(LOCAL_REPEATS)]
    times = [r["wall_s"] for r in runs]
    return {**spec, "local": {**runs[-1], "wall_s": statistics.median(times), "wall_s_each": times}}


def solve_paper_case(spec: dict) -> dict:
    """A paper scene's local solve and its non-local solves by the default path, the fluidity of each degree
    of FLUIDITY_DEGREES, in one process."""
    from fem_couette.model.scene import replace

    paper = scene(spec)
    row = _with_local(spec, paper)
    for degree in FLUIDITY_DEGREES:
        repeats = NONLOCAL_REPEATS if degree == FLUIDITY_DEGREES[0] else 1
        row[f"fluidity_P{degree}"] = _warmed(replace(paper, **{"solver.fluidity_degree": degree}), repeats)
    return row


def solve_case(spec: dict) -> dict:
    """The case's local solve and its two non-local solves (continuations, then pseudo-transient); a paper
    case's, solve_paper_case."""
    from fem_couette.solvers import fluidity

    if spec.get("kind") == "paper":
        return solve_paper_case(spec)
    case = scene(spec)
    row = _with_local(spec, case)
    _timed(case)  # untimed: both paths below share the non-local kernels it loads (``_warmed`` says why)
    for label, flag in (("continuation", False), ("pseudo_transient", True)):
        fluidity.PSEUDO_TRANSIENT = flag
        try:
            row[label] = _timed(case)
        finally:
            fluidity.PSEUDO_TRANSIENT = True
    return row


def run_and_store(spec: dict) -> str:
    row, wall = resumable.store(CASES_DIR, spec["name"], lambda: solve_case(spec))
    summary = " ".join(f"{k} {v.get('newton_iterations', 'failed')}" for k, v in row.items()
                       if isinstance(v, dict) and "converged" in v)  # every solve of the row
    return f"{spec['name']}: {summary} ({wall:.0f} s)"


def all_cases() -> list[dict]:
    return cases() + paper_cases()


def paper_report() -> list[str]:
    """The section of the report on the paper scenes as shipped."""
    rows = resumable.load(paper_cases(), CASES_DIR)
    if not rows:
        return []
    lines = ["", "## The paper scenes on their shipped meshes (P2), from rest", "",
             "Each scene solved in one process, in turn: the local law, then the non-local model by the default "
             "path with its fluidity g of degree 1 (the default under P2 Omega: solver.fluidity_degree = 0) and "
             "of degree 2 (Omega's own, the former default), each after an untimed solve of itself; g P1's wall "
             f"time the median of {NONLOCAL_REPEATS} timed solves (wall_s_each in the record). Ratio: wall time "
             f"over the local solve's (target {TARGET:g}x). Differences: between the two non-local flows, where "
             "both converged.", "",
             "| scene | dofs | Newton local | wall s local | g P1: converged | steps | wall s | ratio | "
             "g P2: converged | steps | wall s | ratio | d omega_p / Omega_0 | d R_c / R_s | d W / R_s | "
             "d torque / torque | diagnosis |", "|" + "---|" * 17]
    within = []
    for row in rows:
        local = row["local"]
        cells = [row["name"], _fmt(local.get("dofs")), _fmt(local.get("newton_iterations")), _fmt(local["wall_s"], 3)]
        for degree in FLUIDITY_DEGREES:
            r = row[f"fluidity_P{degree}"]
            ratio = r["wall_s"] / local["wall_s"] if r["converged"] else None
            if degree == 1:
                within.append(ratio is not None and ratio <= TARGET)
            cells += ["yes" if r["converged"] else "no", _fmt(r.get("newton_iterations")), _fmt(r["wall_s"], 3),
                      _fmt(ratio, 3)]
        a, b = row["fluidity_P1"], row["fluidity_P2"]
        for key, relative in (("precession", False), ("surface_centre", False), ("surface_width", False),
                              ("torque", True)):
            both = a["converged"] and b["converged"] and a.get(key) is not None and b.get(key) is not None
            cells.append(f"{abs(a[key] - b[key]) / (abs(b[key]) if relative else 1.0):.1e}" if both else "-")
        failed = [f"P{d}: {row[f'fluidity_P{d}']['diagnosis'][:120]}" for d in FLUIDITY_DEGREES
                  if not row[f"fluidity_P{d}"]["converged"]]
        cells.append("; ".join(failed) or "-")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"- g of degree 1 (default): {sum(within)} of {len(rows)} scenes converged within {TARGET:g}x "
              "the local solve."]
    spread = _round_off_spread()
    if spread:
        lines.append("- How much of a step count is round-off: the same solves with each of MUMPS's orderings "
                     "(benchmarks/lu_ordering.md, section 3, which changes only the linear solves' round-off) took "
                     + ", ".join(f"{name} {lo}-{hi}" for name, (lo, hi) in spread.items()) + " steps.")
    return lines


def _round_off_spread() -> dict:
    """scene -> (fewest, most) steps of the non-local paper scenes over MUMPS's orderings (lu_ordering.json)."""
    path = HERE / "lu_ordering.json"
    if not path.exists():
        return {}
    steps = json.loads(path.read_text()).get("path_steps", {})
    return {name: (min(r["steps"] for r in rows.values()), max(r["steps"] for r in rows.values()))
            for name, rows in steps.items()}


def report() -> None:
    rows = resumable.load(cases(), CASES_DIR)
    lines = ["# Cost of a non-local solve: pseudo-transient path against the continuations", "",
             "Generated by `python benchmarks/nonlocal_cost.py --report` from benchmarks/nonlocal_cost/ "
             f"({len(rows)} cases; {platform.machine()}, {platform.python_version()}). Each case solved in one "
             "process, in turn: local law, non-local by the continuations alone, non-local by the default path "
             "(solvers.fluidity.converge), both after an untimed non-local solve. Ratio: wall time of the "
             "non-local fem_couette.solve (its own local start included) over the local solve's (the median of "
             f"{LOCAL_REPEATS} timed solves where the record has them, wall_s_each). Target (issue 17, item 6): "
             f"{TARGET:g}x.", "",
             "| case | dofs | Newton local | continuations | pseudo-transient | wall s local | continuations | "
             "pseudo-transient | ratio continuations | ratio pseudo-transient | d omega_p / Omega_0 | "
             "d R_c / R_s | d W / R_s | d torque / torque |", "|" + "---|" * 14]
    ratios = {"continuation": [], "pseudo_transient": []}
    iterations = {"continuation": [], "pseudo_transient": []}
    worst = {"precession": 0.0, "surface_centre": 0.0, "surface_width": 0.0, "torque": 0.0}
    for row in rows:
        local, old, new = row["local"], row["continuation"], row["pseudo_transient"]
        cells = [row["name"], _fmt(new.get("dofs") or old.get("dofs")), _fmt(local.get("newton_iterations"))]
        cells += [_fmt(r.get("newton_iterations")) if r["converged"] else "failed" for r in (old, new)]
        cells += [_fmt(r["wall_s"], 3) for r in (local, old, new)]
        for label, r in (("continuation", old), ("pseudo_transient", new)):
            ratio = r["wall_s"] / local["wall_s"] if r["converged"] and local["converged"] else None
            if ratio is not None:
                ratios[label].append(ratio)
                iterations[label].append(r["newton_iterations"])
            cells.append(_fmt(ratio, 3))
        # omega_p is already in units of the drive, R_c and W in R_s: differences as they are
        for key, scale in (("precession", 1.0), ("surface_centre", 1.0), ("surface_width", 1.0), ("torque", None)):
            if not (old["converged"] and new["converged"]) or old.get(key) is None or new.get(key) is None:
                cells.append("-")
                continue
            a, b = old[key], new[key]
            difference = abs(b - a) / (scale if scale else abs(a))
            worst[key] = max(worst[key], difference)
            cells.append(f"{difference:.1e}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for label, name in (("continuation", "continuations alone"), ("pseudo_transient", "pseudo-transient path")):
        if ratios[label]:
            lines.append(f"- {name}: median ratio {statistics.median(ratios[label]):.3g} (range "
                         f"{min(ratios[label]):.3g} to {max(ratios[label]):.3g}), median "
                         f"{statistics.median(iterations[label]):.0f} Newton iterations, over {len(ratios[label])} "
                         "converged cases.")
    paired = [(row["continuation"]["newton_iterations"], row["pseudo_transient"]["newton_iterations"])
              for row in rows if row["continuation"]["converged"] and row["pseudo_transient"]["converged"]]
    if paired:
        lines.append(f"- Newton iterations, continuations over pseudo-transient: median "
                     f"{statistics.median(a / b for a, b in paired):.3g} (range "
                     f"{min(a / b for a, b in paired):.3g} to {max(a / b for a, b in paired):.3g}).")
    lines.append("- Largest difference between the two non-local flows: "
                 + ", ".join(f"{k} {v:.1e}" for k, v in worst.items())
                 + " (omega_p in Omega_0, R_c and W in R_s, the torque relative).")
    lines += paper_report()
    (HERE / "nonlocal_cost.md").write_text("\n".join(lines) + "\n")

    def draw(ax):
        names = [r["name"].replace("jop_nonlocal_", "").replace("fenistein_nonlocal_", "Fenistein ")
                 .replace("_disc_angular_velocity", " Omega_0=").replace("_fill_height", " H=")
                 .replace("_nonlocal_amplitude", " A=") for r in rows]
        xs = range(len(rows))
        for offset, label, name in ((-0.2, "continuation", "continuations"), (0.2, "pseudo_transient",
                                                                              "pseudo-transient")):
            values = [r[label]["wall_s"] / r["local"]["wall_s"] if r[label]["converged"] else math.nan for r in rows]
            ax.bar([x + offset for x in xs], values, width=0.4, label=name)
        ax.axhline(TARGET, color="k", ls="--", lw=1, label=f"target {TARGET:g}x")
        ax.set_xticks(list(xs), names, rotation=60, fontsize=7, ha="right")
        ax.set_ylabel("wall time / local solve")
        ax.set_yscale("log")
        ax.legend(fontsize=7)

    resumable.savefig(HERE / "nonlocal_cost.png", draw, size=(8, 4.5))
    print(f"wrote {HERE / 'nonlocal_cost.md'}")


if __name__ == "__main__":
    resumable.main(all_cases, CASES_DIR, run_and_store, report, sys.argv)
