"""Pseudo-transient continuation (solvers.pseudo_transient) against Newton on a nonlinear Poisson problem, and
the non-local model's two paths to its steady state (solvers.fluidity.converge) against each other.

The model problem is -div((1 + u^2) grad u) = f on the unit square with u = u_e on the boundary,
u_e = 1 + x^2 + 2 y^2 (f from u_e): its discrete solution is unique, so the pseudo-time steps and Newton must
land on the same field, and as tau grows the steps must become Newton's (fast convergence at the end).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import fem_couette
from fem_couette._backend import MPI, dolfinx, ufl
from fem_couette.model.scene import replace
from fem_couette.solvers import fluidity, pseudo_transient
from fem_couette.solvers.newton import Newton

ROOT = Path(__file__).resolve().parents[1]


def nonlinear_poisson(n: int = 12):
    """F(u; v; p) = (1 + u^2) grad u . grad v - p f v of the model problem on an n x n P1 mesh, u (zero inside,
    u_e on the boundary), its bc and the source's factor p (a Constant, 1: the model problem; u(p) is smooth in
    p)."""
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, n, n)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    x = ufl.SpatialCoordinate(mesh)
    exact = 1 + x[0] ** 2 + 2 * x[1] ** 2
    f = -ufl.div((1 + exact**2) * ufl.grad(exact))
    source = dolfinx.fem.Constant(mesh, 1.0)
    u, v = dolfinx.fem.Function(V), ufl.TestFunction(V)
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 4})
    F = (1 + u**2) * ufl.inner(ufl.grad(u), ufl.grad(v)) * dx - source * f * v * dx
    boundary = dolfinx.mesh.locate_entities_boundary(mesh, 1, lambda p: np.full(p.shape[1], True))
    data = dolfinx.fem.Function(V)
    data.interpolate(lambda p: 1 + p[0] ** 2 + 2 * p[1] ** 2)
    bc = dolfinx.fem.dirichletbc(data, dolfinx.fem.locate_dofs_topological(V, 1, boundary))
    bc.set(u.x.array)
    return F, u, bc, source


def test_pseudo_time_steps_reach_newtons_solution_and_end_as_newton():
    F, u, bc, _ = nonlinear_poisson()
    newton = Newton(F, u, [bc], atol=1e-11, max_iterations=50)
    stage = pseudo_transient.solve(newton, tau0=1.0, budget=100)
    assert stage.converged, stage
    assert stage.residuals[-1] <= 1e-11 or stage.reason == "CONVERGED_ROUNDOFF"
    # the last steps are Newton's: each at least squares the residual's drop, not a fixed linear factor
    r = stage.residuals
    assert r[-1] / r[-2] < 1e-2 and r[-2] / r[-3] < 0.1, r
    damped = u.x.array.copy()

    u.x.array[:] = 0.0
    bc.set(u.x.array)
    reference = newton.solve()
    assert reference.converged
    assert np.max(np.abs(damped - u.x.array)) < 1e-9
    # and the damping did its work: the first step is a half step of Newton's at tau = 1 (D / tau = D)
    assert stage.iterations > reference.iterations


def test_a_budget_too_small_is_a_failure_and_a_converged_start_takes_no_step():
    F, u, bc, _ = nonlinear_poisson()
    newton = Newton(F, u, [bc], atol=1e-11, max_iterations=50)
    stage = pseudo_transient.solve(newton, tau0=1.0, budget=2)
    assert not stage.converged and stage.reason == "DIVERGED_MAX_IT" and stage.iterations == 2
    assert np.all(np.isfinite(u.x.array))
    assert pseudo_transient.solve(newton, tau0=1.0, budget=100).converged
    again = pseudo_transient.solve(newton, tau0=1.0, budget=100)
    assert again.converged and again.iterations == 0


def test_a_stage_that_reached_the_round_off_floor_ends_there_at_its_best_state(monkeypatch):
    """A stage that steps from the floor (Newton.roundoff_floor) but does not reach its round-off stop (a
    settled step, or two steps from the floor) before its budget runs out, or before its residual wanders up on
    noise, ends converged at round-off at the least-residual state it reached; one that reached the floor only
    with its last step, or never, still fails. The floor is put at ||F|| after the third step (the problem's
    own is far below), no step counts as settled, and the budget ends one step after the floor: the stop would
    need two. Then with noise after the floor, up to DIVERGED_DTOL: the state kept is the third step's."""
    F, u, bc, _ = nonlinear_poisson()
    newton = Newton(F, u, [bc], atol=1e-14, max_iterations=50)
    start = u.x.array.copy()
    history = pseudo_transient.solve(newton, tau0=1.0, budget=100).residuals
    assert len(history) > 6 and all(b < a for a, b in zip(history[3:6], history[4:7])), history
    monkeypatch.setattr(pseudo_transient, "SETTLED", 0.0)
    monkeypatch.setattr(Newton, "roundoff_floor", lambda self: 1.0001 * history[3])

    u.x.array[:] = start
    stage = pseudo_transient.solve(newton, tau0=1.0, budget=4)
    assert stage.converged and stage.reason == "CONVERGED_ROUNDOFF" and stage.iterations == 4, stage
    assert stage.residuals[-1] == pytest.approx(history[4], rel=1e-10)  # the best state's, the last step's here
    assert pseudo_transient.at_roundoff(newton)

    u.x.array[:] = start
    stage = pseudo_transient.solve(newton, tau0=1.0, budget=3)  # at the floor after its last step: none from it
    assert not stage.converged and stage.reason == "DIVERGED_MAX_IT", stage
    u.x.array[:] = start
    stage = pseudo_transient.solve(newton, tau0=1.0, budget=2)
    assert not stage.converged and stage.reason == "DIVERGED_MAX_IT", stage

    # noise: once a step has reached the floor, every residual reads 1.1 times the last one read, so that the
    # steps from there wander up to DIVERGED_DTOL; the stage ends at the state of its third step, not its last
    u.x.array[:] = start
    pseudo_transient.solve(newton, tau0=1.0, budget=3)
    third = u.x.array.copy()
    floor, true_norm, read = 1.0001 * history[3], pseudo_transient._residual_norm, []

    def noisy(snes, vector, b):
        value = true_norm(snes, vector, b)
        if any(r <= floor for r in read):
            value = 1.1 * max(read[-1], floor)
        read.append(value)
        return value

    monkeypatch.setattr(pseudo_transient, "_residual_norm", noisy)
    u.x.array[:] = start
    stage = pseudo_transient.solve(newton, tau0=1.0, budget=100)
    assert stage.converged and stage.reason == "CONVERGED_ROUNDOFF", stage
    assert stage.iterations > 4 and max(stage.residuals[4:-1]) > 3 * floor, stage  # it wandered to DTOL
    assert stage.residuals[-1] == pytest.approx(history[3], rel=1e-10)
    assert np.max(np.abs(u.x.array - third)) < 1e-12 * np.max(np.abs(third))


