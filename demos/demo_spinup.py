# %% [markdown]
# # Spin-up from rest against the steady solve
#
# The paper reached its steady states by integrating the flow in time from rest:
#
#     int phi rho_s r^2 dOmega/dt w r dr dz + int eta r^2 grad(Omega) . grad(w) r dr dz = 0,
#
# the disc started impulsively, variable-step BDF2 until the change rates of Omega and of the torque fall below
# spinup.steady_tolerance. fem-couette's steady Newton solve goes there directly; the two must meet.
#
# Run it as `python demos/demo_spinup.py [--coarse]`.

# %%
import sys
from pathlib import Path

import fem_couette

SCENES = Path(__file__).resolve().parent / "scenes"
COARSE = {"mesh.kind": "uniform", "mesh.cells": [24, 12], "solver.degree": 1, "physics.regularisation_size": 1e-2,
          "physics.centripetal_pressure": False}


def main(coarse: bool = False) -> dict:
    scene = fem_couette.load_scene(SCENES / "paper_open.toml", COARSE if coarse else {})
    transient = fem_couette.spinup(scene)
    steady = fem_couette.solve(scene)
    a, b = transient.solution.quantities, steady.quantities
    print(f"spin-up: {'steady' if transient.steady else 'NOT steady'} at t = {transient.history[-1]['t']:.3g} s "
          f"after {transient.accepted} steps; omega_p {a.precession:.4e} against {b.precession:.4e} (steady), "
          f"surface centre {a.surface_centre:.5f} against {b.surface_centre:.5f} R_s")
    return {"transient": transient, "spinup": a, "steady": b}


# %% [markdown]
# ## Checks
#
# The spin-up becomes steady, and its last state is the steady solution: the band centre to 1e-3 R_s and the
# torque to 1 %, the difference left by the steady tolerance.

# %%
def check(result: dict) -> None:
    assert result["transient"].steady
    a, b = result["spinup"], result["steady"]
    assert abs(a.surface_centre - b.surface_centre) < 1e-3
    assert abs(a.torque - b.torque) < 1e-2 * abs(b.torque)


if __name__ == "__main__":
    check(main(coarse="--coarse" in sys.argv))
