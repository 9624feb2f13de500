"""Numerical-stability suite: hard scenes, each solved from rest (Omega = 0 inside), as a table.

    python benchmarks/hard_cases.py [--quick] [--big] [--fresh] [--skip TEXT] [--only TEXT]
    # -> benchmarks/hard_cases.{json,md}

Every case converges or is listed with its diagnosis; nothing is hidden.
"""

import sys
from pathlib import Path

import numpy as np

import fem_couette
from fem_couette.output.files import write_json
from fem_couette.studies.cases import write_table

HERE = Path(__file__).resolve().parent
R_S = 0.09


def cases(quick: bool = False):
    out = []
    heights = np.round(np.arange(0.68, 0.7401, 0.002), 3) if not quick else [0.68, 0.70, 0.72, 0.74]
    for omega0 in (0.16, 3.2):
        for ratio in heights:
            out.append((f"transition H/R_s={ratio:.3f} Omega_0={omega0}",
                        {"geometry.fill_height": float(ratio) * R_S, "drive.disc_angular_velocity": omega0}))
    for centripetal in (False, True):
        for omega0 in (1e-3, 1e-2, 0.16, 1.0, 3.2, 10.0):
            out.append((f"rate Omega_0={omega0:g} centripetal={centripetal}",
                        {"geometry.fill_height": 0.5 * R_S, "drive.disc_angular_velocity": omega0,
                         "physics.centripetal_pressure": centripetal}))
    for eps in (1e-2, 1e-6, 1e-9):
        out.append((f"regularisation {eps:g} Omega_0", {"physics.regularisation_size": eps}))
    out.append(("papanastasiou 1e-4", {"physics.regularisation": "papanastasiou"}))
    for degree in (1, 3):
        out.append((f"degree P{degree}", {"solver.degree": degree}))
    for scale in ([0.5, 0.25] if quick else [0.5, 0.25, 0.125]):
        out.append((f"mesh sizes x{scale}", {f"mesh.{k}": v * scale for k, v in
                                             (("size", 8.0), ("disc_edge_size", 0.5), ("band_size", 3.0),
                                              ("surface_size", 4.0))}))
    for grains in (45, 2000):
        rs = grains * 0.5e-3
        grow = (grains / 180) ** (2 / 3)  # band width ~ d^(1/3) H^(2/3): coarser in d for a larger cell
        out.append((f"disc radius {grains} d", {
            "geometry.disc_radius": rs, "geometry.outer_radius": 1.5 * rs, "geometry.fill_height": 0.5 * rs,
            **{f"mesh.{k}": v * grow for k, v in (("size", 8.0), ("band_size", 3.0), ("surface_size", 4.0),
                                                   ("disc_edge_zone", 15.0), ("band_zone", 15.0))}}))
    for ratio in (0.1, 1.5):
        out.append((f"H/R_s={ratio}", {"geometry.fill_height": ratio * R_S}))
    out.append(("wall close: R_o = 1.05 R_s", {"geometry.outer_radius": 1.05 * R_S}))
    out.append(("thin surface layer resolved (0.5 d)", {"mesh.surface_size": 0.5, "mesh.surface_zone": 3.0}))
    if "--big" in sys.argv:  # >= 1e6 dofs: P2 on the mesh x0.075 (~1.1e6 dofs, ~4 GB; tens of minutes)
        out.append(("P2 mesh sizes x0.075 (~1.1e6 dofs)", {f"mesh.{k}": v * 0.075 for k, v in (
            ("size", 8.0), ("disc_edge_size", 0.5), ("band_size", 3.0), ("surface_size", 4.0))}))
    return out


KEYS = ["case", "converged", "dofs", "newton_iterations", "stages", "failed_stages", "wall_s", "final_residual",
        "final_reason", "precession", "regime", "surface_centre", "surface_width", "axis_centre", "torque",
        "max_rss_mb", "diagnosis"]


def main() -> None:
    """Resumable: each finished case is written at once; a rerun skips the cases already in the table."""
    import json

    from fem_couette.model.scene import replace
    from fem_couette.studies.cases import run_case

    quick = "--quick" in sys.argv
    base = fem_couette.load_scene(HERE.parent / "demos/scenes/paper_transition.toml")
    name = "hard_cases_quick" if quick else "hard_cases"
    path = HERE / f"{name}.json"
    rows = json.loads(path.read_text())["rows"] if path.exists() and "--fresh" not in sys.argv else []
    done = {r["case"] for r in rows}
    skip = [sys.argv[i + 1] for i, a in enumerate(sys.argv[:-1]) if a == "--skip"]
    only = [sys.argv[i + 1] for i, a in enumerate(sys.argv[:-1]) if a == "--only"]
    suite = cases(quick)
    order = {label: k for k, (label, _) in enumerate(suite)}
    for label, changes in suite:
        if label in done or any(text in label for text in skip) or (only and not any(t in label for t in only)):
            continue
        row = run_case(replace(base, **changes), label, changes)
        rows.append(row)
        rows.sort(key=lambda r: order.get(r["case"], len(order)))  # the suite's order, however it was resumed
        print(f"{label}: {'ok' if row['converged'] else 'FAILED'} in {row['wall_s']:.1f} s", flush=True)
        write_json(path, {"base": "demos/scenes/paper_transition.toml", "rows": rows})
        write_table(rows, KEYS, HERE / f"{name}.md",
                    "Hard cases (base: paper_transition, P2, graded mesh, from rest; max_rss_mb is the peak of "
                    "the process so far)")


if __name__ == "__main__":
    main()
