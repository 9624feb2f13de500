"""Manufactured solution of the coupled non-local system (Omega, g), the weak form of model.forms as it is.

On the unit square (r, z), with P = 1 + z, d = rho_s = b = 1, A d = 0.3, mu_s = 0.3 and a smoothing delta =
0.05 (smooth enough that the orders are asymptotic on these meshes; the physics uses 1e-3):

    -(1/r) div((P / g+) r^3 grad Omega) = f_Omega,
    -(A d)^2 (1/r) div(r grad g) + |mu - mu_s| (g - g_loc(mu, P)) = f_g,   mu = |gamma_dot| / g+,

with f_Omega and f_g computed by UFL from Omega_exact = (1 + r^2) sin(1.5 z) + cos(r^2 z) (regular on the
axis) and g_exact = 1 + cos(pi r) cos(pi z) / 2 (zero normal derivative on every side, the model's natural
condition). Omega is given on r = 1, z = 0, z = 1; the axis is natural. The L2 orders of Omega and g must be
2 (P1) and 3 (P2) within 0.15; with g of degree 1 under P2 Omega (the default pair), both 2.
"""

import math

import basix.ufl
import numpy as np
import pytest

from fem_couette._backend import MPI, dolfinx, ufl
from fem_couette.model import forms as weakform
from fem_couette.model.rheology import Fluidity
from fem_couette.solvers.newton import Newton

MODEL = Fluidity(mu_s=0.3, b=1.0, amplitude=0.3, grain_diameter=1.0, grain_density=1.0, smoothing=0.05)
FLOOR, RATE_FLOOR = 1e-3, 1e-6


def exact(x):
    r, z = x[0], x[1]
    return ((1 + r**2) * ufl.sin(1.5 * z) + ufl.cos(r**2 * z),
            1 + 0.5 * ufl.cos(math.pi * r) * ufl.cos(math.pi * z))


def l2_errors(n: int, degree: int, fluidity_degree: int | None = None) -> tuple[float, float]:
    """L2 errors of Omega (degree) and g (fluidity_degree, else degree) on n x n crossed cells."""
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, n, n, dolfinx.mesh.CellType.triangle,
                                           diagonal=dolfinx.mesh.DiagonalType.crossed)
    element = basix.ufl.element("Lagrange", mesh.basix_cell(), degree)
    g_element = basix.ufl.element("Lagrange", mesh.basix_cell(), fluidity_degree or degree)
    W = dolfinx.fem.functionspace(mesh, basix.ufl.mixed_element([element, g_element]))
    x = ufl.SpatialCoordinate(mesh)
    r = x[0]
    pressure = 1 + x[1]
    omega_exact, g_exact = exact(x)
    eta = pressure / weakform.fluidity_floor_rate(g_exact, FLOOR)
    mu = weakform.fluidity_friction(omega_exact, g_exact, r, FLOOR, RATE_FLOOR)
    f_omega = -ufl.div(eta * r**3 * ufl.grad(omega_exact)) / r
    f_g = (-MODEL.length_squared() * ufl.div(r * ufl.grad(g_exact)) / r
           + MODEL.distance(mu) * (g_exact - MODEL.local_fluidity(mu, pressure, weakform.excess(MODEL, mu))))

    state = dolfinx.fem.Function(W)
    omega, g = ufl.split(state)
    w, q = ufl.TestFunctions(W)
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 2 * degree + 6})
    F = (weakform.fluidity_momentum(omega, g, w, pressure, FLOOR, dx, r) + weakform.source(f_omega, w, dx)
         + weakform.fluidity(omega, g, q, MODEL, pressure, FLOOR, RATE_FLOOR, 1.0, dx, r)
         + weakform.source(f_g, q, dx))
    V, to_omega = W.sub(0).collapse()
    Q, to_g = W.sub(1).collapse()
    boundary = dolfinx.fem.Function(V)
    boundary.interpolate(dolfinx.fem.Expression(omega_exact, V.element.interpolation_points))
    facets = dolfinx.mesh.locate_entities_boundary(
        mesh, 1, lambda p: np.isclose(p[0], 1) | np.isclose(p[1], 0) | np.isclose(p[1], 1))
    bc = dolfinx.fem.dirichletbc(boundary, dolfinx.fem.locate_dofs_topological((W.sub(0), V), 1, facets), W.sub(0))
    start = dolfinx.fem.Function(Q)
    start.interpolate(dolfinx.fem.Expression(g_exact, Q.element.interpolation_points))
    state.x.array[to_omega] = boundary.x.array
    state.x.array[to_g] = 0.8 * start.x.array  # 20 % off: Newton must do the work
    stage = Newton(F, state, [bc], atol=1e-11).solve()
    assert stage.converged, stage
    errors = []
    for part, reference in ((omega, omega_exact), (g, g_exact)):
        err = dolfinx.fem.assemble_scalar(dolfinx.fem.form((part - reference) ** 2 * r * dx))
        errors.append(float(np.sqrt(mesh.comm.allreduce(err, op=MPI.SUM))))
    return tuple(errors)


@pytest.mark.parametrize("degree, sizes", [(1, (8, 16, 32)), (2, (4, 8, 16))])
def test_l2_orders_of_the_coupled_system(degree, sizes):
    errors = np.array([l2_errors(n, degree) for n in sizes])
    for k, name in enumerate(("Omega", "g")):
        slope = -np.polyfit(np.log(sizes), np.log(errors[:, k]), 1)[0]
        print(f"P{degree} {name}: L2 errors {errors[:, k]}, order {slope:.3f}")
        assert abs(slope - (degree + 1)) < 0.15, (name, errors[:, k], slope)


def test_l2_orders_of_a_p1_fluidity_under_p2_omega():
    """The default pair under P2 Omega (solvers.fluidity.fluidity_degree): g of degree 1 converges at its own
    order 2, and so does Omega: the flow sees g through its viscosity eta = P / g+, and an O(h^2) error of a
    coefficient is an O(h^2) error of the solution (P2's own order in H1, one less than its L2 order 3)."""
    sizes = (8, 16, 32)  # on 4 x 4 cells Omega's error is not yet asymptotic (order 2.26 from 4 to 8)
    errors = np.array([l2_errors(n, 2, fluidity_degree=1) for n in sizes])
    for k, (name, order) in enumerate((("Omega", 2), ("g", 2))):
        slope = -np.polyfit(np.log(sizes), np.log(errors[:, k]), 1)[0]
        print(f"P2/P1 {name}: L2 errors {errors[:, k]}, order {slope:.3f}")
        assert abs(slope - order) < 0.15, (name, errors[:, k], slope)