def _solved_at(newton, p, value):
    p.value = value
    assert newton.solve().converged
    return newton.u.x.array.copy()


def test_the_tangent_predictor_is_first_order_in_the_parameter_step():
    """u(p0) + (p - p0) du/dp misses u(p) by O((p - p0)^2): halving the step quarters the miss (measured 0.26),
    and the prediction is much closer to u(p) than u(p0) is (measured 0.08 and 0.04 of |u(p0) - u(p)| at steps
    of 0.2 and 0.1; a predictor wrong at first order, of the wrong sign or size, misses by about 1 or more)."""
    F, u, bc, p = nonlinear_poisson()
    newton = Newton(F, u, [bc], atol=1e-12, max_iterations=50)
    base = _solved_at(newton, p, 1.0)
    misses = []
    for step in (0.2, 0.1):
        exact = _solved_at(newton, p, 1.0 - step)
        u.x.array[:] = base
        p.value = 1.0
        stage = pseudo_transient.tangent_predictor(newton, p, 1.0 - step)
        assert stage.reason == "PREDICTED" and stage.residuals[1] < stage.residuals[0], stage
        assert float(p.value) == 1.0 - step
        miss = np.max(np.abs(u.x.array - exact))
        assert miss < 0.25 * np.max(np.abs(base - exact)), (miss, np.max(np.abs(base - exact)))
        misses.append(miss)
    assert 0.15 < misses[1] / misses[0] < 0.35, misses


