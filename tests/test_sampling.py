"""Point sampling (fem_couette.sampling): exact for the element's own polynomials, equal to Function.eval."""

import numpy as np
import pytest

import fem_couette  # noqa: F401 - imports DOLFINx in the right order
from fem_couette._backend import MPI, dolfinx
from fem_couette.analysis.qoi import band_contours
from fem_couette.discretisation.sampling import PointSampler, grid, lagrange_triangulation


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


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_contour_of_a_linear_field_is_its_exact_level_line(degree):
    """u = 0.3 + r - 2 z is linear in every cell and sub-triangle: the level line u = 1/2 is the segment
    r = 0.2 + 2 z from (0.2, 0) to (1.4, 0.6), one line, found exactly."""
    mesh = _skewed_mesh()
    u = dolfinx.fem.Function(dolfinx.fem.functionspace(mesh, ("Lagrange", degree)))
    u.interpolate(lambda x: 0.3 + x[0] - 2 * x[1])
    lines = band_contours(*lagrange_triangulation(u), 0.5)
    assert len(lines) == 1
    line = lines[0]
    assert np.max(np.abs(line[:, 0] - 0.2 - 2 * line[:, 1])) < 1e-13
    assert np.allclose(line[0], [0.2, 0.0], atol=1e-13) and np.allclose(line[-1], [1.4, 0.6], atol=1e-13)
    assert np.sum(np.hypot(*np.diff(line, axis=0).T)) == pytest.approx(np.hypot(1.2, 0.6), abs=1e-12)


def test_contour_of_a_circle_is_closed_and_converges_at_second_order():
    """u = |x - c|^2, level 0.2^2: one closed line, counter-clockwise from its lowest point, whose distance
    to the circle falls ~4x per halving of h (linear interpolation on the P1 triangles)."""
    errors = []
    for n in (12, 24, 48):
        mesh = _skewed_mesh(n, n // 2)
        u = dolfinx.fem.Function(dolfinx.fem.functionspace(mesh, ("Lagrange", 1)))
        u.interpolate(lambda x: (x[0] - 0.75) ** 2 + (x[1] - 0.3) ** 2)
        lines = band_contours(*lagrange_triangulation(u), 0.04)
        assert len(lines) == 1
        line = lines[0]
        assert np.array_equal(line[0], line[-1])
        assert line[0][1] == line[:, 1].min()
        assert np.sum(line[:-1, 0] * line[1:, 1] - line[1:, 0] * line[:-1, 1]) > 0  # counter-clockwise
        errors.append(np.max(np.abs(np.hypot(line[:, 0] - 0.75, line[:, 1] - 0.3) - 0.2)))
    slopes = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(slopes > 1.7), (errors, slopes)


def test_points_outside_the_mesh_are_nan_and_its_corners_are_found():
    """The bins cover the mesh's padded extent only: points beyond it (and in no cell) give NaN; the corners
    and edges of the section, on the extent's boundary, are found in exactly one cell."""
    mesh = _skewed_mesh()
    u = dolfinx.fem.Function(dolfinx.fem.functionspace(mesh, ("Lagrange", 1)))
    u.interpolate(lambda x: 1.0 + x[0] + x[1])
    outside = np.array([[-0.1, 0.3], [1.6, 0.3], [0.7, -1e-6], [0.7, 0.61], [10.0, 10.0]])
    corners = np.array([[0.0, 0.0], [1.5, 0.0], [1.5, 0.6], [0.0, 0.6], [0.75, 0.0], [1.5, 0.3]])
    sampler = PointSampler(mesh, np.vstack([outside, corners]))
    values = sampler(u)
    assert np.all(np.isnan(values[:len(outside)])) and np.all(sampler.count[:len(outside)] == 0)
    assert np.all(sampler.count[len(outside):] == 1)
    assert np.max(np.abs(values[len(outside):] - (1.0 + corners.sum(axis=1)))) < 1e-14
