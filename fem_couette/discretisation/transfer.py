"""Fields moved between meshes of the radial section: mesh sequencing, adaptive refinement, warm starts.

The sections [0, R_o] x [0, H] of two scenes differ at most by an affine stretch (a sweep in H or R_o), so the
source field is read at the stretched point, Omega_target(r, z) = Omega_source(r R_o'/R_o, z H'/H): a band
keeps its relative position and the start is good for a neighbouring height as well as for a finer mesh.
"""

from __future__ import annotations

import numpy as np

from fem_couette._backend import MPI, dolfinx


def _extent(mesh) -> np.ndarray:
    x = mesh.geometry.x[:, :2]
    local = x.max(axis=0) if len(x) else np.full(2, -np.inf)
    return np.array([mesh.comm.allreduce(float(v), op=MPI.MAX) for v in local])


def transfer(source: dolfinx.fem.Function, target: dolfinx.fem.Function) -> None:
    """target <- source interpolated across non-matching meshes (parallel-safe), the source section stretched
    onto the target's (both start at r = z = 0). On the same mesh (another degree: the enriched estimate),
    cell by cell: no point search (which cost ~0.2 s of a ~2 s P3 solve on a paper scene's mesh)."""
    V = target.function_space
    mesh = V.mesh
    if mesh is source.function_space.mesh:
        target.interpolate(source)
        target.x.scatter_forward()
        return
    stretch = _extent(mesh) / _extent(source.function_space.mesh)
    source_x = source.function_space.mesh.geometry.x
    original = source_x[:, :2].copy()
    source_x[:, :2] *= stretch  # temporarily: interpolate_nonmatching looks points up in this geometry
    try:
        n_cells = mesh.topology.index_map(mesh.topology.dim).size_local
        cells = np.arange(n_cells, dtype=np.int32)
        data = dolfinx.fem.create_interpolation_data(V, source.function_space, cells, padding=1e-8)
        target.interpolate_nonmatching(source, cells, data)
    finally:
        source_x[:, :2] = original
    target.x.scatter_forward()