def test_a_tangent_predictor_that_does_not_lower_the_residual_leaves_the_state():
    """A parameter the residual does not depend on: the tangent is zero, ||F|| unchanged, so not kept."""
    F, u, bc, p = nonlinear_poisson()
    newton = Newton(F, u, [bc], atol=1e-12, max_iterations=50)
    base = _solved_at(newton, p, 1.0)
    unused = dolfinx.fem.Constant(u.function_space.mesh, 2.0)
    stage = pseudo_transient.tangent_predictor(newton, unused, 1.0)
    assert stage.reason == "NOT_KEPT" and stage.iterations == 1 and float(unused.value) == 1.0
    assert np.array_equal(u.x.array, base)


def jop_cell_on_cells_of_two_grains():
    """Jop's cell at H/R_s = 0.5 and 0.16 rad/s, P1 on cells of 2 grains (1753 dofs; paper/NONLOCAL.md's
    h = 2 mesh): the smallest Jop cell the non-local model resolves."""
    return fem_couette.load_scene(ROOT / "demos" / "scenes" / "paper_open.toml", {
        "material.rheology": "nonlocal", "physics.centripetal_pressure": False, "solver.degree": 1,
        "mesh.size": 8.0, "mesh.band_size": 2.0, "mesh.surface_size": 3.0, "mesh.disc_edge_size": 1.0,
        "mesh.band_guide": "expected", "solver.tolerances": {}, "geometry.fill_height": 0.045,
        "drive.disc_angular_velocity": 0.16})


def test_the_pseudo_transient_path_and_the_continuations_reach_one_flow(monkeypatch):
    scene = jop_cell_on_cells_of_two_grains()
    lines: list[str] = []
    default = fem_couette.solve(scene, log=lines.append)
    steps = [line for line in lines if "pseudo-transient," in line]
    assert steps and all("CONVERGED" in line for line in steps), lines
    assert any("pseudo-transient, smoothing" in line for line in steps)
    assert not any("path failed" in line or line.startswith("non-local, smoothing") for line in lines)

    # a budget of one step fails the first pseudo-transient stage: the continuations from the first stage
    monkeypatch.setattr(fluidity, "PSEUDO_TRANSIENT_BUDGET", 1)
    lines.clear()
    fallback = fem_couette.solve(scene, log=lines.append)
    assert any("the pseudo-transient path failed" in line for line in lines)
    assert any(line.startswith("non-local, smoothing") for line in lines)

    a, b = default.quantities, fallback.quantities
    # (omega_p is in units of the drive, R_c and W in R_s; measured here: 1e-8, 8e-9, 4e-9 and 6e-10 relative)
    assert abs(a.torque - b.torque) <= 1e-6 * abs(b.torque)
    assert abs(a.surface_centre - b.surface_centre) <= 1e-6
    assert abs(a.surface_width - b.surface_width) <= 1e-6
    assert abs(a.precession - b.precession) <= 1e-6


def test_a_failed_eps_stage_is_halved_and_reaches_the_same_flow(monkeypatch):
    """The two-grain cell's eps stage (1.6e-3 -> 1.6e-5 of the drive) takes 36 steps from its tangent predictor.
    With a budget of 30 it fails; its halves (at the geometric mean, then the target, each from its own
    predictor) converge without the continuations, to the default path's flow."""
    scene = jop_cell_on_cells_of_two_grains()
    default = fem_couette.solve(scene)
    monkeypatch.setattr(fluidity, "PSEUDO_TRANSIENT_BUDGET", 30)
    lines: list[str] = []
    halved = fem_couette.solve(scene, log=lines.append)
    stages = halved.continuation.stages
    predictors = [s for s in stages if s.method == "tangent predictor"]
    assert len(predictors) == 3 and all(s.iterations == 1 for s in predictors), lines
    start, failed, half, target = [s for s in stages if s.method == "pseudo-transient"][:4]
    assert failed.reason == "DIVERGED_MAX_IT" and failed.iterations == 30, lines
    assert half.converged and target.converged, lines
    assert half.eps == pytest.approx(math.sqrt(start.eps * failed.eps), rel=1e-12)
    assert target.eps == failed.eps and half.method == target.method == "pseudo-transient"
    assert not any("path failed" in line for line in lines)
    a, b = halved.quantities, default.quantities
    assert abs(a.torque - b.torque) <= 1e-6 * abs(b.torque)
    assert abs(a.surface_centre - b.surface_centre) <= 1e-6
    assert abs(a.surface_width - b.surface_width) <= 1e-6
    assert abs(a.precession - b.precession) <= 1e-6


