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

import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import analysis, folders
from ._backend import MPI, PETSc, dolfinx
from .solver import ContinuationResult, ConvergenceError, Newton, Stage
from .steady import Solution, Timings, build_problem, build_section, disc_reaction, omega_bounds, torque_scale, torques
from .weakform import radius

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
    """One implicit step of  M dOmega/dt + F_steady(Omega; w) = 0  with M = mass_density r^2 (measure r)."""

    def __init__(self, omega, w, steady_residual, mass_density, bcs, dx, atol: float,
                 max_iterations: int = 30, petsc_options: dict | None = None, bounds=None):
        mesh = omega.function_space.mesh
        V = omega.function_space
        self.omega = omega
        self.previous = dolfinx.fem.Function(V), dolfinx.fem.Function(V)  # Omega^n, Omega^{n-1}
        self.weights = [dolfinx.fem.Constant(mesh, PETSc.ScalarType(c)) for c in (1.0, -1.0, 0.0)]
        self.dt = dolfinx.fem.Constant(mesh, PETSc.ScalarType(1.0))
        a0, a1, a2 = self.weights
        rate = (a0 * omega + a1 * self.previous[0] + a2 * self.previous[1]) / self.dt
        r = radius(mesh)
        self.residual = mass_density * r**2 * rate * w * r * dx + steady_residual
        self.newton = Newton(self.residual, omega, bcs, atol=atol, max_iterations=max_iterations,
                             petsc_options=petsc_options, bounds=bounds)

    def set_history(self, current: np.ndarray, before: np.ndarray | None) -> None:
        self.previous[0].x.array[:] = current
        self.previous[1].x.array[:] = current if before is None else before

    def step(self, dt: float, dt_previous: float | None) -> Stage:
        self.dt.value = dt
        for constant, value in zip(self.weights, bdf2_weights(dt, dt_previous)):
            constant.value = value
        return self.newton.solve(dt)


@dataclass
class SpinupResult:
    solution: Solution
    history: list[dict] = field(default_factory=list)
    steady: bool = False
    accepted: int = 0
    rejected: int = 0
    newton_iterations: int = 0
    wall_time: float = 0.0

    def summary(self) -> dict:
        return {"steady": self.steady, "time": self.history[-1]["t"] if self.history else 0.0,
                "accepted_steps": self.accepted, "rejected_steps": self.rejected,
                "newton_iterations": self.newton_iterations, "wall_time": self.wall_time}


HISTORY_KEYS = ("t", "dt", "newton_iterations", "error_estimate", "torque", "precession",
                "surface_band_centre/R_s", "axis_band_centre/R_s", "omega_rate", "torque_rate")


SPINUP_FILES = folders.OUTPUTS["spinup"]


def spinup(scene, comm=MPI.COMM_WORLD, out=None, log=None, force: bool = False) -> SpinupResult:
    """Integrate from rest to the steady state; with ``out`` (a path or an open folders.OutputFolder), write
    DIR/spinup.xdmf (a time series), DIR/history.csv, the final fields (solution.xdmf, omega.png) and
    results.json, staged while the run goes and committed at its end (fem_couette.folders)."""
    if out is None:
        return _spinup(scene, comm, None, log)
    with folders.result_folder(out, comm, force=force, names=SPINUP_FILES) as folder:
        stage = folder.stage()
        result = _spinup(scene, comm, stage, log)
        folder.commit(stage, "results.json")
    return result


