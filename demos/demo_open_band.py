# %% [markdown]
# # The open shear band of a shallow split-bottom cell
#
# A layer of glass beads, H = 0.5 R_s deep, stands on a disc of radius R_s = 180 d turning at
# Omega_0 = 0.16 rad/s. The steady flow u_theta = r Omega(r, z) of the local mu(I) rheology solves
#
#     int eta r^2 grad(Omega) . grad(w) r dr dz = 0,   eta = mu(I) P / |gamma_dot|,   |gamma_dot| = r |grad Omega|,
#
# with P = phi rho_s g (H - z). It is a wide shear band rising from the disc edge to the free surface: the
# "open" regime of Jop (PRE 2008). Fenistein, van de Meent & van Hecke (PRL 2004) found that the band reaches
# the surface at (R_s - R_c) / R_s = (H / R_s)^(5/2); the local law puts it near that law, not on it.
#
# Run it as `python demos/demo_open_band.py [--coarse]` or with `mpiexec -n 2` in front.

# %%
import sys
from pathlib import Path

import fem_couette
from fem_couette.model.laws import fenistein_centre

SCENES = Path(__file__).resolve().parent / "scenes"
COARSE = {"mesh.size": 16.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 8.0, "solver.degree": 1}


def main(coarse: bool = False, out: str | Path = "runs/demo_open_band") -> dict:
    # The paper's open scene, made shallower with a dotted-key override (any scene key works the same way).
    changes = {"geometry.fill_height": 0.5 * 0.09, **(COARSE if coarse else {})}
    scene = fem_couette.load_scene(SCENES / "paper_open.toml", changes)
    # The solve runs Newton (and, if it must, the regularisation continuation) and raises ConvergenceError
    # rather than return an unconverged field.
    sol = fem_couette.solve(scene)
    q = sol.quantities
    ratio = q.height_ratio
    if sol.omega.function_space.mesh.comm.rank == 0:
        print(f"H/R_s = {ratio:.3f}: {q.regime}, omega_p = {q.precession:.2e}")
        print(f"surface band centre r_c/R_s = {q.surface_centre:.4f} (Fenistein: {fenistein_centre(ratio):.4f}), "
              f"width W/R_s = {q.surface_width:.4f}; torque on the disc {q.torque:.4g} N m")
    # Fields for ParaView (solution.xdmf), the numbers (results.json) and a picture (omega.png).
    fem_couette.write(sol, out)
    return {"quantities": q, "out": Path(out)}


# %% [markdown]
# ## Checks against the references
#
# The regime of the paper, and the experimental law of the band's surface position, within 0.1 R_s.

# %%
def check(result: dict) -> None:
    q = result["quantities"]
    assert q.regime == "open" and q.precession < 0.03
    assert abs(q.surface_centre - fenistein_centre(q.height_ratio)) < 0.1
    assert (result["out"] / "results.json").exists()


if __name__ == "__main__":
    check(main(coarse="--coarse" in sys.argv))