def test_a_path_that_fails_at_its_own_drive_is_tried_again_from_the_reference_drive(monkeypatch):
    """The two-grain cell at 0.5 rad/s (I_drive = 4.9e-4, above fluidity.FAST_FACTOR x the reference's 1e-4):
    from the reference drive (the default) it converges; started at its own drive (FAST_FACTOR at its former
    10) the path from rest fails (measured: the first pseudo-transient stage, then Newton from the former
    start), and the solve goes again from the reference drive, its failed stages counted, to the same flow."""
    from fem_couette.model.rheology import drive_inertial_number

    scene = replace(jop_cell_on_cells_of_two_grains(), **{"drive.disc_angular_velocity": 0.5})
    assert fluidity.FAST_FACTOR * fluidity.START_INERTIAL_NUMBER < drive_inertial_number(scene) < 1e-3
    lines: list[str] = []
    default = fem_couette.solve(scene, log=lines.append)
    assert not any("failed" in line for line in lines), lines
    monkeypatch.setattr(fluidity, "FAST_FACTOR", 10.0)
    lines = []
    again = fem_couette.solve(scene, log=lines.append)
    assert sum("again from the reference drive" in line for line in lines) == 1, lines
    first = again.continuation.stages[0]
    assert not first.converged and first.method == "pseudo-transient", lines
    assert again.continuation.iterations > default.continuation.iterations
    # the stages after the failed ones are the default path's, at the reference drive and then the drive
    assert [s.iterations for s in again.continuation.stages[-len(default.continuation.stages):]] == [
        s.iterations for s in default.continuation.stages]
    a, b = again.quantities, default.quantities
    assert abs(a.torque - b.torque) <= 1e-9 * abs(b.torque)
    assert abs(a.surface_width - b.surface_width) <= 1e-9 and abs(a.surface_centre - b.surface_centre) <= 1e-9


def test_a_diverging_smoothing_stage_stops_early_and_is_halved(monkeypatch):
    """paper_transition as shipped (P2 Omega, P1 g): its smoothing stage 5.1e-4 -> 1.8e-4 leaves its
    pseudo-time path; the divergence test stops it before its budget, its halves converge, and the flow is the
    one reached when the stage may run its whole budget (no divergence test)."""
    scene = fem_couette.load_scene(ROOT / "demos" / "scenes" / "paper_transition.toml",
                                   {"material.rheology": "nonlocal"})
    lines: list[str] = []
    default = fem_couette.solve(scene, log=lines.append)
    stopped = [k for k, line in enumerate(lines) if "pseudo-transient, smoothing" in line and "DIVERGED_DTOL" in line]
    assert stopped, lines
    failed = next(s for s in default.continuation.stages if s.reason == "DIVERGED_DTOL")
    assert failed.iterations < fluidity.SMOOTHING_BUDGET
    assert failed.residuals[-1] > pseudo_transient.DIVERGENCE * min(failed.residuals)
    halves = lines[stopped[0] + 1:stopped[0] + 3]
    assert all("pseudo-transient, smoothing" in line and "CONVERGED" in line for line in halves), lines

    monkeypatch.setattr(pseudo_transient, "DIVERGENCE", float("inf"))
    whole = fem_couette.solve(scene)
    assert not any(s.reason == "DIVERGED_DTOL" for s in whole.continuation.stages)
    a, b = default.quantities, whole.quantities
    assert abs(a.torque - b.torque) <= 1e-6 * abs(b.torque)
    assert abs(a.surface_centre - b.surface_centre) <= 1e-6
    assert abs(a.surface_width - b.surface_width) <= 1e-6
    assert abs(a.precession - b.precession) <= 1e-6


