"""Point evaluation of dolfinx Functions at global points, answered identically on every rank."""

from __future__ import annotations

import numpy as np

from ._backend import MPI, dolfinx
from .mesh import affine_maps


class PointSampler:
    """The cells holding a fixed set of points (N x 2, the same on all ranks), found once; calling it with a
    scalar Function on that mesh returns its values there (NaN outside the mesh) on every rank.

    Each rank evaluates the points in its own cells; a point on a process boundary is found by several ranks
    with the same (continuous) value, so the values are summed and divided by the count. Finding the cells
    is what costs (0.45 s of 0.49 s for 15 000 points): the centripetal pressure reuses one sampler.
    """

    def __init__(self, mesh, points: np.ndarray):
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        self.n = len(points)
        self.comm = mesh.comm
        pts = np.zeros((self.n, 3))
        pts[:, :2] = points
        tdim = mesh.topology.dim
        n_local = mesh.topology.index_map(tdim).size_local
        # padded boxes: vertices made by bisection (adaptive meshes) can sit an ulp inside a boundary on
        # which a sampled point lies exactly, and an unpadded box then misses its only cell
        extent = np.ptp(mesh.geometry.x[:, :2], axis=0).max(initial=0.0) if len(mesh.geometry.x) else 0.0
        tree = dolfinx.geometry.bb_tree(mesh, tdim, entities=np.arange(n_local, dtype=np.int32),
                                        padding=1e-12 * extent)
        candidates = dolfinx.geometry.compute_collisions_points(tree, pts)
        pair_point = np.repeat(np.arange(self.n), np.diff(candidates.offsets))
        pair_cell = candidates.array.astype(np.int32)
        # Bounding boxes overlap: keep, per point, the candidate cell it lies deepest in (largest smallest
        # barycentric coordinate; 0 on an edge). dolfinx's compute_colliding_cells also returns cells the
        # point misses by its tolerance, and evaluating there extrapolates, differently on each partition;
        # and its exact distance test was 90 % of the cost of a sampler.
        l1, l2 = _barycentric(mesh, pair_cell, points[:, 0][pair_point], points[:, 1][pair_point])
        depth = np.minimum(np.minimum(l1, l2), 1.0 - l1 - l2)
        inside = depth >= -1e-10
        pair_point, pair_cell, depth = pair_point[inside], pair_cell[inside], depth[inside]
        first = _deepest(pair_point, depth)
        self.found = pair_point[first]
        self.cells = pair_cell[first]
        self.points = pts[self.found]
        self.reference = np.column_stack([l1[inside][first], l2[inside][first]])  # the points in their cells
        self._tables = {}
        count = np.zeros(self.n)
        count[self.found] = 1.0
        self.count = self.comm.allreduce(count, op=MPI.SUM) if self.comm.size > 1 else count

    def __call__(self, u: dolfinx.fem.Function) -> np.ndarray:
        total = np.zeros(self.n)
        if len(self.found):
            total[self.found] = self._evaluate(u)
        if self.comm.size > 1:
            total = self.comm.allreduce(total, op=MPI.SUM)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, total / np.maximum(self.count, 1), np.nan)


    def _evaluate(self, u: dolfinx.fem.Function) -> np.ndarray:
        """u at the found points: sum_k phi_k(X) u_k with the element's basis tabulated once per space at the
        points' reference coordinates X (5x cheaper than Function.eval, which pulls every point back again;
        Lagrange dofmaps carry their permutations, so no transformation is needed)."""
        V = u.function_space
        if V.element.needs_dof_transformations or V.dofmap.index_map_bs != 1:
            return u.eval(self.points, self.cells).reshape(len(self.found), -1)[:, 0]
        if id(V) not in self._tables:
            basis = V.element.basix_element.tabulate(0, self.reference)[0, :, :, 0]
            self._tables[id(V)] = (V, basis, V.dofmap.list[self.cells])
        _, basis, dofs = self._tables[id(V)]
        return np.einsum("pk,pk->p", basis, u.x.array[dofs])


def _barycentric(mesh, cells: np.ndarray, r: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates (l1, l2) of each point (r, z) in its (affine) triangle, the reference coordinates of the
    point; the smallest of l1, l2, 1 - l1 - l2 is >= 0 inside.

    The affine maps are built per cell and gathered per candidate pair as 1-D arrays: a sampling grid has
    ~60 000 pairs on a few hundred cells, and row gathers of 2-D arrays cost 10x more."""
    n_local = mesh.topology.index_map(mesh.topology.dim).size_local
    if len(cells) >= n_local:  # (intp indices gather 2x faster than int32 ones)
        distinct, index = np.arange(n_local), cells.astype(np.intp)
    else:
        distinct, index = np.unique(cells, return_inverse=True)
    a, e1, e2, det = affine_maps(mesh, distinct)
    a0, a1, u0, u1, v0, v1, det = (np.ascontiguousarray(q)[index] for q in (a[:, 0], a[:, 1], e1[:, 0], e1[:, 1],
                                                                         e2[:, 0], e2[:, 1], det))
    p0, p1 = r - a0, z - a1
    return (p0 * v1 - p1 * v0) / det, (u0 * p1 - u1 * p0) / det


def _deepest(point: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Index of the first deepest entry of each run of equal ``point`` (sorted): one cell per point."""
    if not len(point):
        return np.zeros(0, dtype=np.int64)
    starts = np.flatnonzero(np.r_[True, point[1:] != point[:-1]])
    deepest = np.maximum.reduceat(depth, starts)
    candidates = np.flatnonzero(depth == np.repeat(deepest, np.diff(np.r_[starts, len(point)])))
    owner = point[candidates]
    return candidates[np.r_[True, owner[1:] != owner[:-1]]]


def tensor_points(r: np.ndarray, z: np.ndarray) -> np.ndarray:
    rr, zz = np.meshgrid(r, z)
    return np.column_stack([rr.ravel(), zz.ravel()])


def evaluate(u: dolfinx.fem.Function, points: np.ndarray) -> np.ndarray:
    """Values of scalar ``u`` at ``points`` (N x 2, the same on all ranks); NaN outside the mesh."""
    return PointSampler(u.function_space.mesh, points)(u)


def grid(u: dolfinx.fem.Function, r: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Values on the tensor grid r x z, shape (len(z), len(r))."""
    return evaluate(u, tensor_points(r, z)).reshape(len(z), len(r))
