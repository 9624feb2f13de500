"""Manufactured solution for the axisymmetric operator -(1/r) div(eta r^3 grad Omega) = f, smooth given eta.

Omega_exact is a function of r^2 (regular on the axis, where the condition is natural). The measured L2
orders of P1 and P2 must be 2 and 3 within 0.1.
"""

import numpy as np
import pytest

from fem_couette._backend import MPI, dolfinx, ufl
from fem_couette.model import forms as weakform
from fem_couette.solvers.newton import Newton


def exact(x):
    r, z = x[0], x[1]
    return (1 + r**2) * ufl.sin(1.5 * z) + ufl.cos(r**2 * z)


def l2_error(n: int, degree: int) -> float:
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, n, n, dolfinx.mesh.CellType.triangle,
                                           diagonal=dolfinx.mesh.DiagonalType.crossed)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", degree))
    x = ufl.SpatialCoordinate(mesh)
    r = x[0]
    eta = 1 + r**2 * x[1] + 0.5 * x[1] ** 2
    omega_exact = exact(x)
    f = -ufl.div(eta * r**3 * ufl.grad(omega_exact)) / r
    omega, w = dolfinx.fem.Function(V), ufl.TestFunction(V)
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 2 * degree + 4})
    F = weakform.momentum(omega, w, eta, dx) + weakform.source(f, w, dx)
    facets = dolfinx.mesh.locate_entities_boundary(
        mesh, 1, lambda p: np.isclose(p[0], 1) | np.isclose(p[1], 0) | np.isclose(p[1], 1))
    g = dolfinx.fem.Function(V)
    g.interpolate(dolfinx.fem.Expression(omega_exact, V.element.interpolation_points))
    bc = dolfinx.fem.dirichletbc(g, dolfinx.fem.locate_dofs_topological(V, 1, facets))
    stage = Newton(F, omega, [bc], atol=1e-11).solve()
    assert stage.converged, stage
    err = dolfinx.fem.assemble_scalar(dolfinx.fem.form((omega - omega_exact) ** 2 * r * dx))
    return float(np.sqrt(mesh.comm.allreduce(err, op=MPI.SUM)))


@pytest.mark.parametrize("degree, sizes", [(1, (8, 16, 32)), (2, (4, 8, 16))])
def test_l2_order(degree, sizes):
    errors = [l2_error(n, degree) for n in sizes]
    slope = -np.polyfit(np.log(sizes), np.log(errors), 1)[0]
    print(f"P{degree}: L2 errors {errors}, order {slope:.3f}")
    assert abs(slope - (degree + 1)) < 0.1, (errors, slope)
