"""Spin-up from rest: the time-dependent solve that the paper used, phi rho_s du_theta/dt = (div tau)_theta.

With u_theta = r Omega and the weighting of the steady weak form,

    int phi rho_s r^2 dOmega/dt w r dr dz + int eta r^2 grad(Omega) . grad(w) r dr dz = 0.

Time stepping: variable-step BDF2, implicit (the effective viscosity of the rigid zones, ~ mu_s P / eps, makes
the problem very stiff), with backward Euler for the first step. The local error is estimated by the Milne
device, the difference between the BDF2 corrector and the quadratic extrapolation of the last three states:
for constant steps the predictor's error is h^3 Omega''' and the corrector's (2/9) h^3 Omega''', so
err ~ (2/11) |Omega_c - Omega_p|.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from fem_couette._backend import MPI, PETSc, dolfinx
from fem_couette.analysis import qoi as analysis
from fem_couette.analysis.quantities import Quantities, text
from fem_couette.model import forms
from fem_couette.model.scene import SceneError, drive_scale
from fem_couette.solvers.boundary import driving_wall, torque_scale
from fem_couette.solvers.newton import ContinuationResult, ConvergenceError, Newton, Stage
from fem_couette.solvers.steady import (
    Counts,
    Solution,
    Timings,
    build_problem,
    build_section,
    omega_bounds,
    reaction,
    torques,
)

MILNE = 2.0 / 11.0


def bdf2_weights(dt: float, dt_previous: float | None) -> tuple[float, float, float]:
    """dOmega/dt ~ (a0 Omega^{n+1} + a1 Omega^n + a2 Omega^{n-1}) / dt, steps dt and dt_previous.

    BDF2 with w = dt / dt_previous: a0 = (1 + 2w)/(1 + w), a1 = -(1 + w), a2 = w^2/(1 + w); backward Euler
    (1, -1, 0) when there is no previous step.
    """
    if dt_previous is None:
        return 1.0, -1.0, 0.0
    w = dt / dt_previous
    return (1 + 2 * w) / (1 + w), -(1 + w), w**2 / (1 + w)


def extrapolate(times: list[float], states: list[np.ndarray], t: float) -> np.ndarray:
    """Lagrange extrapolation of the last (up to three) states to time t."""
    if len(states) == 1:
        return states[-1].copy()
    ts = times[-3:]
    ys = states[-3:]
    out = np.zeros_like(ys[0])
    for i, (ti, yi) in enumerate(zip(ts, ys)):
        weight = 1.0
        for j, tj in enumerate(ts):
            if j != i:
                weight *= (t - tj) / (ti - tj)
        out += weight * yi
    return out


class TimeStepper:
    """One implicit step of the steady terms plus "inertia" (model.forms), mass density phi rho_s:
    ``steady_terms`` are the named terms of the steady problem (or a single steady form); ``symmetric``: their
    Jacobian is symmetric, as the local law's (steady.build), and so is the step's (the mass term is)."""

    def __init__(self, omega, w, steady_terms, mass_density, bcs, dx, atol: float,
                 max_iterations: int = 30, petsc_options: dict | None = None, bounds=None,
                 symmetric: bool = False):
        mesh = omega.function_space.mesh
        V = omega.function_space
        self.omega = omega
        self.previous = dolfinx.fem.Function(V), dolfinx.fem.Function(V)  # Omega^n, Omega^{n-1}
        self.weights = [dolfinx.fem.Constant(mesh, PETSc.ScalarType(c)) for c in (1.0, -1.0, 0.0)]
        self.dt = dolfinx.fem.Constant(mesh, PETSc.ScalarType(1.0))
        a0, a1, a2 = self.weights
        rate = (a0 * omega + a1 * self.previous[0] + a2 * self.previous[1]) / self.dt
        terms = steady_terms if isinstance(steady_terms, dict) else {"momentum": steady_terms}
        self.terms = {**terms, "inertia": forms.inertia(rate, w, mass_density, dx)}
        self.residual = forms.weak_form(self.terms)
        self.newton = Newton(self.residual, omega, bcs, atol=atol, max_iterations=max_iterations,
                             petsc_options=petsc_options, bounds=bounds, symmetric=symmetric)

    def set_history(self, current: np.ndarray, before: np.ndarray | None) -> None:
        """Omega^n and Omega^{n-1} of the BDF2 formula (the same twice for the first step)."""
        self.previous[0].x.array[:] = current
        self.previous[1].x.array[:] = current if before is None else before

    def step(self, dt: float, dt_previous: float | None) -> Stage:
        """One implicit step of size ``dt`` after a step ``dt_previous`` (None: backward Euler)."""
        self.dt.value = dt
        for constant, value in zip(self.weights, bdf2_weights(dt, dt_previous)):
            constant.value = value
        return self.newton.solve()  # Stage.eps is the regularisation: NaN here, the time step is in the history


@dataclass
class SpinupResult:
    """What a spin-up reached: its last solution, one history row per accepted step, the counts."""
    solution: Solution
    history: list[dict] = field(default_factory=list)
    steady: bool = False
    accepted: int = 0
    rejected: int = 0
    newton_iterations: int = 0
    wall_time: float = 0.0

    def summary(self) -> dict:
        """results.json's ``spinup`` block."""
        return {"steady": self.steady, "time": self.history[-1]["t"] if self.history else 0.0,
                "accepted_steps": self.accepted, "rejected_steps": self.rejected,
                "newton_iterations": self.newton_iterations, "wall_time": self.wall_time}


