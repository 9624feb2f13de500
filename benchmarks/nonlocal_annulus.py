"""The non-local fluidity model in annular shear: accuracy against the 1D reference, cost against the local
solve, and the width of the zone against the drive rate for both models.

    python benchmarks/nonlocal_annulus.py      # -> benchmarks/nonlocal_annulus.{json,md}

Scene: demos/scenes/annular_shear.toml (Henann & Kamrin's geometry: R_i 60 mm, R_o 80 mm, d 1 mm, P 100 Pa, no
gravity, frictionless bottom) with material.rheology = "nonlocal". Reference: analysis.annular (finite volumes
in r, 20001 nodes). The non-local wall time includes its local start, which is also timed alone in the same
run: the ratio is the cost of the model. Width: r(Omega = Omega_i / 10) - R_i, fitted as W ~ rate^b over
two decades of the wall's rate (analysis.fits.power_law, the error bar from the scatter).
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import numpy as np

import fem_couette
from fem_couette.analysis.annular import nonlocal_annulus
from fem_couette.analysis.fits import power_law
from fem_couette.discretisation.sampling import evaluate
from fem_couette.model.rheology import Fluidity, local_slope
from fem_couette.model.scene import replace
from fem_couette.output.files import write_json

HERE = Path(__file__).resolve().parent
SCENE = fem_couette.load_scene(HERE.parent / "demos" / "scenes" / "annular_shear.toml",
                               {"material.rheology": "nonlocal"})
RATES = (0.01, 0.0316, 0.1, 0.316, 1.0)  # times the scene's wall rate, 10^-3 sqrt(P / rho_s) / R_i


def reference(scene):
    m, g = scene.material, scene.geometry
    return nonlocal_annulus(g.inner_radius, g.outer_radius, g.fill_height, scene.physics.surface_pressure,
                            m.grain_diameter, m.grain_density, m.mu_s, local_slope(m), m.nonlocal_amplitude,
                            scene.drive.inner_wall_angular_velocity, smoothing=Fluidity.from_scene(scene).smoothing)


def timed(scene):
    t0 = time.perf_counter()
    sol = fem_couette.solve(scene)
    return sol, time.perf_counter() - t0


def profile(sol, r):
    g = sol.scene.geometry
    return evaluate(sol.omega, np.column_stack([r, np.full_like(r, 0.5 * g.fill_height)]))


# (Omega's degree, g's: solver.fluidity_degree, 0 = the default, one below Omega's under P2)
DEGREES = ((1, 0), (2, 0), (2, 2))


def accuracy() -> list[dict]:
    ref = reference(SCENE)
    r = np.linspace(SCENE.geometry.inner_radius, SCENE.geometry.outer_radius, 2001)
    rows = []
    for degree, fluidity_degree in DEGREES:
        for n in (25, 50, 100, 200):
            # no error bars: their parts computed in the solve (the local law's tangent, by central differences
            # of fitted quantities) took 70 % of the local solve's time here, and the ratio is the model's cost
            scene = replace(SCENE, **{"solver.degree": degree, "solver.fluidity_degree": fluidity_degree,
                                      "mesh.cells": [n, 2], "solver.error_bars": False})
            sol, wall = timed(scene)
            _, local_wall = timed(replace(scene, **{"material.rheology": "local"}))
            g = evaluate(sol.fields["fluidity"], np.column_stack([r, np.full_like(r, 0.5 * scene.geometry.fill_height)]))
            rows.append({"degree": degree, "fluidity_degree": sol.fields["fluidity"].function_space.ufl_element().degree,
                         "cells": n, "dofs": sol.dofs,
                         "omega_error": float(np.max(np.abs(profile(sol, r) - np.interp(r, ref.r, ref.omega)))
                                              / ref.omega[0]),
                         "fluidity_error": float(np.max(np.abs(g - np.interp(r, ref.r, ref.fluidity)))
                                                 / ref.fluidity.max()),
                         "torque_error": sol.quantities.torque / ref.torque - 1,
                         "newton_iterations": sol.continuation.iterations,
                         "local_newton_iterations": sol.qoi["local"]["newton_iterations"],
                         "wall_s": wall, "local_wall_s": local_wall, "cost_ratio": wall / local_wall})
    return rows


def widths() -> dict:
    scene0 = replace(SCENE, **{"solver.degree": 2, "mesh.cells": [200, 2]})
    g = scene0.geometry
    r = np.linspace(g.inner_radius, g.outer_radius, 4001)
    out = {}
    for rheology in ("local", "nonlocal"):
        rows = []
        for factor in RATES:
            rate = factor * scene0.drive.inner_wall_angular_velocity
            scene = replace(scene0, **{"material.rheology": rheology, "drive.inner_wall_angular_velocity": rate})
            sol, _ = timed(scene)
            normalised = profile(sol, r) / rate
            rows.append({"rate/scene": factor, "width_m": float(r[np.argmax(normalised < 0.1)] - g.inner_radius)})
        fit = power_law([row["rate/scene"] for row in rows], [row["width_m"] for row in rows])
        out[rheology] = {"rows": rows, "exponent": fit.exponent, "error": fit.exponent_error}
    return out


def markdown(result: dict) -> str:
    lines = ["# Non-local fluidity model, annular shear (generated by benchmarks/nonlocal_annulus.py)", "",
             "Errors against the independent 1D solution (analysis.annular); wall times in seconds on one machine, "
             "the local solve timed alone in the same run.", "",
             "| P (Omega) | P (g) | cells across | dofs | max Omega error / Omega_i | max g error / max g | torque error "
             "| Newton (non-local) | Newton (local) | wall s | local wall s | cost ratio |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in result["accuracy"]:
        lines.append(f"| {row['degree']} | {row.get('fluidity_degree', row['degree'])} | {row['cells']} | {row['dofs']} | "
                     f"{row['omega_error']:.2e} | "
                     f"{row['fluidity_error']:.2e} | {row['torque_error']:.1e} | {row['newton_iterations']} | "
                     f"{row['local_newton_iterations']} | {row['wall_s']:.2f} | {row['local_wall_s']:.2f} | "
                     f"{row['cost_ratio']:.1f} |")
    lines += ["", "Width r(Omega = Omega_i/10) - R_i against the wall's rate (P2, 200 cells across: 0.1 mm = d/10).", "",
              "| rate / scene's | local width (mm) | non-local width (mm) |", "|---|---|---|"]
    w = result["widths"]
    for a, b in zip(w["local"]["rows"], w["nonlocal"]["rows"]):
        lines.append(f"| {a['rate/scene']:g} | {1e3 * a['width_m']:.3f} | {1e3 * b['width_m']:.3f} |")
    lines += ["", f"Fitted W ~ rate^b: local b = {w['local']['exponent']:.3f} +- {w['local']['error']:.3f}, "
              f"non-local b = {w['nonlocal']['exponent']:.3f} +- {w['nonlocal']['error']:.3f}. The local band is "
              "narrower than the mesh's resolution at the lowest rates (its width is then the mesh's, not the "
              "model's).", ""]
    return "\n".join(lines)


def main() -> None:
    t0 = time.perf_counter()
    result = {"machine": {"python": sys.version.split()[0], "platform": platform.platform()},
              "accuracy": accuracy(), "widths": widths()}
    result["wall_s"] = time.perf_counter() - t0
    write_json(HERE / "nonlocal_annulus.json", result)
    (HERE / "nonlocal_annulus.md").write_text(markdown(result))
    print((HERE / "nonlocal_annulus.md").read_text())


if __name__ == "__main__":
    main()
