"""Spin-up: the time integrator against an exact Newtonian transient, its temporal order, and the long-time
limit against the steady Newton solution."""

import math

import numpy as np
import pytest
from conftest import coarse_scene

import fem_couette
from fem_couette._backend import MPI, PETSc, dolfinx, ufl
from fem_couette.discretisation.sampling import evaluate
from fem_couette.model import forms as weakform
from fem_couette.solvers.transient import TimeStepper, bdf2_weights, extrapolate, spinup

DIFFUSIVITY, HEIGHT = 1.0, 1.0  # eta / (phi rho_s) and H


def series(z, t, terms=200):
    """Bottom plate set to Omega = 1 at t = 0 under a stress-free surface: with Omega independent of r the
    axisymmetric equation reduces to dOmega/dt = D d2Omega/dz2, so
    Omega = 1 - sum 4/((2n+1) pi) sin(k_n z) exp(-D k_n^2 t), k_n = (2n+1) pi / (2H)."""
    out = np.ones_like(z)
    for n in range(terms):
        k = (2 * n + 1) * math.pi / (2 * HEIGHT)
        out -= 4 / ((2 * n + 1) * math.pi) * np.sin(k * z) * math.exp(-DIFFUSIVITY * k**2 * t)
    return out


def newtonian_run(steps: int, t0=0.05, t1=0.15, n_z=64):
    mesh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [np.array([0.0, 0.0]), np.array([0.5, HEIGHT])],
                                         [4, n_z], dolfinx.mesh.CellType.triangle)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 2))
    omega, w = dolfinx.fem.Function(V), ufl.TestFunction(V)
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 6})
    steady = weakform.momentum(omega, w, DIFFUSIVITY, dx)  # eta = D, mass density 1
    bottom = dolfinx.mesh.locate_entities_boundary(mesh, 1, lambda x: np.isclose(x[1], 0))
    bc = dolfinx.fem.dirichletbc(PETSc.ScalarType(1.0), dolfinx.fem.locate_dofs_topological(V, 1, bottom), V)
    stepper = TimeStepper(omega, w, steady, 1.0, [bc], dx, atol=1e-12)
    z = V.tabulate_dof_coordinates()[:, 1]
    dt = (t1 - t0) / steps
    states = [series(z, t0)]
    for k in range(steps):
        stepper.set_history(states[-1], states[-2] if len(states) > 1 else None)
        omega.x.array[:] = states[-1]
        stage = stepper.step(dt, dt if k > 0 else None)
        assert stage.converged
        states.append(omega.x.array.copy())
    zs = np.linspace(0, HEIGHT, 101)
    values = evaluate(omega, np.column_stack([np.full_like(zs, 0.25), zs]))
    return np.max(np.abs(values - series(zs, t1)))


def test_bdf2_weights_are_exact_for_quadratics():
    dt, dt_prev = 0.3, 0.2
    a = bdf2_weights(dt, dt_prev)
    t = np.array([-dt_prev, 0.0, dt])
    for poly, slope in ((lambda s: 1 + 0 * s, 0.0), (lambda s: s, 1.0), (lambda s: s**2, 2 * dt)):
        y = poly(t)
        assert (a[0] * y[2] + a[1] * y[1] + a[2] * y[0]) / dt == pytest.approx(slope, abs=1e-12)


def test_extrapolation_is_exact_for_quadratics():
    times = [0.0, 1.0, 3.0]
    states = [np.array([1 + 2 * t + 0.5 * t**2]) for t in times]
    assert extrapolate(times, states, 4.5)[0] == pytest.approx(1 + 2 * 4.5 + 0.5 * 4.5**2, rel=1e-14)


def test_newtonian_transient_matches_series_with_second_order_in_time():
    steps = (5, 10, 20)
    errors = [newtonian_run(n) for n in steps]
    order = -np.polyfit(np.log(steps), np.log(errors), 1)[0]
    print(f"max errors {errors}, temporal order {order:.3f}")
    assert abs(order - 2) < 0.15
    assert errors[-1] < 1e-4


@pytest.mark.parametrize("ramp_time", [0.0, 0.05])
def test_long_time_limit_is_the_steady_solution(ramp_time):
    scene = coarse_scene(**{"geometry.fill_height": 0.5 * 0.09, "spinup.ramp_time": ramp_time})
    result = spinup(scene)
    steady = fem_couette.solve(scene)
    assert result.steady
    difference = np.max(np.abs(result.solution.omega.x.array - steady.omega.x.array)) / 0.16
    # steady when Omega changes by < 1e-4 Omega_0 per second; the slowest mode relaxes in ~0.1 s
    assert difference < 1e-5, difference
    assert result.solution.qoi["torque"]["reaction"] == pytest.approx(steady.qoi["torque"]["reaction"], rel=1e-5)
    history = result.history
    assert history[0]["precession"] > 0.99 and history[-1]["precession"] < 0.03  # the band opens to the top
    if ramp_time > 0:  # the disc follows the ramp: the top cannot turn faster than the disc
        during = [h for h in history if h["t"] < ramp_time]
        assert during and all(0.16 * (1 - h["precession"]) <= 0.16 * h["t"] / ramp_time * 1.001 for h in during)
        assert history[-1]["t"] > ramp_time