HISTORY_KEYS = ("t", "dt", "newton_iterations", "error_estimate", "torque", "precession", "surface_centre",
                "axis_centre", "omega_rate", "torque_rate")  # the quantities' names as in analysis.quantities


class SteadyState:
    """Steady when the relative change of Omega (max |dOmega| / Omega_0 per second) and of the disc torque per
    second both fall below ``tolerance`` (1/s) on ``calm_steps`` successive steps after the ramp."""

    def __init__(self, tolerance: float, calm_steps: int = 2):
        self.tolerance, self.calm_steps, self.calm = tolerance, calm_steps, 0

    def __call__(self, omega_rate: float, torque_rate: float, ramping: bool) -> bool:
        """Whether the flow is steady after this step (ramping: never)."""
        calm = omega_rate < self.tolerance and torque_rate < self.tolerance and not ramping
        self.calm = self.calm + 1 if calm else 0
        return self.calm >= self.calm_steps


def step_factor(error: float, tolerance: float) -> float:
    """The next step over this one: 0.9 (tolerance / error)^(1/3) (BDF2's local error is O(dt^3)), kept
    within [0.2, 2]."""
    return 2.0 if error == 0 else min(2.0, max(0.2, 0.9 * (tolerance / error) ** (1 / 3)))


class _Norms:
    """Norms over the free (non-Dirichlet) owned dofs, the same on every rank."""

    def __init__(self, problem, comm):
        omega = problem.omega
        V = omega.function_space
        n_owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        self.free = np.ones(len(omega.x.array), dtype=bool)
        self.free[problem.bc.dof_indices()[0]] = False
        self.free[n_owned:] = False  # each rank judges its owned dofs
        self.comm = comm

    def max(self, values: np.ndarray) -> float:
        return self.comm.allreduce(float(np.max(np.abs(values[self.free]), initial=0.0)), op=MPI.MAX)

    def rms(self, values: np.ndarray) -> float:
        """Root mean square, the usual norm of ODE error control (a max would be ruled by the disc edge)."""
        v = values[self.free]
        total = self.comm.allreduce(np.array([np.sum(v**2), len(v)], dtype=float), op=MPI.SUM)
        return math.sqrt(total[0] / max(total[1], 1.0))


def _build(scene, comm, log):
    """The section (a computed band guide: the steady bands), the problem at the target regularisation, and
    its BDF2 stepper (consistent mass; bounds widened: small steps overshoot)."""
    m = scene.material
    section, _ = build_section(scene, comm, log)
    problem = build_problem(scene, section)
    problem.eps.value = scene.physics.regularisation_size * drive_scale(scene)
    stepper = TimeStepper(problem.omega, problem.w, problem.terms, m.volume_fraction * m.grain_density,
                          [problem.bc], problem.dx, atol=scene.solver.torque_tolerance * torque_scale(scene),
                          max_iterations=scene.solver.max_iterations, petsc_options=scene.solver.petsc_options,
                          bounds=omega_bounds(scene, margin=1.0), symmetric=True)
    return section, problem, stepper


def _history_row(problem, stepper, probes, t, dt, stage, error, omega_rate, torque_old) -> dict:
    """history.csv's row of an accepted step: the torque from the stepper's residual (the inertia of the disc's
    boundary layer included), the quantities on the probes, and the change rates."""
    comm = problem.omega.function_space.mesh.comm
    torque = 2 * math.pi * comm.allreduce(reaction(stepper.newton.problem.F, problem, driving_wall(problem.scene)),
                                          op=MPI.SUM)
    q = Quantities.from_qoi(analysis.quantities(problem.omega, problem.scene, contours=False, probes=probes),
                            problem.scene)
    torque_rate = abs(torque - torque_old) / max(abs(torque), 1e-300) / dt if torque_old is not None else math.inf
    return {"t": t, "dt": dt, "newton_iterations": stage.iterations, "error_estimate": error, "torque": torque,
            "precession": q.precession, "surface_centre": math.nan if q.surface_centre is None else q.surface_centre,
            "axis_centre": math.nan if q.axis_centre is None else q.axis_centre, "omega_rate": omega_rate,
            "torque_rate": torque_rate}


