"""Point sampling (fem_couette.sampling): exact for the element's own polynomials, equal to Function.eval."""

import numpy as np
import pytest

import fem_couette  # noqa: F401 - imports DOLFINx in the right order
from fem_couette._backend import MPI, dolfinx
from fem_couette.sampling import PointSampler, grid


def _skewed_mesh(n_r=9, n_z=6):
    """A rectangle of triangles with interior vertices moved off the lattice: cells of every orientation."""
    mesh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [np.zeros(2), np.array([1.5, 0.6])], [n_r, n_z],
                                         dolfinx.mesh.CellType.triangle)
    x = mesh.geometry.x
    inner = (x[:, 0] > 1e-9) & (x[:, 0] < 1.5 - 1e-9) & (x[:, 1] > 1e-9) & (x[:, 1] < 0.6 - 1e-9)
    x[inner, 0] += 0.3 * (1.5 / n_r) * np.sin(7 * x[inner, 1] + 3 * x[inner, 0])
    x[inner, 1] += 0.3 * (0.6 / n_z) * np.cos(5 * x[inner, 0])
    return mesh


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_sampling_reproduces_the_elements_polynomials(degree):
    """A polynomial of the element's degree is interpolated exactly, so its samples are the polynomial
    itself, on a 41 x 17 grid that puts points on vertices, edges and the boundary."""
    mesh = _skewed_mesh()
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", degree))
    u = dolfinx.fem.Function(V)

    def poly(x):
        return 0.3 + x[0] - 2 * x[1] + (x[0] * x[1] - 0.7 * x[0] ** 2) * (degree >= 2) + x[1] ** 3 * (degree >= 3)

    u.interpolate(poly)
    r, z = np.linspace(0, 1.5, 41), np.linspace(0, 0.6, 17)
    values = grid(u, r, z)
    rr, zz = np.meshgrid(r, z)
    assert not np.isnan(values).any()
    assert np.max(np.abs(values - poly([rr, zz]))) < 1e-13


def test_sampling_equals_function_eval():
    """A field that is not in the space: the tabulated evaluation agrees with dolfinx's Function.eval."""
    mesh = _skewed_mesh()
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 2))
    u = dolfinx.fem.Function(V)
    u.interpolate(lambda x: np.sin(9 * x[0]) * np.cos(11 * x[1]))
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(0, 1.5, 500), rng.uniform(0, 0.6, 500)])
    sampler = PointSampler(mesh, points)
    reference = np.zeros(len(points))
    reference[sampler.found] = u.eval(sampler.points, sampler.cells)[:, 0]
    assert np.all(sampler.count == 1)
    assert np.max(np.abs(sampler(u) - reference)) < 1e-14
