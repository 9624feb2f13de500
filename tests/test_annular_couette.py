"""Annular (cylindrical) Couette flow of the local mu(I) law, no gravity, uniform pressure.

Torque balance gives mu(r) = mu_i (R_i / r)^2; the grains flow where mu > mu_s, i.e. r < r_c = R_i sqrt(mu_i /
mu_s), and r |dOmega/dr| = I(mu) sqrt(P / rho_s) / d with I(mu) = I_0 (mu - mu_s) / (mu_2 - mu). Integrating,

  Omega(r) = I_0 sqrt(P/rho_s) / (2 d) [ (mu_2 - mu_s)/mu_2 ln((mu_2 - mu_s)/(mu_2 - mu)) - mu_s/mu_2 ln(mu/mu_s) ]

for r < r_c and 0 beyond. The inner cylinder is driven at Omega(R_i); the solver must return this profile,
this band edge and the torque 2 pi R_i^2 mu_i P per unit height.
"""

import math

import numpy as np
import pytest

from fem_couette._backend import MPI, PETSc, dolfinx, ufl
from fem_couette.discretisation.sampling import evaluate
from fem_couette.model import forms as weakform
from fem_couette.model.rheology import MuI
from fem_couette.solvers.newton import Newton, continuation

LAW = MuI(mu_s=0.38186, mu_2=0.64346, I_0=0.279, grain_diameter=0.5e-3, grain_density=2450.0)
R_I, MU_I, PRESSURE, HEIGHT = 0.05, 0.5, 1000.0, 0.005
R_C = R_I * math.sqrt(MU_I / LAW.mu_s)
R_O = 1.5 * R_I


def exact_omega(r):
    mu = np.minimum(MU_I * (R_I / r) ** 2, MU_I)
    m2, ms = LAW.mu_2, LAW.mu_s
    prefactor = LAW.I_0 * math.sqrt(PRESSURE / LAW.grain_density) / (2 * LAW.grain_diameter)
    value = prefactor * ((m2 - ms) / m2 * np.log((m2 - ms) / (m2 - mu)) - ms / m2 * np.log(mu / ms))
    return np.where(r < R_C, value, 0.0)


OMEGA_I = float(exact_omega(np.array([R_I]))[0])


def solve_annulus(n_r: int, degree: int, eps_rel: float):
    mesh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [np.array([R_I, 0.0]), np.array([R_O, HEIGHT])],
                                         [n_r, 2], dolfinx.mesh.CellType.triangle)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", degree))
    omega, w = dolfinx.fem.Function(V, name="Omega"), ufl.TestFunction(V)
    inner = dolfinx.mesh.locate_entities_boundary(mesh, 1, lambda x: np.isclose(x[0], R_I))
    outer = dolfinx.mesh.locate_entities_boundary(mesh, 1, lambda x: np.isclose(x[0], R_O))
    inner_dofs = dolfinx.fem.locate_dofs_topological(V, 1, inner)
    bcs = [dolfinx.fem.dirichletbc(PETSc.ScalarType(OMEGA_I), inner_dofs, V),
           dolfinx.fem.dirichletbc(PETSc.ScalarType(0.0), dolfinx.fem.locate_dofs_topological(V, 1, outer), V)]
    eps = dolfinx.fem.Constant(mesh, PETSc.ScalarType(OMEGA_I))
    eta = weakform.Viscosity(LAW, "sqrt", eps)(omega, PRESSURE)
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 2 * degree})
    F = weakform.momentum(omega, w, eta, dx)
    torque_scale = MU_I * PRESSURE * R_I**2 * HEIGHT
    newton = Newton(F, omega, bcs, atol=1e-11 * torque_scale)
    result = continuation(newton, eps, OMEGA_I, eps_rel * OMEGA_I, 0.1)
    assert result.stages[-1].converged
    indicator = dolfinx.fem.Function(V)
    indicator.x.array[inner_dofs] = 1.0
    tags = dolfinx.mesh.meshtags(mesh, 1, np.sort(inner), np.ones(len(inner), dtype=np.int32))
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=tags, metadata={"quadrature_degree": 2 * degree})
    torques = {}
    for name, form in (("reaction", ufl.replace(F, {w: indicator})),
                       ("boundary", weakform.boundary_torque(omega, eta, ds(1)))):
        torques[name] = 2 * math.pi * mesh.comm.allreduce(
            dolfinx.fem.assemble_scalar(dolfinx.fem.form(form)), op=MPI.SUM)
    return omega, torques


@pytest.fixture(scope="module")
def profiles():
    return {n: solve_annulus(n, 2, 1e-6) for n in (25, 50, 100)}


def test_profile_matches_closed_form(profiles):
    r = np.linspace(R_I, R_O, 401)
    errors = {n: np.max(np.abs(evaluate(omega, np.column_stack([r, np.full_like(r, HEIGHT / 2)])) - exact_omega(r)))
              / OMEGA_I for n, (omega, _) in profiles.items()}
    print("max |Omega - exact| / Omega_i:", errors)
    assert errors[100] < 1e-4  # measured 1.5e-5 (P2, 100 cells across, eps = 1e-6 Omega_i)
    assert errors[100] < errors[50] < errors[25]


def test_band_edge_where_mu_equals_mu_s(profiles):
    omega, _ = profiles[100]
    r = np.linspace(R_I, R_O, 2001)
    values = evaluate(omega, np.column_stack([r, np.full_like(r, HEIGHT / 2)]))
    edge = r[np.argmax(values < 1e-4 * OMEGA_I)]  # first point of the resting zone
    print(f"band edge {edge / R_I:.4f} R_i, exact {R_C / R_I:.4f} R_i")
    assert abs(edge - R_C) < 0.005 * R_I  # Omega ~ (r_c - r)^2: the 1e-4 threshold sits 0.002 R_i inside


@pytest.mark.parametrize("method", ["reaction", "boundary"])
def test_torque_is_mu_i_times_pressure(profiles, method):
    """Both torque measures converge to 2 pi R_i^2 mu_i P H; the reaction is the more accurate."""
    exact = 2 * math.pi * R_I**2 * MU_I * PRESSURE * HEIGHT
    errors = {n: abs(t[method] / exact - 1) for n, (_, t) in profiles.items()}
    print(f"{method} torque relative errors:", errors)
    bound = {"reaction": 1e-5, "boundary": 1e-3}[method]  # measured 1.0e-6 and 1.1e-4 at 100 cells
    assert errors[100] < bound
    assert errors[100] < errors[25]
