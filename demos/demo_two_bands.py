# %% [markdown]
# # Two shear bands between the regimes, on a mesh that follows them
#
# At H = 0.722 R_s (the paper's closed scene: R_s = 180 d, H = 130 d) the cell is between the open and the
# closed regime: a lower band runs from the disc edge to the axis, and an upper band from the disc edge to the
# free surface. Between them the top of the pile turns as a rigid body, slower than the disc: the precession
# omega_p = 1 - Omega(0, H) / Omega_0 lies between 0 (open) and 1 (closed). The bands are the lines where Omega
# is the mean of the neighbouring rigid rotations, (Omega_0 + Omega_top) / 2 and Omega_top / 2.
#
# The graded mesh refines along a band path. By default it is guessed from H / R_s, and here the guess (a dome
# to the axis at 0.7 R_s) misses both bands; `mesh.band_guide = "computed"` takes the band contours of a first
# solve on a coarser mesh instead. How much that buys, and how sensitive omega_p is here:
# benchmarks/work_precision.md and benchmarks/mesh_noise.md.
#
# Run it as `python demos/demo_two_bands.py [--coarse]` or with `mpiexec -n 2` in front.

# %%
import sys
from pathlib import Path

import fem_couette

SCENES = Path(__file__).resolve().parent / "scenes"
COARSE = {"mesh.size": 32.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 12.0, "mesh.surface_size": 16.0}


def main(coarse: bool = False, out: str | Path = "runs/demo_two_bands") -> dict:
    found = {}
    for guide in ("expected", "computed"):
        scene = fem_couette.load_scene(SCENES / "paper_closed.toml",
                                       {**(COARSE if coarse else {}), "mesh.band_guide": guide})
        sol = fem_couette.solve(scene)
        lower, upper = sol.qoi["band_contours"]["lower"], sol.qoi["band_contours"]["upper"]
        found[guide] = {"quantities": sol.quantities, "lower": lower, "upper": upper,
                        "fill_height": scene.geometry.fill_height / scene.geometry.disc_radius}
        if sol.omega.function_space.mesh.comm.rank == 0:
            print(f"{guide} guide: {sol.quantities.regime}, omega_p = {sol.quantities.precession:.4f}, "
                  f"{sol.dofs} dofs; the lower band meets the axis at z/R_s = {lower['z/R_s'][-1]:.4f}, the "
                  f"upper one the surface at r/R_s = {upper['r/R_s'][-1]:.4f}")
    # Fields for ParaView (solution.xdmf), the numbers (results.json) and a picture (omega.png): the guided solve.
    fem_couette.write(sol, out)
    return {"guides": found, "out": Path(out)}


# %% [markdown]
# ## Checks
#
# With either guide the flow is intermediate, with both bands: the lower one ends on the axis below the
# dome's height (0.7 R_s), the upper one on the free surface inside the disc's radius.

# %%
def check(result: dict) -> None:
    for found in result["guides"].values():
        q = found["quantities"]
        assert q.regime == "intermediate" and 0.03 < q.precession < 0.97
        lower, upper = found["lower"], found["upper"]
        assert abs(lower["r/R_s"][-1]) < 1e-9 and 0 < lower["z/R_s"][-1] < 0.7
        assert abs(upper["z/R_s"][-1] - found["fill_height"]) < 1e-9 and 0 < upper["r/R_s"][-1] < 1


if __name__ == "__main__":
    check(main(coarse="--coarse" in sys.argv))
