# %% [markdown]
# # The Coulomb limit: the narrow band of a rate-independent material
#
# As Omega_0 -> 0 the local mu(I) law tends to Coulomb friction, mu = mu_s, and the band to a surface of zero
# width that minimises the frictional torque (Unger, Torok, Kertesz & Wolf, PRL 2004):
#
#     T = int_band mu_s P r^2 ds,   P = phi rho_s g (H - z) + p_surface,
#
# over paths from the disc edge (R_s, 0) to the free surface (open) or to the axis (closed). In units of
# R_s and phi rho_s g R_s the problem has no parameter but H/R_s, the surcharge and R_o/R_s
# (fem_couette.analysis.coulomb). Its thin-layer limit is a closed form, 1 - r_c/R_s = (H/R_s)^2 / 2.
# With mu(I) >= mu_s, the torque of the finite-element flow can only exceed the minimal Coulomb torque, and it
# approaches it as the rate falls (the band centre too, on meshes fine enough for the narrowing band:
# paper/REPORT.md).
#
# Run it as `python demos/demo_coulomb.py [--coarse]`.

# %%
import sys
from pathlib import Path

import fem_couette
from fem_couette.analysis import coulomb
from fem_couette.model.scene import replace

SCENES = Path(__file__).resolve().parent / "scenes"
COARSE = {"mesh.size": 16.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 8.0, "mesh.surface_size": 8.0,
          "solver.degree": 1}


def main(coarse: bool = False) -> dict:
    thin = 0.05
    shallow = coulomb.selected(thin, 0.0, 1.5)
    band = coulomb.selected(0.5, 0.0, 1.5)
    print(f"Coulomb, H/R_s = {thin}: 1 - r_c/R_s = {1 - shallow.end:.6f} (thin layer: {thin**2 / 2:.6f})")
    print(f"Coulomb, H/R_s = 0.5: {band.branch}, r_c/R_s = {band.end:.5f} +- {band.end_error:.0e}, "
          f"T / (2 pi mu_s P_bottom R_s^3) = {band.torque_ratio:.5f}")
    scene = fem_couette.load_scene(SCENES / "paper_open.toml",
                                   {**(COARSE if coarse else {}), "geometry.fill_height": 0.5 * 0.09,
                                    "physics.centripetal_pressure": False})
    torques = {}
    for rate in (1.0, 0.01):
        q = fem_couette.solve(replace(scene, **{"drive.disc_angular_velocity": rate})).quantities
        torques[rate] = q.torque_normalised
        print(f"FEM at Omega_0 = {rate:g} rad/s: r_c/R_s = {q.surface_centre:.5f}, T / (2 pi mu_s P_bottom R_s^3) "
              f"= {q.torque_normalised:.5f}")
    return {"thin": thin, "shallow": shallow, "band": band, "fem": torques}


# %% [markdown]
# ## Checks
#
# The thin-layer closed form to O((H/R_s)^4), the open branch at H/R_s = 0.5, and the FEM torque above the
# Coulomb torque at both rates, and closer to it at 0.01 rad/s than at 1 rad/s.

# %%
def check(result: dict) -> None:
    thin = result["thin"]
    assert abs((1 - result["shallow"].end) - thin**2 / 2) < thin**4
    band = result["band"]
    assert band.branch == "open"
    fem = result["fem"]
    assert band.torque_ratio < fem[0.01] < fem[1.0]


if __name__ == "__main__":
    check(main(coarse="--coarse" in sys.argv))