def test_a_polish_converges_a_loose_state_and_keeps_a_converged_one():
    """Full Newton steps (pseudo_transient.polish) from a state stopped at ||F|| <= 1e-4: each kept step lowers
    ||F||, and after at most three the field is Newton's to 1e-10; from that field a polish moves nothing beyond
    round-off."""
    F, u, bc, _ = nonlinear_poisson()
    reference = Newton(F, u, [bc], atol=1e-12, max_iterations=50)
    assert reference.solve().converged
    exact = u.x.array.copy()
    u.x.array[:] = 0.0
    bc.set(u.x.array)
    newton = Newton(F, u, [bc], atol=1e-4, max_iterations=50)
    assert pseudo_transient.solve(newton, tau0=1.0, budget=100).converged
    assert np.max(np.abs(u.x.array - exact)) > 1e-7  # a loose state, or the test proves nothing
    newton.atol = 0.0  # only round-off stops the polish
    stage = pseudo_transient.polish(newton)
    assert stage.converged and 1 <= stage.iterations <= pseudo_transient.POLISH_STEPS, stage
    r = stage.residuals
    assert len(r) >= 3 and all(b < a for a, b in zip(r, r[1:])), r
    assert np.max(np.abs(u.x.array - exact)) < 1e-10

    polished = u.x.array.copy()
    again = pseudo_transient.polish(newton)
    assert again.converged
    assert np.max(np.abs(u.x.array - polished)) < 1e-13 * np.max(np.abs(polished))


def test_the_nonlocal_solve_is_polished_where_its_round_off_stop_came_early(monkeypatch):
    """The two-grain cell with a round-off floor 1000 times too high (Newton.roundoff_floor, loose by three
    decades on Jop's cell at A = 0.1: pseudo_transient.POLISH_STEPS): the stages stop early, and the solve's
    polish (its last stage, Newton steps, halved where the full one does not lower ||F||: here it did not)
    brings W and the torque to within a tenth of their unpolished distance from the solve with the true floor
    (measured 1e-5 and 3e-3), and their algebraic parts (one more Newton correction) down at least tenfold
    (measured 1.5e4 and 1.6e3 times).

    Where the stages stop follows round-off, and this holds for the round-off of the solve as shipped only.
    With the local start factorised by L D L^T instead of LU (solvers.steady.solve_nonlocal says why it is not)
    the stages stopped at ||F|| ~ 8.6e-5, W 3 % off, and the polish left W 0.69 of that off; with the floor
    that high in the last stage only, it stopped at 3.9e-5 and three Newton steps took ||F|| to 1.8e-5 while
    the torque moved from 1.3e-6 to 1.9e-6 relative off: the polish is for a state in Newton's basin, and a
    step that lowers ||F|| from outside it need not bring the quantities closer."""
    scene = replace(jop_cell_on_cells_of_two_grains(), **{"solver.error_bars": True})
    reference = fem_couette.solve(scene).quantities
    floor = Newton.roundoff_floor
    monkeypatch.setattr(Newton, "roundoff_floor", lambda self: 1e3 * floor(self))
    polished = fem_couette.solve(scene)
    last = polished.continuation.stages[-1]
    assert last.method == "polish" and last.converged and len(last.residuals) >= 2, last
    monkeypatch.setattr(fluidity, "polish", lambda *args, **kwargs: None)
    loose = fem_couette.solve(scene)
    for name in ("surface_width", "torque"):
        a, b, c = (getattr(s, name) for s in (polished.quantities, loose.quantities, reference))
        assert abs(a - c) <= 0.1 * abs(b - c), (name, a, b, c)
        assert polished.qoi["_algebraic"][name] <= 0.1 * loose.qoi["_algebraic"][name], name
