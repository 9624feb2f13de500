# %% [markdown]
# # A warm-started sweep in the fill height
#
# A sweep solves a family of scenes, here H/R_s = 0.40, 0.45, ..., 0.60 at 0.16 rad/s. Each case starts Newton
# from its neighbour's converged field, transferred onto its own mesh (the section stretched to the new H), and
# goes straight to the target regularisation; `warm=False` solves every case from rest. The store keeps every
# case (resumable), and sweep.csv / sweep.json list the rows.
#
# The reference is the cold sweep itself: the warm chain must give the same answers (to the solver's
# tolerance) with fewer Newton iterations.
#
# Run it as `python demos/demo_sweep.py [--coarse]`.

# %%
import sys
from pathlib import Path

import fem_couette

SCENES = Path(__file__).resolve().parent / "scenes"
COARSE = {"mesh.size": 16.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 8.0, "mesh.surface_size": 8.0,
          "solver.degree": 1}


def main(coarse: bool = False, out: str | Path = "runs/demo_sweep") -> dict:
    # without the paper scene's tolerances: every case on its own first mesh, so that warm and cold solve the
    # same discrete problems
    scene = fem_couette.load_scene(SCENES / "paper_open.toml", {**(COARSE if coarse else {}), "solver.tolerances": {}})
    vary = [fem_couette.sweep.parse_vary("geometry.fill_height=0.40:0.60:0.05*R_s", scene)]
    rows = {warm: fem_couette.sweep.run(scene, vary, Path(out) / ("warm" if warm else "cold"), warm=warm)
            for warm in (True, False)}
    for row_warm, row_cold in zip(rows[True], rows[False]):
        print(f"H/R_s {row_warm['height_ratio']:.2f}: omega_p {row_warm['precession']:.3e}, surface centre "
              f"{row_warm['surface_centre']:.4f} R_s; Newton iterations {row_warm['newton_iterations']} warm, "
              f"{row_cold['newton_iterations']} cold")
    return rows


# %% [markdown]
# ## Checks
#
# The same quantities warm and cold, and fewer Newton iterations for every warm-started case.

# %%
def check(rows: dict) -> None:
    warm, cold = rows[True], rows[False]
    assert all(r["converged"] for r in warm + cold)
    for w, c in zip(warm, cold):
        assert abs(w["surface_centre"] - c["surface_centre"]) < 1e-5
        assert abs(w["torque"] - c["torque"]) < 1e-6 * abs(c["torque"])
    assert all(w["newton_iterations"] < c["newton_iterations"] for w, c in zip(warm[1:], cold[1:]))


if __name__ == "__main__":
    check(main(coarse="--coarse" in sys.argv))