def _spinup(scene, comm, folder: Path | None, log) -> SpinupResult:
    t_start = time.perf_counter()
    sp, m, dr = scene.spinup, scene.material, scene.drive
    omega0 = dr.disc_angular_velocity
    section, _ = build_section(scene, comm, log)  # a computed band guide: the steady bands
    problem = build_problem(scene, section)
    problem.eps.value = scene.physics.regularisation_size * abs(omega0)
    omega = problem.omega
    stepper = TimeStepper(omega, problem.w, problem.residual, m.volume_fraction * m.grain_density, [problem.bc],
                          problem.dx, atol=scene.solver.torque_tolerance * torque_scale(scene),
                          max_iterations=scene.solver.max_iterations, petsc_options=scene.solver.petsc_options,
                          bounds=omega_bounds(scene, margin=1.0))  # consistent mass: small steps overshoot
    V = omega.function_space
    n_owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    free = np.ones(len(omega.x.array), dtype=bool)
    free[problem.bc.dof_indices()[0]] = False
    free[n_owned:] = False  # each rank judges its owned dofs

    def disc_velocity(t):
        return omega0 if sp.ramp_time == 0 else omega0 * min(1.0, t / sp.ramp_time)

    def global_max(values):
        return comm.allreduce(float(np.max(values, initial=0.0)), op=MPI.MAX)

    def global_rms(values):  # the usual norm of ODE error control: a max would be ruled by the disc edge
        total = comm.allreduce(np.array([np.sum(values**2), len(values)], dtype=float), op=MPI.SUM)
        return math.sqrt(total[0] / max(total[1], 1.0))

    problem.set_disc_velocity(0.0)
    omega.x.array[:] = problem.bc.g.x.array  # rest: the ring and the wall as given, grains still
    times, states = [0.0], [omega.x.array.copy()]
    probes = analysis.Probes(section.mesh, scene)

    series, frame = None, None
    if folder is not None:
        V1 = dolfinx.fem.functionspace(section.mesh, ("Lagrange", 1))
        frame = dolfinx.fem.Function(V1, name="Omega")
        series = dolfinx.io.XDMFFile(comm, folder / "spinup.xdmf", "w")
        series.write_mesh(section.mesh)

    result = SpinupResult(solution=None)
    stages = []
    t, dt, dt_previous, torque_old, calm = 0.0, sp.initial_step, None, None, 0
    try:
        while True:
            if result.accepted >= sp.max_steps or t >= sp.end_time * (1 - 1e-12):
                if log:
                    log(f"not steady at t = {t:.4g} s after {result.accepted} steps (spinup.end_time/max_steps)")
                break
            dt = min(dt, sp.max_step, sp.end_time - t)
            t_new = t + dt
            problem.set_disc_velocity(disc_velocity(t_new))
            predicted = extrapolate(times, states, t_new)
            # Newton starts from the last state, not the predictor: in the rigid zones (eta ~ mu_s P / eps)
            # the extrapolation's noise costs twice the Newton iterations (measured: 2439 against 1330)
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
            error = MILNE * global_rms((omega.x.array - predicted)[free]) / abs(omega0) if len(states) >= 3 else 0.0
            factor = 2.0 if error == 0 else min(2.0, max(0.2, 0.9 * (sp.time_tolerance / error) ** (1 / 3)))
            if error > sp.time_tolerance:
                result.rejected += 1
                dt *= factor
                continue
            result.accepted += 1
            stages.append(stage)
            omega_rate = global_max(np.abs(omega.x.array - states[-1])[free]) / abs(omega0) / dt
            times.append(t_new)
            states.append(omega.x.array.copy())
            del times[:-3], states[:-3]
            stepper.set_history(states[-1], states[-2])
            if problem.centripetal is not None:
                problem.centripetal.update()  # lagged one step: the pressure is explicit in time
            # the stepper's residual: the inertia of the disc's boundary layer included
            torque = 2 * math.pi * comm.allreduce(disc_reaction(stepper.newton.problem.F, problem), op=MPI.SUM)
            q = analysis.quantities(omega, scene, contours=False, probes=probes)
            torque_rate = abs(torque - torque_old) / max(abs(torque), 1e-300) / dt if torque_old is not None else math.inf
            result.history.append({
                "t": t_new, "dt": dt, "newton_iterations": stage.iterations, "error_estimate": error,
                "torque": torque, "precession": q["precession"],
                "surface_band_centre/R_s": q["surface_band"]["centre/R_s"] if q["surface_band"] else math.nan,
                "axis_band_centre/R_s": q["axis_band"]["centre/R_s"] if q["axis_band"] else math.nan,
                "omega_rate": omega_rate, "torque_rate": torque_rate})
            if series is not None and (result.accepted % sp.output_every == 0):
                frame.interpolate(omega)
                series.write_function(frame, t_new)
            if log and result.accepted % 10 == 0:
                log(f"t = {t_new:.4g} s, dt = {dt:.3g} s, omega_p = {q['precession']:.4f}, torque {torque:.5g} N m, "
                    f"dOmega/dt / Omega_0 = {omega_rate:.2e} 1/s")
            t, dt_previous, torque_old = t_new, dt, torque
            dt *= factor
            ramping = t < sp.ramp_time
            calm = calm + 1 if (omega_rate < sp.steady_tolerance and torque_rate < sp.steady_tolerance
                                and not ramping) else 0
            if calm >= 2:
                result.steady = True
                break
        if series is not None and result.accepted % sp.output_every != 0:  # the final state, once
            frame.interpolate(omega)
            series.write_function(frame, t)
    finally:
        if series is not None:
            series.close()
    result.wall_time = comm.allreduce(time.perf_counter() - t_start, op=MPI.MAX)

    qoi = analysis.quantities(omega, scene)
    qoi.update(torques(problem))
    timings = Timings(total=result.wall_time, solve=result.wall_time)
    result.solution = Solution(scene, section, omega, problem.pressure, problem.viscosity,
                               ContinuationResult(stages), qoi, timings)
    if folder is not None:
        _write(result, folder)
    return result


def _write(result: SpinupResult, folder: Path) -> None:
    from .folders import describe
    from .io import declare_precision, results, write_fields, write_json, write_picture

    sol = result.solution
    comm = sol.omega.function_space.mesh.comm
    write_fields(sol, folder / "solution.xdmf")
    write_picture(sol, folder / "omega.png")
    if comm.rank == 0:
        declare_precision(folder / "spinup.xdmf")
        with open(folder / "history.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=HISTORY_KEYS)
            writer.writeheader()
            writer.writerows(result.history)
        record = results(sol)
        record["converged"] = result.steady
        record["spinup"] = result.summary()
        record["files"] = describe(folder, [n for n in SPINUP_FILES if n != "results.json"])
        write_json(folder / "results.json", record)
