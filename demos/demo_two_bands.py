# # Two shear bands between the regimes, on a mesh that follows them
#
# At H = 0.722 R_s (the paper's closed scene: R_s = 180 d, H = 130 d) the cell is between the open and the
# closed regime: a lower band runs from the disc edge to the axis, and an upper band from the disc edge to the
# free surface. Between them the top of the pile turns as a rigid body, slower than the disc: the precession
# omega_p = 1 - Omega(0, H) / Omega_0 lies between 0 (open) and 1 (closed).
#
# The graded mesh refines along a band path. By default it is guessed from H / R_s, and here the guess (a dome
# to the axis at 0.7 R_s) misses both bands; `mesh.band_guide = "computed"` takes the band contours of a first
# solve on a 4x coarser mesh instead. The converged value is omega_p = 0.349 +- 0.005
# (benchmarks/work_precision.md); at the scene's sizes the expected guide gives 0.276 and the computed one 0.319.
# Here one mesh's error is partly the luck of the mesh: omega_p is so sensitive to the balance of the two bands
# that 1 % changes of the mesh sizes move it by up to 0.03 (benchmarks/mesh_noise.md).
#
# Run it as `python demos/demo_two_bands.py` or `mpiexec -n 2 python demos/demo_two_bands.py`; pass
# `--coarse` for a quick look.

import sys

import fem_couette
from fem_couette._backend import MPI

changes = {}
if "--coarse" in sys.argv:
    changes = {"mesh.size": 32.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 12.0, "mesh.surface_size": 16.0}

for guide in ("expected", "computed"):
    scene = fem_couette.load_scene("demos/scenes/paper_closed.toml", {**changes, "mesh.band_guide": guide})
    H, Rs = scene.geometry.fill_height, scene.geometry.disc_radius
    sol = fem_couette.solve(scene)
    q = sol.qoi
    # Contours of Omega at the mean of the neighbouring rigid rotations; each runs up from the disc edge.
    lower, upper = q["band_contours"]["lower"], q["band_contours"]["upper"]
    if MPI.COMM_WORLD.rank == 0:
        print(f"{guide} guide: {q['regime']}, omega_p = {q['precession']:.4f}, {sol.dofs} dofs")
        print(f"  lower band meets the axis at z/R_s = {lower['z/R_s'][-1]:.4f} (r/R_s = {lower['r/R_s'][-1]:.2g})")
        print(f"  upper band meets the surface at r/R_s = {upper['r/R_s'][-1]:.4f} "
              f"(z/H = {upper['z/R_s'][-1] * Rs / H:.6f})")

# Fields for ParaView (solution.xdmf), the numbers (results.json) and a picture (omega.png): the guided solve.
fem_couette.write(sol, "runs/demo_two_bands")
