# # The open shear band of a shallow split-bottom cell
#
# A layer of glass beads, H = 0.5 R_s deep, stands on a disc of radius R_s = 180 d turning at
# Omega_0 = 0.16 rad/s. The flow is a wide shear band rising from the disc edge to the free surface
# (the "open" regime of Jop, PRE 2008). Fenistein, van de Meent & van Hecke (PRL 2004) found that the
# band reaches the surface at (R_s - R_c) / R_s = (H / R_s)^(5/2).
#
# Run it as `python demos/demo_open_band.py` or `mpiexec -n 2 python demos/demo_open_band.py`; pass
# `--coarse` for a quick look.

import sys

import fem_couette
from fem_couette._backend import MPI

# The paper's open scene, made shallower with a dotted-key override (any scene key works the same way).
changes = {"geometry.fill_height": 0.5 * 0.09}
if "--coarse" in sys.argv:
    changes |= {"mesh.size": 16.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 8.0, "solver.degree": 1}
scene = fem_couette.load_scene("demos/scenes/paper_open.toml", changes)

# The solve runs the regularisation continuation and raises ConvergenceError rather than return an
# unconverged field.
sol = fem_couette.solve(scene)

# The surface band: the erf fit of Omega(r, H) / Omega_0. Compare its centre with Fenistein's scaling.
ratio = scene.geometry.fill_height / scene.geometry.disc_radius
band = sol.qoi["surface_band"]
fenistein = 1 - ratio**2.5
if MPI.COMM_WORLD.rank == 0:
    print(f"H/R_s = {ratio:.3f}: {sol.qoi['regime']}, omega_p = {sol.qoi['precession']:.2e}")
    print(f"surface band centre r_c/R_s = {band['centre/R_s']:.4f} (Fenistein: {fenistein:.4f}), "
          f"width W/R_s = {band['width/R_s']:.4f}")
    print(f"torque on the disc {sol.qoi['torque']['reaction']:.4g} N m, {sol.dofs} dofs, "
          f"{sol.continuation.iterations} Newton iterations")

# Fields for ParaView (solution.xdmf), the numbers (results.json) and a picture (omega.png).
fem_couette.write(sol, "runs/demo_open_band")
