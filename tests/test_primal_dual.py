"""The dual variable of primal-dual Newton (fem_couette.primal_dual), evaluated with NumPy, against the same
formulas compiled by FFCx as dolfinx Expressions at the quadrature points."""

import numpy as np
import pytest

import fem_couette  # noqa: F401 - imports DOLFINx in the right order
from fem_couette._backend import MPI, dolfinx, ufl
from fem_couette.solvers.primal_dual import DualDirection


def _skewed_mesh():
    mesh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [np.zeros(2), np.array([0.135, 0.06])], [7, 5],
                                         dolfinx.mesh.CellType.triangle)
    x = mesh.geometry.x
    inner = (x[:, 0] > 1e-9) & (x[:, 0] < 0.135 - 1e-9) & (x[:, 1] > 1e-9) & (x[:, 1] < 0.06 - 1e-9)
    x[inner, 0] += 0.004 * np.sin(90 * x[inner, 1])
    x[inner, 1] += 0.002 * np.cos(70 * x[inner, 0])
    return mesh


def _expression(expr, dual):
    values = dolfinx.fem.Function(dual.direction.function_space)
    values.interpolate(dolfinx.fem.Expression(expr, dual.direction.function_space.element.interpolation_points))
    lam = values.x.array.reshape(-1, 2)
    lam /= np.maximum(1.0, np.linalg.norm(lam, axis=1))[:, None]
    return values.x.array


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_dual_update_equals_the_compiled_formulas(degree):
    """start(resume=True): lambda = g/s; advance: P_1[g/s + (dg - lambda (g.dg)/s)/s], g = r grad(Omega)."""
    mesh = _skewed_mesh()
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", degree))
    omega = dolfinx.fem.Function(V)
    eps = dolfinx.fem.Constant(mesh, 0.3)
    dual = DualDirection(omega, 0.38, 1.0, eps, 3 * degree)
    first, second = dolfinx.fem.Function(V), dolfinx.fem.Function(V)
    first.interpolate(lambda x: np.sin(40 * x[0]) * np.cos(60 * x[1]))
    second.interpolate(lambda x: np.sin(40 * x[0]) * np.cos(60 * x[1]) + 3 * x[0] * x[1] - 20 * x[0] ** 2)

    r = ufl.SpatialCoordinate(mesh)[0]
    g, g_next = r * ufl.grad(first), r * ufl.grad(second)
    s = ufl.sqrt(ufl.inner(g, g) + eps**2)
    dual.start(first.x.petsc_vec, resume=True)
    expected = _expression(g / s, dual)
    assert np.max(np.abs(dual.direction.x.array - expected)) < 1e-13
    assert np.max(np.abs(expected)) > 0.1  # a field that reaches the bound |lambda| <= 1 somewhere

    previous = dolfinx.fem.Function(dual.direction.function_space)
    previous.x.array[:] = dual.direction.x.array
    dual.advance(second.x.petsc_vec)
    dg = g_next - g
    expected = _expression(g / s + (dg - previous * ufl.inner(g, dg) / s) / s, dual)
    assert np.max(np.abs(dual.direction.x.array - expected)) < 1e-12
    assert np.max(np.linalg.norm(dual.direction.x.array.reshape(-1, 2), axis=1)) <= 1 + 1e-15

    dual.start(first.x.petsc_vec, resume=False)  # the lagged-viscosity start
    assert not dual.direction.x.array.any()