def spinup(scene, comm=MPI.COMM_WORLD, log=None, series=None) -> SpinupResult:
    """Integrate from rest to the steady state (or to spinup.end_time / max_steps: ``steady`` is then False).

    ``series``: called with the section's mesh, it returns an object whose ``write(omega, t)`` takes a frame
    every spinup.output_every steps and the last state, and whose ``close()`` ends it (e.g.
    fem_couette.output.files.FieldSeries); the steady solver's outputs are written by the caller."""
    if scene.material.rheology != "local":
        raise SceneError("material.rheology = 'nonlocal': the spin-up integrates the local mu(I) law only (the "
                         "fluidity's own dynamics are not built yet); solve gives the non-local steady state")
    t_start = time.perf_counter()
    sp = scene.spinup
    omega0 = drive_scale(scene)
    section, problem, stepper = _build(scene, comm, log)
    omega = problem.omega
    norms = _Norms(problem, comm)

    def ramp(t):  # the fraction of their velocities the walls have at time t
        return 1.0 if sp.ramp_time == 0 else min(1.0, t / sp.ramp_time)

    problem.set_drive(0.0)
    omega.x.array[:] = problem.bc.g.x.array  # rest: the ring and the wall as given, grains still
    times, states = [0.0], [omega.x.array.copy()]
    probes = analysis.Probes(section.mesh, scene)
    frames = series(section.mesh) if series is not None else None
    steady = SteadyState(sp.steady_tolerance)
    result = SpinupResult(solution=None)
    stages = []
    t, dt, dt_previous, torque_old = 0.0, sp.initial_step, None, None
    try:
        while True:
            if result.accepted >= sp.max_steps or t >= sp.end_time * (1 - 1e-12):
                if log:
                    log(f"not steady at t = {t:.4g} s after {result.accepted} steps (spinup.end_time/max_steps)")
                break
            dt = min(dt, sp.max_step, sp.end_time - t)
            t_new = t + dt
            problem.set_drive(ramp(t_new))
            predicted = extrapolate(times, states, t_new)
            # Newton starts from the last state, not the predictor: in the rigid zones (eta ~ mu_s P / eps)
            # the extrapolation's noise costs about twice the Newton iterations (benchmarks/spinup.md's run)
            omega.x.array[:] = states[-1]
            stepper.set_history(states[-1], states[-2] if len(states) > 1 else None)
            stage = stepper.step(dt, dt_previous)
            result.newton_iterations += stage.iterations
            if not stage.converged:
                result.rejected += 1
                dt *= 0.25
                if dt < 1e-12 * max(sp.initial_step, 1e-300) or result.rejected > 50 + result.accepted:
                    raise ConvergenceError(
                        f"spin-up: Newton failed at t = {t:.6g} s with dt = {dt * 4:.3e} s: {stage.reason} after "
                        f"{stage.iterations} iterations; residuals {stage.residuals}. Try a smaller "
                        f"spinup.initial_step or a larger spinup.ramp_time.")
                continue
            # the error of the step: BDF2 against the quadratic predictor (only from the third state on)
            error = MILNE * norms.rms(omega.x.array - predicted) / abs(omega0) if len(states) >= 3 else 0.0
            factor = step_factor(error, sp.time_tolerance)
            if error > sp.time_tolerance:
                result.rejected += 1
                dt *= factor
                continue
            result.accepted += 1
            stages.append(stage)
            omega_rate = norms.max(omega.x.array - states[-1]) / abs(omega0) / dt
            times.append(t_new)
            states.append(omega.x.array.copy())
            del times[:-3], states[:-3]
            stepper.set_history(states[-1], states[-2])
            if problem.centripetal is not None:
                problem.centripetal.update()  # lagged one step: the pressure is explicit in time
            row = _history_row(problem, stepper, probes, t_new, dt, stage, error, omega_rate, torque_old)
            result.history.append(row)
            if frames is not None and result.accepted % sp.output_every == 0:
                frames.write(omega, t_new)
            if log and result.accepted % 10 == 0:
                log(f"t = {t_new:.4g} s, dt = {dt:.3g} s, omega_p = {text(row['precession'])}, torque "
                    f"{row['torque']:.5g} N m, dOmega/dt / Omega_0 = {omega_rate:.2e} 1/s")
            t, dt_previous, torque_old = t_new, dt, row["torque"]
            dt *= factor
            if steady(omega_rate, row["torque_rate"], ramping=t < sp.ramp_time):
                result.steady = True
                break
        if frames is not None and result.accepted % sp.output_every != 0:  # the final state, once
            frames.write(omega, t)
    finally:
        if frames is not None:
            frames.close()
    result.wall_time = comm.allreduce(time.perf_counter() - t_start, op=MPI.MAX)

    qoi = analysis.quantities(omega, scene)
    qoi.update(torques(problem))
    timings = Timings(total=result.wall_time, solve=result.wall_time)
    result.solution = Solution(scene, section, omega, problem.pressure, problem.viscosity, ContinuationResult(stages),
                               qoi, timings, Counts(newton_iterations=result.newton_iterations))
    return result
