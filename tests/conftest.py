import fem_couette

# A coarse but complete paper-like scene: every test that runs the whole pipeline starts from it.
COARSE = {
    "mesh.size": 16.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 8.0, "mesh.surface_size": 8.0,
    "solver.degree": 1,
}


def coarse_scene(**changes):
    """The default scene (R_s = 180 d, R_o = 1.5 R_s, glass beads) on a coarse P1 mesh, with dotted-key changes."""
    return fem_couette.load_scene(None, {**COARSE, **changes})
