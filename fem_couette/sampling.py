"""Point evaluation of a dolfinx Function at global points, answered identically on every rank."""

from __future__ import annotations

import numpy as np

from ._backend import MPI, dolfinx


def evaluate(u: dolfinx.fem.Function, points: np.ndarray) -> np.ndarray:
    """Values of scalar ``u`` at ``points`` (N x 2, the same on all ranks); NaN outside the mesh.

    Each rank evaluates the points in its cells; a point on a process boundary is found by several ranks
    with the same (continuous) value, so the values are summed and divided by the count.
    """
    mesh = u.function_space.mesh
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    pts = np.zeros((len(points), 3))
    pts[:, :2] = points
    tdim = mesh.topology.dim
    n_local = mesh.topology.index_map(tdim).size_local
    tree = dolfinx.geometry.bb_tree(mesh, tdim, entities=np.arange(n_local, dtype=np.int32))
    candidates = dolfinx.geometry.compute_collisions_points(tree, pts)
    colliding = dolfinx.geometry.compute_colliding_cells(mesh, candidates, pts)
    counts = np.diff(colliding.offsets)
    found = np.flatnonzero(counts > 0)
    # compute_colliding_cells also returns cells the point misses by its tolerance; evaluating there
    # extrapolates, differently on each partition, so take the nearest cell (distance 0 when inside).
    pair_point = np.repeat(np.arange(len(points)), counts)
    pair_cell = colliding.array.astype(np.int32)
    distance = dolfinx.geometry.squared_distance(mesh, tdim, pair_cell, pts[pair_point]) if len(pair_cell) else []
    best = {}
    for k in np.argsort(distance, kind="stable")[::-1]:
        best[pair_point[k]] = pair_cell[k]
    cells = np.array([best[i] for i in found], dtype=np.int32)
    total = np.zeros(len(points))
    count = np.zeros(len(points))
    if len(found):
        total[found] = u.eval(pts[found], cells).reshape(len(found), -1)[:, 0]
        count[found] = 1.0
    comm = mesh.comm
    total = comm.allreduce(total, op=MPI.SUM) if comm.size > 1 else total
    count = comm.allreduce(count, op=MPI.SUM) if comm.size > 1 else count
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def grid(u: dolfinx.fem.Function, r: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Values on the tensor grid r x z, shape (len(z), len(r))."""
    rr, zz = np.meshgrid(r, z)
    return evaluate(u, np.column_stack([rr.ravel(), zz.ravel()])).reshape(len(z), len(r))
