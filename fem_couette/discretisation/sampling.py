"""Point evaluation of dolfinx Functions at global points, answered identically on every rank."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import Delaunay

from fem_couette._backend import MPI, dolfinx
from fem_couette.discretisation.mesh import affine_maps, geometry_nodes


class PointSampler:
    """The cells holding a fixed set of points (N x 2, the same on all ranks), found once; calling it with a
    scalar Function on that mesh returns its values there (NaN outside the mesh) on every rank.

    Each rank evaluates the points in its own cells; a point on a process boundary is found by several ranks
    with the same (continuous) value, so the values are summed and divided by the count. Finding the cells
    is what costs, so a sampler is built once per point set (the centripetal pressure reuses one).
    """

    def __init__(self, mesh, points: np.ndarray):
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        self.n = len(points)
        self.comm = mesh.comm
        pts = np.zeros((self.n, 3))
        pts[:, :2] = points
        n_local = mesh.topology.index_map(mesh.topology.dim).size_local
        pair_point, pair_cell = _candidates(mesh, points, n_local)
        # A point can lie in several candidate cells (bounding boxes and bins overlap): keep the one it lies
        # deepest in (largest smallest barycentric coordinate; 0 on an edge). dolfinx's compute_colliding_cells
        # also returns cells the point misses by its tolerance, and evaluating there extrapolates, differently
        # on each partition; and its exact distance test was 90 % of the cost of a sampler.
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
        """The values of ``u`` at the points, the same on every rank (NaN beyond the mesh)."""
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


def _candidates(mesh, points: np.ndarray, n_local: int) -> tuple[np.ndarray, np.ndarray]:
    """(point, cell) pairs, sorted by point, where the point lies in the cell's bounding box.

    Points are binned on a uniform grid with about one bin per cell or per point, whichever are more; each
    cell visits the bins its box overlaps. This replaces dolfinx's bounding-box tree and its collision
    search: building the tree alone took 20 ms on the 72 x 72 grid, for every sampler. The boxes are padded
    by 1e-12 of the mesh's size: vertices made by bisection (adaptive meshes) can sit an ulp inside a
    boundary on which a sampled point lies exactly, and an unpadded box then misses its only cell.
    """
    empty = np.zeros(0, dtype=np.int64)
    if not n_local or not len(points):
        return empty, empty.astype(np.int32)
    # 1-D arrays throughout: row gathers of (n, 2) arrays cost several times more
    x = mesh.geometry.x
    nodes = geometry_nodes(mesh)[:n_local]
    box = []
    for axis in (0, 1):
        corner = x[:, axis][nodes]
        box.append((corner.min(axis=1), corner.max(axis=1)))
    pad = 1e-12 * max(hi.max() - lo.min() for lo, hi in box)
    box = [(lo - pad, hi + pad) for lo, hi in box]
    origin = [lo.min() for lo, _ in box]
    extent = [hi.max() - o for (_, hi), o in zip(box, origin)]
    size = math.sqrt(max(extent[0] * extent[1], max(extent) ** 2 * 1e-12) / max(n_local, len(points)))
    shape = [max(math.ceil(e / size), 1) for e in extent]

    def bins(v, axis):  # coordinates -> bin indices along ``axis``, clipped onto the grid
        return np.clip(((v - origin[axis]) / size).astype(np.int64), 0, shape[axis] - 1)

    pr, pz = points[:, 0], points[:, 1]
    within = np.flatnonzero((pr >= origin[0]) & (pr <= origin[0] + extent[0])
                            & (pz >= origin[1]) & (pz <= origin[1] + extent[1]))
    point_bin = bins(pr[within], 0) + shape[0] * bins(pz[within], 1)
    by_bin = within[np.argsort(point_bin, kind="stable")]
    bin_start = np.zeros(shape[0] * shape[1] + 1, dtype=np.int64)
    bin_start[1:] = np.cumsum(np.bincount(point_bin, minlength=shape[0] * shape[1]))

    (r_lo, r_hi), (z_lo, z_hi) = box
    i0, j0 = bins(r_lo, 0), bins(z_lo, 1)
    n_i, n_j = bins(r_hi, 0) - i0 + 1, bins(z_hi, 1) - j0 + 1
    cell, k = _ragged(n_i * n_j)  # each cell's bins, row by row
    width = n_i[cell]
    bin_ = i0[cell] + k % width + shape[0] * (j0[cell] + k // width)
    visit, k = _ragged(bin_start[bin_ + 1] - bin_start[bin_])  # each visited bin's points
    pair_cell, pair_point = cell[visit], by_bin[bin_start[bin_[visit]] + k]
    r, z = pr[pair_point], pz[pair_point]
    in_box = (r >= r_lo[pair_cell]) & (r <= r_hi[pair_cell]) & (z >= z_lo[pair_cell]) & (z <= z_hi[pair_cell])
    pair_point, pair_cell = pair_point[in_box], pair_cell[in_box]
    order = np.argsort(pair_point, kind="stable")  # by point, then by cell
    return pair_point[order], pair_cell[order].astype(np.int32)


def _ragged(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Owner i and position 0 ... counts[i] - 1 of each entry of the concatenation of counts[i] entries."""
    owner = np.repeat(np.arange(len(counts)), counts)
    return owner, np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)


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
    """The points of the grid r x z, r running fastest, as an (n, 2) array."""
    rr, zz = np.meshgrid(r, z)
    return np.column_stack([rr.ravel(), zz.ravel()])


def evaluate(u: dolfinx.fem.Function, points: np.ndarray) -> np.ndarray:
    """Values of scalar ``u`` at ``points`` (N x 2, the same on all ranks); NaN outside the mesh."""
    return PointSampler(u.function_space.mesh, points)(u)


def grid(u: dolfinx.fem.Function, r: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Values on the tensor grid r x z, shape (len(z), len(r))."""
    return evaluate(u, tensor_points(r, z)).reshape(len(z), len(r))


def lagrange_triangulation(u: dolfinx.fem.Function) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The piecewise-linear interpolant of a scalar Lagrange field on its own nodes, the same on every rank:
    node coordinates (n, 2) and values (n,) in global dof order, and triangles (m, 3) of node indices (each
    cell of degree p split into p^2 triangles by the Delaunay triangulation of its reference nodes).

    For P1 this is the field itself; for P2/P3 it is what ParaView draws. It costs O(dofs), where a sampling
    grid of one point per grain costs O(points) whatever the mesh (25 of 100 ms of a 124-dof solve).
    """

    V = u.function_space
    index_map = V.dofmap.index_map
    n_owned = index_map.size_local
    n_cells = V.mesh.topology.index_map(V.mesh.topology.dim).size_local
    reference = V.element.basix_element.points
    sub = Delaunay(reference).simplices if len(reference) > 3 else np.array([[0, 1, 2]])
    local = V.dofmap.list[:n_cells][:, sub].reshape(-1, 3)
    triangles = index_map.local_to_global(local.ravel().astype(np.int32)).reshape(-1, 3)
    owned = np.arange(*index_map.local_range, dtype=np.int64)
    coordinates = V.tabulate_dof_coordinates()[:n_owned, :2]
    values = u.x.array[:n_owned]
    comm = V.mesh.comm
    if comm.size > 1:
        triangles, owned, coordinates, values = (np.concatenate(comm.allgather(a))
                                                 for a in (triangles, owned, coordinates, values))
    points, field = np.empty((index_map.size_global, 2)), np.empty(index_map.size_global)
    points[owned], field[owned] = coordinates, values
    return points, triangles.astype(np.int64), field

