# %% [markdown]
# # A mesh-convergence study, with its observed order
#
# The torque T that the disc exerts on the grains is the reaction of its Dirichlet condition,
# T = 2 pi F(Omega_h; w_disc), a functional of the discrete solution. On meshes whose sizes halve from level to
# level, three levels give the observed order p and the Richardson extrapolation
#
#     p = log2(|T_0 - T_1| / |T_1 - T_2|),   T* = T_2 + (T_2 - T_1) / (2^p - 1),
#
# used only where the differences shrink with one sign (fem_couette.convergence). Two element families (P1
# and P2 Lagrange) converge to one limit: the extrapolations of the two, each from its own meshes, must
# lie closer to each other than the finest solves of the two do.
#
# Run it as `python demos/demo_convergence.py [--coarse]`.

# %%
import sys
from pathlib import Path

import fem_couette

SCENES = Path(__file__).resolve().parent / "scenes"
COARSE = {"mesh.size": 16.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 8.0, "mesh.surface_size": 8.0}


def main(coarse: bool = False, out: str | Path = "runs/demo_convergence") -> dict:
    scene = fem_couette.load_scene(SCENES / "paper_open.toml", {**(COARSE if coarse else {}),
                                                               "physics.centripetal_pressure": False})
    study = fem_couette.convergence.run(scene, degrees=(1, 2), levels=3)
    fem_couette.convergence.write(study, out)  # convergence.{json,csv,png}: the errors against dofs
    torque = {d: study.richardson[d]["torque"] for d in (1, 2)}
    finest = {d: [r["torque"] for r in study.rows if r["degree"] == d][-1] for d in (1, 2)}
    for d in (1, 2):
        print(f"P{d}: torque {finest[d]:.6g} N m on the finest mesh, observed order {torque[d]['order']:.2f}, "
              f"extrapolated {torque[d]['extrapolated']:.6g} +- {torque[d]['error_finest']:.1g}")
    return {"richardson": torque, "finest": finest, "out": Path(out)}


# %% [markdown]
# ## Checks
#
# Both sequences are in the asymptotic range with an order above 1, and extrapolation brings the two
# families closer together than their finest solves.

# %%
def check(result: dict) -> None:
    rich, finest = result["richardson"], result["finest"]
    for d in (1, 2):
        assert rich[d]["asymptotic"] and rich[d]["order"] > 1, rich[d]
    assert abs(rich[1]["extrapolated"] - rich[2]["extrapolated"]) < abs(finest[1] - finest[2])
    assert (result["out"] / "convergence.png").exists()


if __name__ == "__main__":
    check(main(coarse="--coarse" in sys.argv))
