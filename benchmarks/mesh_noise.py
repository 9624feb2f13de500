"""How much of a cheap solve's error is the luck of its mesh: errors over neighbouring meshes of one method.

    python benchmarks/mesh_noise.py   # -> benchmarks/mesh_noise.{json,md}  (needs work_precision.json)

For each paper scene, graded P2 at sizes x 2^-level (level -1.75 ... -0.5 in quarter steps), its band guide
either expected or computed (guide_coarsening 3, 4 or 5). A method whose error were a smooth function of h
would give errors ordered by level; the spread between neighbours, and between guides from first solves only a
little different, is the part of one solve's error that no ranking of methods should be built on.
Errors against work_precision.json's reference (graded P2, three levels, Richardson); the anchor is its
uniform P1 72 x 72 solve. anchor / median is the accuracy gain a user can expect from one of these meshes,
where work_precision's "error gain at its time" is the best of its solves. Wall times are this run's (the
anchor's are work_precision's): compare the errors, not the times, across the two.
"""

import json
from pathlib import Path

import numpy as np

import fem_couette
from fem_couette.model.scene import replace
from fem_couette.output.files import write_json
from fem_couette.studies.convergence import refined

HERE = Path(__file__).resolve().parent
LEVELS = (-1.75, -1.5, -1.25, -1.0, -0.75, -0.5)
GUIDES = (("expected", 4.0), ("computed", 3.0), ("computed", 4.0), ("computed", 5.0))
KEYS = ("precession", "surface_centre", "axis_centre")  # of analysis.quantities.Quantities


def main():
    data = json.loads((HERE / "work_precision.json").read_text())
    rows, summary = [], {}
    for name in ("open", "transition", "closed"):
        scene = fem_couette.load_scene(HERE.parent / f"demos/scenes/paper_{name}.toml")
        reference = data["reference"][name]
        anchor = next(r for r in data["rows"] if r["scene"] == name and r["method"] == "uniform P1 72x72")
        keys = [k for k in KEYS if k in reference and anchor.get(f"{k}_error") is not None]
        for level in LEVELS:
            for guide, coarsening in GUIDES:
                sol = fem_couette.solve(replace(refined(scene, level), **{
                    "mesh.band_guide": guide, "mesh.guide_coarsening": coarsening}))
                row = {"scene": name, "level": level, "guide": guide, "coarsening": coarsening,
                       "dofs": sol.dofs, "wall_s": sol.timings.total}
                for k in keys:
                    row[f"{k}_error"] = abs(getattr(sol.quantities, k) - reference[k]["value"])
                rows.append(row)
                print(name, level, guide, coarsening, sol.dofs, {k: f"{row[f'{k}_error']:.4f}" for k in keys},
                      flush=True)
        summary[name] = {}
        for family in ("expected", "computed"):
            mine = [r for r in rows if r["scene"] == name and r["guide"] == family]
            summary[name][family] = {k: {
                "anchor_error": anchor[f"{k}_error"],
                "median": float(np.median([r[f"{k}_error"] for r in mine])),
                "min": min(r[f"{k}_error"] for r in mine), "max": max(r[f"{k}_error"] for r in mine),
                "at_most_a_tenth_of_the_anchor": sum(r[f"{k}_error"] <= 0.1 * anchor[f"{k}_error"] for r in mine),
                "solves": len(mine)} for k in keys}
    write_json(HERE / "mesh_noise.json", {"rows": rows, "summary": summary})
    (HERE / "mesh_noise.md").write_text(markdown(rows, summary))


def markdown(rows, summary):
    intro = (f"Levels {', '.join(f'{x:g}' for x in LEVELS)} (sizes x 2^-level); band guide expected, or computed "
             "from a first solve 3, 4 or 5 times coarser. Errors against work_precision.json's reference.")
    header = ("| scene | guide | quantity | anchor (72x72 P1) error | median | min | max | anchor / median "
              "| solves <= anchor / 10 |")
    lines = ["# Mesh noise: errors of graded P2 over neighbouring meshes (one run)", "", intro, "", header,
             "|" + "---|" * 9]
    for name, families in summary.items():
        for family, per in families.items():
            for k, s in per.items():
                lines.append(f"| {name} | {family} | {k} | {s['anchor_error']:.3g} | {s['median']:.3g} | "
                             f"{s['min']:.3g} | {s['max']:.3g} | {s['anchor_error'] / s['median']:.3g} | "
                             f"{s['at_most_a_tenth_of_the_anchor']} of {s['solves']} |")
    header = ("| scene | level | guide | coarsening | dofs | wall s | omega_p err | surface centre err "
              "| axis centre err |")
    lines += ["", "## Every solve", "", header, "|" + "---|" * 9]

    def g(row, k):
        v = row.get(k)
        return "-" if v is None else f"{v:.3g}"
    for r in rows:
        lines.append(f"| {r['scene']} | {r['level']:g} | {r['guide']} | {r['coarsening']:g} | {r['dofs']} | "
                     f"{r['wall_s']:.3g} | {g(r, 'precession_error')} | {g(r, 'surface_centre_error')} | "
                     f"{g(r, 'axis_centre_error')} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
