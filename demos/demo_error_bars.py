# %% [markdown]
# # Error bars, and a solve that stops at the accuracy asked for
#
# Every quantity q of a solve on a mesh of size h and degree p carries an estimated error in three parts
# (fem_couette.studies.error_bars). By default (solver.error_estimate = "auto"; the local law at p <= 2):
#
#     discretisation  e_h = |q_h - q_h^(p+1)| / (1 - (p/(p+1))^(2 s))  (a warm solve of degree p + 1 on the same
#                                                                       mesh; s = p, at most 1.5 on a no-slip bottom)
#     regularisation  e = eps |dq^(p+1)/deps|                (the tangent of that solve's Newton system)
#     algebraic       e = |q(u - J^-1 F(u)) - q(u)|          (one more Newton correction)
#
# The steps of solve_to_tolerance take the two-level estimate instead, e_h = |q_h - q_2h| / (2^p - 1) from the
# step before (a mesh about twice as coarse), and the tangent of each step's own Newton system in eps.
#
# In the annular shear cell without gravity the local mu(I) law has a closed form (docs/verification.md): the
# wall stress ratio mu_i solves Omega(R_i; mu_i) = the wall's rate, and the torque on the inner cylinder is
# T = 2 pi R_i^2 mu_i P H. So the error bar can be checked against the true error, and
# `fem_couette.solve_to_tolerance` (the command line's `--tolerance torque=...`) must land within the tolerance
# of the exact torque, not only of its own estimate.
#
# Run it as `python demos/demo_error_bars.py [--coarse]`.

# %%
import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

import fem_couette

SCENES = Path(__file__).resolve().parent / "scenes"


def exact_torque(scene) -> float:
    """T = 2 pi R_i^2 mu_i P H, mu_i the root of Omega(R_i; mu_i) = the inner wall's rate, with
    Omega(R_i) = I_0 sqrt(P/rho_s) / (2 d) [(mu_2 - mu_s)/mu_2 ln((mu_2 - mu_s)/(mu_2 - mu_i))
    - mu_s/mu_2 ln(mu_i/mu_s)]."""
    m, g = scene.material, scene.geometry
    pressure = scene.physics.surface_pressure
    prefactor = m.I_0 * math.sqrt(pressure / m.grain_density) / (2 * m.grain_diameter)

    def wall_rate(mu):
        return prefactor * ((m.mu_2 - m.mu_s) / m.mu_2 * np.log((m.mu_2 - m.mu_s) / (m.mu_2 - mu))
                            - m.mu_s / m.mu_2 * np.log(mu / m.mu_s))

    mu_i = brentq(lambda mu: wall_rate(mu) - scene.drive.inner_wall_angular_velocity, m.mu_s * (1 + 1e-12),
                  0.999 * m.mu_2, xtol=1e-15)
    return 2 * math.pi * g.inner_radius**2 * mu_i * pressure * g.fill_height


def main(coarse: bool = False) -> dict:
    cells = 16 if coarse else 32
    scene = fem_couette.load_scene(SCENES / "annular_shear.toml", {"mesh.cells": [cells, 2]})
    exact = exact_torque(scene)
    sol = fem_couette.error_bars(fem_couette.solve(scene))
    bar = sol.error_bars.torque
    print(f"{cells} cells: torque {bar.value:.8g} +- {bar.error:.1g} N m (discretisation {bar.discretisation:.1g}, "
          f"regularisation {bar.regularisation:.1g}, algebraic {bar.algebraic:.1g}); exact {exact:.8g}")
    tolerance = bar.error / 20
    refined = fem_couette.solve_to_tolerance(scene, {"torque": tolerance})
    met = refined.error_bars.torque
    print(f"--tolerance torque={tolerance:.1g}: {refined.tolerance_steps} meshes, {refined.dofs} dofs, torque "
          f"{met.value:.8g} +- {met.error:.1g}; true error {abs(met.value - exact):.1g}")
    return {"exact": exact, "bar": bar, "tolerance": tolerance, "met": met}


# %% [markdown]
# ## Checks
#
# The first solve's error bar is within a factor of 3 of the true error, either way (the criterion
# benchmarks/error_estimates scores over 40 scenes; here 0.81 of it on 32 cells, 1.11 on 16); after
# `solve_to_tolerance` both the estimate and the true error are within the tolerance.

# %%
def check(result: dict) -> None:
    bar, met, exact, tolerance = result["bar"], result["met"], result["exact"], result["tolerance"]
    true = abs(bar.value - exact)
    assert true / 3 <= bar.error <= 3 * true, (bar, exact)
    assert met.error <= tolerance and abs(met.value - exact) <= tolerance, (met, exact, tolerance)


if __name__ == "__main__":
    check(main(coarse="--coarse" in sys.argv))
