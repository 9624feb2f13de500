"""Quadrature degree of the nonlinear forms against the quantities of interest (paper_open, P1 and P2).

    python benchmarks/quadrature.py     # writes benchmarks/quadrature.{json,md}
"""

from pathlib import Path

import fem_couette
from fem_couette.output.files import write_json

HERE = Path(__file__).resolve().parent


def main() -> None:
    rows = []
    for degree in (1, 2):
        for q in (2 * degree, 2 * degree + 2, 2 * degree + 6):
            scene = fem_couette.load_scene(HERE.parent / "demos/scenes/paper_open.toml",
                                           {"solver.degree": degree, "solver.quadrature_degree": q})
            sol = fem_couette.solve(scene)
            rows.append({"degree": degree, "quadrature_degree": q, "dofs": sol.dofs,
                         "precession": sol.qoi["precession"], **{f"surface_{k}": v for k, v in sol.qoi["surface_band"].items()},
                         "torque": sol.qoi["torque"]["reaction"], "jacobian_assembly_s": sol.timings.jacobian_assembly,
                         "newton_total": sol.continuation.iterations})
    write_json(HERE / "quadrature.json", {"scene": "paper_open", "rows": rows})
    keys = list(rows[0])
    lines = ["# Quadrature degree (paper_open)", "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(f"{r[k]:.6g}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |" for r in rows]
    (HERE / "quadrature.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
