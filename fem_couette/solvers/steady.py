"""The steady split-bottom solve: scene -> mesh -> weak form -> continuation Newton -> quantities of interest."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from fem_couette._backend import JIT_OPTIONS, MPI, PETSc, dolfinx, ufl
from fem_couette.analysis import qoi as analysis
from fem_couette.analysis.quantities import Quantities
from fem_couette.discretisation.mesh import SectionMesh, build_mesh, graded_mesh, guide_path
from fem_couette.discretisation.transfer import transfer
from fem_couette.model import forms as weakform
from fem_couette.model.rheology import MuI
from fem_couette.model.scene import ERROR_BAR_QUANTITIES, Scene, drive_scale, replace, scale_mesh_sizes, walls
from fem_couette.solvers import fluidity, pseudo_transient
from fem_couette.solvers.boundary import stress_torque_form, torque_record, torque_scale, wall_indicators, wall_values
from fem_couette.solvers.centripetal import CentripetalPressure
from fem_couette.solvers.newton import ContinuationResult, ConvergenceError, Newton, continuation
from fem_couette.solvers.primal_dual import DualDirection


@dataclass
class Timings:
    """Wall time (s, max over ranks) of each phase; assembly and linear solves from PETSc's event log."""

    startup: float = 0.0  # set by the CLI: the process before the solve (interpreter, imports, scene, folder)
    mesh: float = 0.0  # Gmsh and, for a computed band guide, the first solve that finds the bands
    setup: float = 0.0  # spaces, forms (and their JIT compilation)
    solve: float = 0.0  # the whole continuation
    residual_assembly: float = 0.0
    jacobian_assembly: float = 0.0
    factorisation: float = 0.0  # symbolic + numeric factorisations (LU or L D L^T; MUMPS or PETSc)
    linear_solve: float = 0.0  # forward and backward substitution
    one_factorisation: float = 0.0  # mean time of one numeric factorisation: the floor for one Newton step
    analysis: float = 0.0
    error_bars: float = 0.0  # set by studies.error_bars: its coarse solves
    earlier_steps: float = 0.0  # set by --tolerance: the meshes before the last one, their solves and error bars
    output: float = 0.0  # set by the writer (output.files)
    total: float = 0.0  # the solve's phases above; results.json's total adds start-up, error bars and output


@dataclass
class Counts:
    """How much work a solve took (counts, not times)."""

    newton_iterations: int = 0
    centripetal_fixed_point: int = 0  # Newton re-solves of the centripetal pressure's fixed point
    numeric_factorisations: int = 0  # MUMPS (or PETSc) numeric factorisations, one per Newton step


_EVENTS = ("SNESFunctionEval", "SNESJacobianEval", "MatLUFactorSym", "MatLUFactorNum", "MatCholFctrSym",
           "MatCholFctrNum", "KSPSolve")


def _event_times() -> dict[str, float]:
    """Cumulative PETSc event times (SNES sets up the factorisation before KSPSolve, so KSPSolve is the
    substitutions); a factorisation is LU or L D L^T (Cholesky's events: the local law's, newton.Newton)."""
    info = {name: PETSc.Log.Event(name).getPerfInfo() for name in _EVENTS}
    t = {name: i.get("time", 0.0) for name, i in info.items()}
    numeric = ("MatLUFactorNum", "MatCholFctrNum")
    return {"residual_assembly": t["SNESFunctionEval"], "jacobian_assembly": t["SNESJacobianEval"],
            "factorisation": sum(t[k] for k in ("MatLUFactorSym", "MatCholFctrSym", *numeric)),
            "linear_solve": t["KSPSolve"],
            "_numeric_factorisations": sum(int(info[k].get("count", 0)) for k in numeric),
            "_numeric_time": sum(t[k] for k in numeric)}


@dataclass
class Solution:
    """A converged steady solution and what it took.

    ``omega``: the dolfinx Function Omega(r, z); ``pressure``, ``viscosity``: UFL expressions of P and eta;
    ``qoi``: the detailed analysis (analysis.qoi.quantities and the torques); ``quantities``: the one flat
    record with units (analysis.quantities.Quantities); ``continuation``: every Newton stage; ``timings``:
    seconds per phase; ``counts``: iterations and factorisations; ``band_guide``: the first solve of a computed
    band guide (dofs, Newton iterations, wall s) or None.
    """

    scene: Scene
    section: SectionMesh
    omega: dolfinx.fem.Function
    pressure: object
    viscosity: object
    continuation: ContinuationResult
    qoi: dict
    timings: Timings
    counts: Counts = field(default_factory=Counts)
    band_guide: dict | None = None
    fields: dict = field(default_factory=dict)  # more fields for solution.xdmf (the non-local model's g, mu, g_loc)
    error_bars: object = None  # studies.error_bars.ErrorBars, where estimated
    tolerance_steps: int = 0  # meshes solved by studies.error_bars.solve_to_tolerance (0: not asked for)
    local_omega: dolfinx.fem.Function | None = None  # the non-local model's: the Omega of its local mu(I) solve

    @property
    def quantities(self) -> Quantities:
        """The one record of the quantities of interest, with units (analysis.quantities)."""
        return Quantities.from_qoi(self.qoi, self.scene)

    @property
    def dofs(self) -> int:
        """The number of unknowns of Omega, over all ranks."""
        V = self.omega.function_space
        return V.dofmap.index_map.size_global * V.dofmap.index_map_bs

    @property
    def converged(self) -> bool:
        """Whether the last Newton stage converged."""
        return bool(self.continuation.stages) and self.continuation.stages[-1].converged

    @property
    def fixed_point_iterations(self) -> int:
        """Newton re-solves of the centripetal pressure's fixed point."""
        return self.counts.centripetal_fixed_point


def omega_bounds(scene: Scene, margin: float = 0.05) -> tuple[float, float]:
    """The range of the walls' velocities, widened by ``margin`` of it (P2/P3 may overshoot slightly at a band):
    the maximum principle puts every correct discrete solution inside."""
    values = list(walls(scene).values())
    spread = max(max(values) - min(values), drive_scale(scene))
    return min(values) - margin * spread, max(values) + margin * spread


@dataclass
class FlowProblem:
    """Everything the steady and the transient solvers share: mesh, space, boundary data, pressure,
    regularised viscosity and the named terms of the steady weak form (model.forms: "momentum"); ``residual``
    is their sum F(Omega; w)."""

    scene: Scene
    section: SectionMesh
    omega: dolfinx.fem.Function
    w: object
    bc: object
    full_drive: dolfinx.fem.Function  # the walls' velocities (bc.g holds a fraction of it while a spin-up ramps)
    indicators: dict  # wall name -> its indicator (1 on it, 1/2 at its corners): its reaction torque's test function
    pressure: object
    centripetal: CentripetalPressure | None
    eps: dolfinx.fem.Constant
    viscosity: object
    dx: object
    terms: dict
    compiled: dict = field(default_factory=dict)  # forms compiled once, by name (torques)

    @property
    def residual(self):
        """F(Omega; w): the sum of the named terms."""
        return weakform.weak_form(self.terms)

    def set_drive(self, fraction: float) -> None:
        """Every wall at ``fraction`` of its velocity (the ramped start of the spin-up)."""
        self.bc.g.x.array[:] = fraction * self.full_drive.x.array


def scene_pressure(scene: Scene, section: SectionMesh, omega: dolfinx.fem.Function):
    """P = phi rho_s g (H - z) + p_surface, plus (physics.centripetal_pressure) the centripetal P_c of ``omega``
    held in a Function (solvers.centripetal). Returns (the UFL pressure, the CentripetalPressure or None)."""
    m, g = scene.material, scene.geometry
    pressure = weakform.hydrostatic_pressure(section.mesh, m.volume_fraction, m.grain_density, scene.drive.gravity,
                                             g.fill_height, scene.physics.surface_pressure)
    if not scene.physics.centripetal_pressure:
        return pressure, None
    centripetal = CentripetalPressure(omega, m.volume_fraction, m.grain_density, g.outer_radius, g.fill_height,
                                      _pressure_spacing(scene, section.mesh), g.inner_radius)
    return pressure + centripetal.field, centripetal


def build_problem(scene: Scene, section: SectionMesh) -> FlowProblem:
    """Space, boundary data, pressure (hydrostatic, and centripetal if asked), regularised
    viscosity and the named terms of the steady weak form on ``section``."""
    mesh = section.mesh
    m, g, ph, s = scene.material, scene.geometry, scene.physics, scene.solver
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", s.degree))
    omega = dolfinx.fem.Function(V, name="Omega")
    w = ufl.TestFunction(V)
    velocities = walls(scene)
    g_bc, bc_dofs = wall_values(V, section, velocities, g)
    full = dolfinx.fem.Function(V)
    full.x.array[:] = g_bc.x.array
    indicators = wall_indicators(V, section, scene)
    bc = dolfinx.fem.dirichletbc(g_bc, bc_dofs)

    pressure, centripetal = scene_pressure(scene, section, omega)

    eps = dolfinx.fem.Constant(mesh, PETSc.ScalarType(s.regularisation_start * drive_scale(scene)))
    viscosity = weakform.Viscosity(MuI.from_material(m), ph.regularisation, eps)(omega, pressure)
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": scene.quadrature_degree})
    terms = {"momentum": weakform.momentum(omega, w, viscosity, dx)}
    return FlowProblem(scene, section, omega, w, bc, full, indicators, pressure, centripetal, eps, viscosity, dx,
                       terms)


def dual_direction(problem: FlowProblem):
    """The primal-dual linearisation of the yield term (solver.newton), or None for primal Newton."""
    scene = problem.scene
    kind = scene.solver.newton
    if kind == "primal" or (kind == "auto" and scene.physics.regularisation != "sqrt"):
        return None
    return DualDirection(problem.omega, scene.material.mu_s, problem.pressure, problem.eps, scene.quadrature_degree)


def _account(timings: Timings, counts: Counts, events0: dict, result: ContinuationResult, t_start: float,
             comm) -> None:
    """Fill in what a solve took: PETSc's event times since ``events0`` (assembly, LU, substitutions), the
    factorisations and Newton iterations, the total since ``t_start``; every time the max over ranks."""
    events = {key: value - events0[key] for key, value in _event_times().items()}
    numeric_time = events.pop("_numeric_time")
    counts.numeric_factorisations = comm.allreduce(events.pop("_numeric_factorisations"), op=MPI.MAX)
    counts.newton_iterations = result.iterations
    for key, value in events.items():
        setattr(timings, key, value)
    timings.one_factorisation = numeric_time / max(counts.numeric_factorisations, 1)
    timings.total = time.perf_counter() - t_start
    for key in vars(timings):
        setattr(timings, key, comm.allreduce(getattr(timings, key), op=MPI.MAX))


def solve(scene: Scene, comm=MPI.COMM_WORLD, log=None, initial: dolfinx.fem.Function | Solution | None = None,
          section: SectionMesh | None = None, guide: Solution | None = None) -> Solution:
    """Steady state of ``scene``; raises ConvergenceError (never returns an unconverged field).

    ``initial``: a converged Omega of a neighbouring problem (a coarser mesh, a nearby scene; any mesh of a
    section that stretches onto this one), or its Solution: Newton starts from it at the target regularisation,
    and only if that fails runs the continuation (from the same start). For the non-local model a non-local
    Solution also gives the fluidity (solvers.fluidity.warm_start). ``section``: a prebuilt mesh (adaptivity).
    ``guide``: a converged solve of the same cell whose bands a computed-guide mesh follows instead of a guide
    solve of its own (another level of the same scene: build_section).
    Build (mesh, forms, Newton), converge (the starts, the continuation, the centripetal pressure), measure.
    """
    if scene.material.rheology == "nonlocal":
        return solve_nonlocal(scene, comm, log, initial, section, guide)
    # from a non-local Solution, its own local flow: from its non-local Omega, whose band is wider, local Newton
    # failed twice (30 iterations each) before its continuation (paper_transition)
    if isinstance(initial, Solution):
        initial = initial.omega if initial.local_omega is None else initial.local_omega
    PETSc.Log.begin()
    timings, counts = Timings(), Counts()
    t_start = time.perf_counter()
    followed = None  # the solve whose bands the mesh follows
    if section is None:
        section, followed = build_section(scene, comm, log, guide)
        if followed is not None and initial is None:
            initial = followed.omega
    timings.mesh = time.perf_counter() - t_start
    events0 = _event_times()  # after the guide's solve: its assembly and LU are part of the mesh's cost

    t0 = time.perf_counter()
    problem, newton = build(scene, section)
    timings.setup = time.perf_counter() - t0

    t0 = time.perf_counter()
    result = converge(problem, newton, initial, counts, log)
    timings.solve = time.perf_counter() - t0

    t0 = time.perf_counter()
    qoi = measure(problem, newton)
    timings.analysis = time.perf_counter() - t0

    _account(timings, counts, events0, result, t_start, comm)
    if scene.solver.error_bars:  # parts of the error bars (studies.error_bars) that need this Newton solver
        t0 = time.perf_counter()
        measured = dict(qoi)
        qoi["_algebraic"] = algebraic_errors(problem, newton, measured)
        qoi["_regularisation_limit"] = regularisation_limit(problem, newton, measured)
        qoi["_error_bars_s"] = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    band_guide = None if followed is None else {
        "dofs": followed.dofs, "newton_iterations": followed.continuation.iterations,
        "wall_s": followed.timings.total}
    return Solution(scene, section, problem.omega, problem.pressure, problem.viscosity, result, qoi, timings,
                    counts, band_guide)


def solve_nonlocal(scene: Scene, comm=MPI.COMM_WORLD, log=None, initial=None, section=None, guide=None) -> Solution:
    """The non-local fluidity model's steady state (solvers.fluidity): the local mu(I) solve on the same mesh
    (its time is the setup's), then the mixed (Omega, g) Newton: from ``initial`` where it is a non-local
    Solution (warm_start; where that or the centripetal fixed point after it fails, as below), else from the
    local flow down the continuations in eps and delta (converge), for a slow or fast drive at the reference
    drive first (reference_drive, change_drive), and so again for any other drive where the path from its own
    drive failed."""
    t_start = time.perf_counter()
    # no error bars of its own: the local flow is a start and a pressure here. Factorised by LU, not L D L^T
    # (build): the non-local path from it is sensitive to the start's round-off (its steps spread by 15 % over
    # the LU orderings, benchmarks/lu_ordering.md section 3), and with L D L^T's round-off the two-grain cell
    # with a round-off floor 1000 times too high stopped its stages at ||F|| ~ 1e-4, where its polish left W
    # 0.69 of its unpolished distance off (tests/test_pseudo_transient.py; LU's path: 1e-5). LU keeps the
    # non-local solves, and their stored studies, as they were; L D L^T would save ~1 % of a non-local solve
    local_scene = replace(scene, **{"material.rheology": "local", "solver.error_bars": False,
                                    "solver.petsc_options": {"pc_type": "lu", **scene.solver.petsc_options}})
    if section is None:
        section, _ = build_section(local_scene, comm, log, guide)
    timings, counts = Timings(), Counts()
    timings.mesh = time.perf_counter() - t_start
    t0 = time.perf_counter()
    warm = initial if isinstance(initial, Solution) and "fluidity" in initial.fields else None
    local = solve(local_scene, comm, log, initial, section)  # from a Solution's local flow (solve says why)
    pressure, centripetal = _nonlocal_pressure(scene, section, local)
    failed_stages, failed_s, events0 = [], 0.0, None  # a failed warm start's; the PETSc events before it
    if warm is not None:  # a converged non-local flow of a neighbouring scene or mesh: straight to the target
        problem, newton = fluidity.build(scene, section, pressure)
        timings.setup = time.perf_counter() - t0
        t0 = time.perf_counter()
        PETSc.Log.begin()
        events0 = _event_times()
        result = ContinuationResult()
        if fluidity.warm_start(problem, newton, warm, result, log):
            try:
                _converge_nonlocal_centripetal(problem, newton, centripetal, result, counts)
            except ConvergenceError as err:
                # as a failed warm start: the path from rest, from the local flow's P_c (measured with a warm
                # start of Omega re-solved from g, paper_transition on cells twice as fine: the warm stage
                # converged, the fixed point's fifth re-solve stopped DIVERGED_DTOL at the round-off floor, and
                # the path from rest converged)
                if log:
                    log(f"non-local warm start: {str(err).split(';')[0]}")
                centripetal.start_from(local.omega)  # not None: the fixed point ran
            else:
                return _nonlocal_solution(scene, section, local, problem, newton, result, timings, counts, t0,
                                          t_start, events0, comm, log)
        if log:
            log("non-local warm start failed: the continuation from the local start")
        # its steps and time are the solve's (counted and timed as such), the set-up is the rest
        failed_stages, failed_s = result.stages, time.perf_counter() - t0
        t0 = time.perf_counter() - timings.setup

    def start(drive_scene):
        """The problem at ``drive_scene`` (the scene, or its reference drive) from the local flow there."""
        start_local = local if drive_scene is scene else solve(
            replace(drive_scene, **{"material.rheology": "local"}), comm, log, None, section)
        if centripetal is not None and drive_scene is not scene:
            # the start's own P_c (start_from_local divides its stress by P): measured, the target drive's P_c at
            # the reference drive failed from the start (Jop's cell, H/R_s = 0.6, 3.2 rad/s); the drive's stages
            # keep it, and the fixed point at the target converges it on the non-local flow
            centripetal.start_from(start_local.omega)
        started = fluidity.build(drive_scene, section, pressure)
        fluidity.start_from_local(started[0], start_local.omega, start_local.viscosity)
        return started

    faster = fluidity.reference_drive(scene)  # a slow or fast drive starts from the reference drive's flow
    drive_scene = scene if faster is None else faster
    problem, newton = start(drive_scene)
    timings.setup = time.perf_counter() - t0
    t0 = time.perf_counter() - failed_s
    if events0 is None:
        PETSc.Log.begin()
        events0 = _event_times()
    result = ContinuationResult(stages=list(failed_stages))  # every stage the solve took, failed ones included
    try:
        fluidity.converge(problem, newton, log, result)
    except ConvergenceError:
        # from the scene's own drive the window of drives the local start suits has no sharp edge
        # (fluidity.FAST_FACTOR): a start that failed there is tried again from the reference drive
        retry = fluidity.at_reference_drive(scene) if drive_scene is scene else None
        if retry is None:
            raise
        if log:
            log(f"non-local: the path from rest at the scene's drive failed; again from the reference drive "
                f"(I_drive = {fluidity.START_INERTIAL_NUMBER:g})")
        t1 = time.perf_counter()
        drive_scene = retry
        problem, newton = start(retry)
        setup_s = time.perf_counter() - t1  # its local solve and start are set-up, as the first ones were
        timings.setup += setup_s
        t0 += setup_s
        fluidity.converge(problem, newton, log, result)
    if drive_scene is not scene:
        problem, newton = fluidity.change_drive(problem, scene, section, pressure, result, log)
    _converge_nonlocal_centripetal(problem, newton, centripetal, result, counts)
    return _nonlocal_solution(scene, section, local, problem, newton, result, timings, counts, t0, t_start, events0,
                              comm, log)


class _NonlocalCentripetal:
    """The centripetal pressure of the non-local flow: P_c from the Omega part of the mixed state (copied onto
    the local solve's space, where the pressure Function lives), for _converge_centripetal."""

    def __init__(self, pressure: CentripetalPressure, holder: dolfinx.fem.Function):
        self.pressure, self.holder, self.problem = pressure, holder, None

    def start_from(self, omega: dolfinx.fem.Function) -> None:
        """P_c of ``omega`` (a local flow on the holder's space): the pressure a start is consistent with."""
        self.holder.x.array[:] = omega.x.array
        self.pressure.field.x.array[:] = self.pressure.values()

    def restart(self) -> None:
        self.pressure.restart()

    def shorten(self, factor: float = 0.5) -> None:
        self.pressure.shorten(factor)

    def update(self) -> float:
        self.problem.split()
        self.holder.interpolate(self.problem.omega)
        return self.pressure.update()


def _nonlocal_pressure(scene: Scene, section: SectionMesh, local: Solution):
    """The non-local problem's pressure: the local solve's (hydrostatic) or, with the centripetal pressure, the
    hydrostatic part plus a P_c of its own, started from the local flow's Omega (its fixed point then runs on
    the non-local Omega: _converge_nonlocal_centripetal). Returns (pressure, _NonlocalCentripetal or None)."""
    if not scene.physics.centripetal_pressure:
        return local.pressure, None
    holder = dolfinx.fem.Function(local.omega.function_space, name="Omega")
    pressure, centripetal = scene_pressure(scene, section, holder)
    nonlocal_centripetal = _NonlocalCentripetal(centripetal, holder)
    nonlocal_centripetal.start_from(local.omega)
    return pressure, nonlocal_centripetal


def _converge_nonlocal_centripetal(problem, newton, centripetal: _NonlocalCentripetal | None, result, counts) -> None:
    """The centripetal pressure's fixed point on the converged non-local flow (P_c from its Omega, Newton at
    fixed P_c, to the final tolerance of _converge_centripetal); nothing without the centripetal pressure."""
    if centripetal is None:
        return
    centripetal.problem = problem
    eps = float(problem.eps.value)
    counts.centripetal_fixed_point += _converge_centripetal(newton, centripetal, result, problem.scene,
                                                            counts.centripetal_fixed_point, eps, final=True,
                                                            resolve=lambda: fluidity.resolve(problem, newton),
                                                            settled=lambda: pseudo_transient.at_roundoff(
                                                                newton, CENTRIPETAL_SETTLED),
                                                            cuts=CENTRIPETAL_CUTS)


def _nonlocal_solution(scene, section, local, problem, newton, result, timings, counts, t0, t_start, events0, comm,
                       log=None):
    """The Solution of a converged non-local problem, polished by Newton steps first (fluidity.polish):
    quantities, torques, the fluidity's fields, timings."""
    fluidity.polish(problem, newton, result, log)
    timings.solve = time.perf_counter() - t0
    t0 = time.perf_counter()
    qoi = _nonlocal_measure(problem, newton)
    qoi["fluidity"] = fluidity.fluidity_range(problem)
    qoi["local"] = {"newton_iterations": local.continuation.iterations, "wall_s": local.timings.total}
    timings.analysis = time.perf_counter() - t0
    _account(timings, counts, events0, result, t_start, comm)
    if scene.solver.error_bars:  # the part of the error bars (studies.error_bars) that needs this Newton solver
        t0 = time.perf_counter()
        # fresh: the last factorisation may be a pseudo-time step's, J + |diag J| / tau, or an earlier stage's.
        # Not the regularisation's tangent (regularisation_limit), as for the local law: studies.error_bars says why
        qoi["_algebraic"] = _corrected_changes(
            newton, problem.state, problem.split, lambda: _nonlocal_measure(problem, newton),
            {k: v for k, v in qoi.items() if k not in ("fluidity", "local")}, scene, fresh=True)
        qoi["_error_bars_s"] = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    return Solution(scene, section, problem.omega, problem.pressure, problem.viscosity(), result, qoi, timings,
                    counts, None, fluidity.fields(problem), local_omega=local.omega)


def _nonlocal_measure(problem, newton) -> dict:
    """The quantities of interest of the non-local flow held by ``problem`` (its collapsed Omega) and the
    walls' torques (the mixed residual's reactions)."""
    qoi = analysis.quantities(problem.omega, problem.scene)
    qoi.update(fluidity.torques(problem, newton.problem.F))
    return qoi


def _pressure_spacing(scene: Scene, mesh) -> float:
    """The grid spacing of the centripetal pressure's integral: the band's cell size over the degree (the
    uniform mesh's cell; for mesh.file, where the scene's sizes say nothing, the median cell diameter)."""
    m, g = scene.mesh, scene.geometry
    if m.file:
        tdim = mesh.topology.dim
        local = mesh.h(tdim, np.arange(mesh.topology.index_map(tdim).size_local, dtype=np.int32))
        size = float(np.median(np.concatenate(mesh.comm.allgather(local))))
    elif m.kind == "uniform":
        size = min((g.outer_radius - g.inner_radius) / m.cells[0], g.fill_height / m.cells[1])
    else:
        size = min(m.band_size, m.size) * scene.material.grain_diameter
    return size / scene.solver.degree


def build(scene: Scene, section: SectionMesh, amf: bool = False,
          scaled: bool = True) -> tuple[FlowProblem, Newton]:
    """The problem on ``section`` and its Newton solver (exact Jacobian, or primal-dual where it applies; ``amf``:
    its factorisation ordered by AMF, not ``scaled``: unscaled, Newton's).

    The Jacobian is symmetric, so Newton factorises it as L D L^T: the stress tau = eta(|r grad Omega|, P) r grad
    Omega is the gradient of a potential of r grad Omega (the pressure is fixed within a Newton solve, the
    centripetal part updated between them), the primal-dual term is symmetrised (solvers.primal_dual), and
    dolfinx's Dirichlet rows and columns are zeroed alike. Its numeric factorisations cost about two thirds of
    LU's (benchmarks/symmetric_factorisation.md, which measures ||J - J^T|| / ||J|| on every cell kind)."""
    s = scene.solver
    problem = build_problem(scene, section)
    newton = Newton(problem.residual, problem.omega, [problem.bc], atol=s.torque_tolerance * torque_scale(scene),
                    max_iterations=s.max_iterations, petsc_options=s.petsc_options, bounds=omega_bounds(scene),
                    dual=dual_direction(problem), amf=amf, symmetric=True, scaled=scaled)
    return problem, newton


def starts(newton: Newton, scene: Scene, warm: bool) -> list[tuple[str, bool]]:
    """The Newton solves straight at the target regularisation to try before the continuation, as
    (name, resume): from a neighbouring field, lambda = 0 first (primal_dual) and then the primal start (its
    full steps can cycle where the primal start converges; seen once, on an adapted mesh); from rest, the
    lambda = 0 step where there is a dual (solver.start_at_target)."""
    if warm:
        return [("warm start (lambda = 0)", False), ("warm start (primal)", True)]
    return [("start at the target", False)] if scene.solver.start_at_target and newton.dual is not None else []


def converge(problem: FlowProblem, newton: Newton, initial, counts: Counts, log=None, at_target: bool = True,
             resume: bool = False, rtols: tuple[float, float] = (0.0, 0.0)) -> ContinuationResult:
    """Newton from ``initial`` (or rest) at the target regularisation, then, if that fails, the continuation
    from the same start; with the centripetal pressure converged after each stage by its fixed point.
    ``at_target`` False: the continuation from solver.regularisation_start only, its first stage started as
    Newton.solve(resume=``resume``) does. ``rtols``: continuation's stepping_rtol and final_rtol."""
    scene = problem.scene
    s, ph = scene.solver, scene.physics
    centripetal = problem.centripetal
    omega_scale = drive_scale(scene)
    target = ph.regularisation_size * omega_scale
    result = ContinuationResult()

    def converge_pressure(stage, final=False):
        if final or stage.eps > target:  # at the target the final, tighter loop follows anyway
            counts.centripetal_fixed_point += _converge_centripetal(newton, centripetal, result, scene,
                                                                    counts.centripetal_fixed_point, stage.eps,
                                                                    final)

    schedule = dict(factor=s.continuation_factor, easy_iterations=s.easy_iterations, max_cuts=s.max_cuts,
                    after_stage=converge_pressure if centripetal else None, log=log, result=result,
                    stepping_rtol=rtols[0], final_rtol=rtols[1])
    start = s.regularisation_start * omega_scale
    if initial is not None:
        transfer(initial, problem.omega)
        problem.bc.set(problem.omega.x.array)
    # the pressure of the start field: it changes little in the fixed point. Each try starts from it, and so does
    # a continuation from a converged field (steady.enriched's): hydrostatic, its first stage's fixed point had
    # the whole P_c to find, and the re-solves cycled (paper_open as shipped, P3 at 10 eps: DIVERGED_MAX_IT at
    # ||F|| ~ 1e-5)
    start_pressure = None if centripetal is None else centripetal.values()
    if start_pressure is not None and initial is not None:
        centripetal.field.x.array[:] = start_pressure
    tries = starts(newton, scene, warm=initial is not None) if at_target else []
    guess = problem.omega.x.array.copy()
    # From rest, the one Newton solve does the work of the continuation's two stages, and gets their budget
    # (benchmarks/hard_cases.md: with one stage's budget some cold solves ran out while still converging).
    budget = s.max_iterations * (1 if initial is not None else 2)
    for name, resume in tries:
        if start_pressure is not None:  # a failed try may have left NaN
            centripetal.field.x.array[:] = start_pressure
        try:
            with newton.iteration_budget(budget):
                result = continuation(newton, problem.eps, target, target, resume=resume, **schedule)
            start = None
            break
        except ConvergenceError as err:
            if log:
                log(f"{name} failed at the target regularisation ({err})")
            problem.omega.x.array[:] = guess
    if tries and start is not None:
        if centripetal is not None:  # hydrostatic again: a failed fixed point may hold NaN
            centripetal.field.x.array[:] = 0.0
            centripetal.restart()
        if log:
            log("continuation from the same start")
    if start is not None:
        result = continuation(newton, problem.eps, start, target, resume=resume and not tries, **schedule)
    if centripetal is not None:
        converge_pressure(result.stages[-1], final=True)
    return result


def enriched(sol: Solution, looser: float, rtols: tuple[float, float], log=None,
             limit: bool = False, correct: bool = True) -> tuple[Quantities, Quantities | None]:
    """The quantities of ``sol``'s scene on the same cells at degree p + 1, Newton from sol's field: at
    ``looser`` x eps, then at eps (a continuation of one step, cut where it fails), each converged to ``rtols``
    of its first residual, and (``correct``) the field at eps then moved by one more Newton correction, with the
    last factorisation (Newton.correction: one residual and one back substitution). Returns the quantities at
    eps and, with ``limit``, their linear extrapolation to eps = 0 (``regularisation_limit``; else None);
    raises ConvergenceError. What the enriched error bars (studies.error_bars) compare sol with: the richer
    space on the same mesh is far more accurate where the flow is resolved, and its difference from sol
    measures sol's error.

    The correction: a stage stopped at rtols[1] leaves an algebraic error in q^(p+1) that can be a good part of
    |q_h - q^(p+1)| itself, the reaction torque's most (it is the residual's own moment at the disc).
    benchmarks/enriched_algebraic.md measures both against the stage run to round-off, on
    benchmarks/error_estimates' 80 meshes, in the same run.

    Not straight at eps: from the degree-p field, Newton at the target cycled (residuals 6e-5 - 3e-4 of the
    torque scale for 30 iterations, Jop's cell at H/R_s = 0.72), and the continuation from the scene's
    regularisation_start then took 174 iterations. At ``looser`` x eps primal-dual Newton from lambda = 0 can
    cycle too (period 3, residuals ~1e-5 of the torque scale: 4 of benchmarks/error_estimates' 80 meshes, and
    the annulus of tests/test_error_bars.py), with 30 or 60 iterations alike; started from lambda = g / s
    instead (the degree-p flow's own direction) it converged in 4 of 5 such cases, but took 27 iterations where
    lambda = 0 took 14. So lambda = 0 first, then lambda = g / s from the same start. Not kept: the stage at eps
    started from the looser stage's field extrapolated along its tangent in eps (regularisation_limit's). Over
    benchmarks/error_estimates' 80 meshes it saved 1-12 iterations and lowered the median cost on the scenes'
    own meshes from 1.71 to 1.52 times the solve, but on a disc of 2000 grains (benchmarks/hard_cases) the
    stage from the extrapolation cycled: 5.9 or 9.6 s (its tolerance against the residual before or after the
    extrapolation) against 2.7 s. Measured again with today's Newton on 5 level-0 meshes of
    benchmarks/error_estimates (H/R_s 0.3-0.9, 0.0016-3.2 rad/s): that extrapolation raised ||F|| at eps on
    all 5 (1.4-2.0 times linear in eps, 3.2-3.7 times linear in log eps, 3.4-4.0 times at half that length:
    a tenfold change of eps is far outside the linear range of the plugs' viscosity ~ 1 / eps), so a predictor
    kept only where it lowers ||F|| would never be kept; and the stage at eps started from lambda = g / s took
    17-30 iterations (two of them failed at 30 and were cut), or from the looser stage's own lambda 9-30, where
    lambda = 0 took 7-9. Nor straight at eps with lambda restarted at 0 wherever the last residuals repeat
    (period 2-4, within 5 %), the two stages as its fallback: on 36 of the 40 level-0 meshes of
    benchmarks/error_estimates 684 Newton iterations against 714 (a median of 14 against 20 per mesh, but 7
    meshes cycled and 3 fell back after 30), 38.1 s against 38.8 s, and on one mesh its torque difference
    was 72 % off its round-off value (37 % after the correction) where the stage at eps had stopped one
    iteration before its quadratic end; restarted wherever no new least residual came in 6 iterations
    instead, 6 meshes fell back. Nor from the degree-p field at ``looser`` x eps (a warm degree-p solve there, 4-5
    iterations): on 6 level-0 meshes of benchmarks/error_estimates (H/R_s 0.3-0.9, 0.0016-3.2 rad/s) the
    degree p + 1 stage at ``looser`` x eps took as many iterations or more (8-12 against 8-10; the stages after it
    alike): what it spends is the difference of the degrees, not of the eps. Nor the difference at ``looser`` x
    eps alone, q_h and q^(p+1) both there (a warm degree-p solve at 10 eps, 7-8 iterations, then the degree p + 1
    stage to 1e-3 of its first residual): on 4 level-0 meshes of benchmarks/error_estimates (H/R_s 0.5-0.9) it
    cost 0.81-1.55 of this estimate's time (the stage took about the iterations of both stages here, and at
    H/R_s = 0.6 it failed from lambda = 0 first), the fitted quantities' and the torque's differences within 6 %
    of these, and omega_p's 7-11 times larger on the three where the plugs' creep at 10 eps sets it. Nor a
    linearised estimate, the quantities after one Newton correction (primal, the exact Jacobian) of the degree
    p + 1 problem at eps from the degree-p field, with no stage at all: on 7 level-0 meshes of
    benchmarks/error_estimates (H/R_s 0.3-0.9, 0.0016-3.2 rad/s) its differences from q_h were 0.6-31 times
    the converged ones above for the fitted quantities and omega_p, and 51-4900 times for the torque (a second
    and third correction took them further off): from the degree-p field the plugs' viscosity ~ 1 / eps is far
    outside its linear range, as the cycling Newton above says."""
    s = sol.scene.solver
    scene = replace(sol.scene, **{"solver.degree": s.degree + 1, "solver.error_bars": False,
                                  "solver.error_estimate": "two-level",
                                  "solver.regularisation_start": looser * sol.scene.physics.regularisation_size,
                                  "solver.continuation_factor": 1.0 / looser})
    for resume in (False, True):
        # afresh: a failed try may leave its pressure behind. AMF: its first factorisation costs a third of the
        # automatic ordering's (newton.LARGE_SYSTEM says where it is measured); unscaled: its numeric ones cost
        # 0.83-0.89 of the scaled ones' (newton.UNSCALED)
        problem, newton = build(scene, sol.section, amf=True, scaled=False)
        try:
            converge(problem, newton, sol.omega, Counts(), log, at_target=False, resume=resume,
                     rtols=rtols)
            break
        except ConvergenceError:
            if resume:
                raise
            if log:
                log("degree + 1: Newton from lambda = 0 failed; from lambda = g / s")
    if correct:
        du = newton.correction()
        problem.omega.x.array[:] -= du.x.array
    qoi = measure(problem, newton)
    return (Quantities.from_qoi(qoi, scene),
            Quantities.from_qoi(regularisation_limit(problem, newton, qoi), scene) if limit else None)


def regularisation_limit(problem: FlowProblem, newton: Newton, qoi: dict, step: float = 1e-3,
                         torque_along: float = 1e-3) -> dict:
    """The measure (``measure``) of the converged field extrapolated linearly to eps = 0, each quantity

        q_0 = q - eps dq/deps,   dq/deps = dq/dOmega . dOmega/deps + dq/deps|_Omega  (the last: torques only),

    ``qoi`` the measure at the field. dOmega/deps from Newton.parameter_tangent (F(Omega; eps) = 0 differentiated
    in eps, a central difference of step d = ``step``, the exact Jacobian at the field). dq/dOmega by central
    differences along the step to eps = 0, Omega +- eps dOmega/deps, except for the torques: along a fraction
    ``torque_along`` of it, the torque being stationary (its first-order field and explicit changes nearly cancel, leaving the
    second-order term of a one-sided difference and the third-order term of a central one over the whole
    step, the stress in a creeping plug being set by its creep ~ eps), while the fitted quantities' round-off
    would be amplified by 1 / ``torque_along`` (a serial and an MPI run then differed by 1e-7 of a band's width).
    |q_0 - q| = eps |dq/deps| is the regularisation error where its effect is linear in eps, what the secant
    |q(k eps) - q(eps)| / (k - 1) of a second solve at k eps estimates, for one factorisation and a few
    residuals. The centripetal pressure is held at its value (its share of P is Omega_0^2 R_s / g, 2e-4 in Jop's
    cell). The field is restored afterwards."""
    eps = float(problem.eps.value)
    explicit = []  # the torques at the field, at eps (1 +- d)
    try:
        for value in (eps * (1 + step), eps * (1 - step)):
            problem.eps.value = value
            explicit.append(_torque_values(torques(problem, newton.problem.F)))
    finally:
        problem.eps.value = eps
    change = newton.parameter_tangent(problem.eps, step)  # -eps dOmega/deps
    saved = problem.omega.x.array.copy()
    moved, torqued = [], []
    try:
        for sign in (1.0, -1.0):
            for along, record, gauge in ((1.0, moved, lambda: measure(problem, newton)),
                                         (torque_along, torqued, lambda: torques(problem, newton.problem.F))):
                problem.omega.x.array[:] = saved
                problem.omega.x.petsc_vec.axpy(sign * along, change)
                problem.omega.x.scatter_forward()
                record.append(gauge())
    finally:
        problem.omega.x.array[:] = saved
        change.destroy()
    limit = _extrapolated(qoi, *moved)
    ahead, behind = (_torque_values(t) for t in torqued)
    for (group, name), value in _torque_values(qoi).items():
        limit[group][name] = (value + (ahead[group, name] - behind[group, name]) / (2 * torque_along)
                              - (explicit[0][group, name] - explicit[1][group, name]) / (2 * step))
    return limit


def _extrapolated(base, ahead, behind):
    """base + (ahead - behind) / 2 for every number of a (nested) measure, other entries as in base: the change
    over a step from the central difference of the measures a step ahead and a step behind."""
    if isinstance(base, dict):
        return {k: _extrapolated(v, *(m.get(k) if isinstance(m, dict) else None for m in (ahead, behind)))
                for k, v in base.items()}
    if isinstance(base, float) and isinstance(ahead, float) and isinstance(behind, float):
        return base + (ahead - behind) / 2
    return base


def _torque_values(record: dict) -> dict[tuple[str, str], float]:
    """The torques of a ``torques`` record (or of a measure holding one) that depend on the field and eps."""
    driver = {("torque", k): record["torque"][k] for k in ("reaction", "boundary", "normalised")}
    return {**driver, **{("torques", k): v for k, v in record["torques"].items()}}


def measure(problem: FlowProblem, newton: Newton | None = None) -> dict:
    """The quantities of interest of the solution held by ``problem`` (analysis.qoi.quantities) and the
    disc's torques (``torques``; with Newton's compiled residual where there is one)."""
    qoi = analysis.quantities(problem.omega, problem.scene)
    qoi.update(torques(problem, newton.problem.F if newton is not None else None))
    return qoi


def algebraic_errors(problem: FlowProblem, newton: Newton, qoi: dict) -> dict[str, float | None]:
    """|q(u - du) - q(u)| of each quantity, du = J^-1 F(u) one more Newton correction (Newton.correction):
    what the Newton (algebraic) error moves it by."""
    return _corrected_changes(newton, problem.omega, lambda: None, lambda: measure(problem, newton), qoi,
                              problem.scene)


def _corrected_changes(newton: Newton, state, refresh, measured, qoi: dict, scene: Scene, fresh: bool = False
                       ) -> dict[str, float | None]:
    """The change of each quantity (``measured()`` of the field ``state``, after ``refresh()``) under one more
    Newton correction of ``state``; the state is restored afterwards. ``fresh``: with the Jacobian at the
    converged state (Newton.correction)."""
    du = newton.correction(fresh)
    saved = state.x.array.copy()
    state.x.array[:] -= du.x.array
    refresh()
    try:
        corrected = measured()
    finally:
        state.x.array[:] = saved
        refresh()
    a, b = Quantities.from_qoi(qoi, scene), Quantities.from_qoi(corrected, scene)
    return {name: None if getattr(a, name) is None or getattr(b, name) is None
            else abs(getattr(a, name) - getattr(b, name)) for name in ERROR_BAR_QUANTITIES}


def build_section(scene: Scene, comm=MPI.COMM_WORLD, log=None, guide: Solution | None = None
                  ) -> tuple[SectionMesh, Solution | None]:
    """The scene's mesh, and for mesh.band_guide = "computed" the solve whose band contours it follows.

    That solve is ``guide`` where given (a converged solve of the same cell: the error bars' fine level, the
    previous step of --tolerance), else a first solve with every mesh size times mesh.guide_coarsening and the
    expected guide; the graded mesh is then refined along its contours (``guided_section``). Where that solve
    has no band contour at all (a rigid rotation), the mesh keeps the expected guide.
    """
    m = scene.mesh
    if m.kind != "graded" or m.band_guide != "computed" or m.file:
        return build_mesh(scene, comm), None
    if guide is not None:
        return guided_section(scene, comm, guide), guide
    # its contours are all it is for: no error bars (their parts cost ~5 % of a paper scene's solve)
    coarse = replace(scale_mesh_sizes(scene, m.guide_coarsening), **{"mesh.band_guide": "expected",
                                                                      "solver.error_bars": False})
    first = solve(coarse, comm, log)
    section = guided_section(scene, comm, first)
    if log:
        log(f"band guide: {len(band_guides(first))} contour(s) from a solve on {first.dofs} dofs "
            f"({first.continuation.iterations} Newton iterations, {first.timings.total:.2f} s)")
    return section, first


def band_guides(sol: Solution) -> list[tuple[np.ndarray, np.ndarray]]:
    """The guide paths of ``sol``'s band contours: the longest contour of each band level (analysis.band_levels:
    one band, or the lower and upper bands of the two-band regime), each resampled by mesh.guide_path."""
    Rs, d = sol.scene.geometry.disc_radius, sol.scene.material.grain_diameter
    lines = [np.column_stack([c["r/R_s"], c["z/R_s"]]) * Rs for c in sol.qoi["band_contours"].values()]
    # to a tenth of a grain: the contours of a serial and an MPI solve agree to 1e-8 R_s only, and Gmsh made
    # different meshes (3662 and 3661 dofs) of guides that differed in their last digits
    return [tuple(np.round(c / (0.1 * d)) * (0.1 * d) for c in guide_path(*line.T))
            for line in lines if len(line) >= 2 and np.ptp(line, axis=0).max() > d]


def guided_section(scene: Scene, comm, source: Solution) -> SectionMesh | None:
    """The graded mesh of ``scene`` refined along the bands of ``source`` (a converged solve of the same cell,
    any mesh) where the scene asks for a computed guide, else None (the solve builds its own mesh). What a
    finer or coarser level of a computed-guide scene uses: the bands of a solve it has already, not a solve of
    its own from rest."""
    if scene.mesh.kind != "graded" or scene.mesh.band_guide != "computed" or scene.mesh.file:
        return None
    return graded_mesh(scene, comm, band_guides(source) or None)


# Where a re-solve of the non-local fixed point fails after an update of P_c that left ||F|| within this many
# round-off floors, the loop ends on the last converged flow. Measured on paper_open as shipped at 1 rad/s (H/R_s =
# 0.4): the second update raised ||F|| from 1.7e-7 to 2.1e-7 against a floor of 1.9e-7; the re-solve from there
# wandered between 1.7e-7 and 3.1e-7 for 30 steps and then rose to 6e-7 (DIVERGED_DTOL), the P_c change being
# below what the steps resolve. Not a stop of its own: where the re-solves converge, the loop goes on to its
# tolerance (stopped at the first update within 2 floors, Jop's cell on cells of 2 grains at 0.5 rad/s ended 2.9e-6
# R_s off in W, the floor being loose there). A loop ended this way leaves P_c that far from its fixed point:
# paper_open as shipped at 0.5 rad/s, H/R_s = 0.6, ended so serially after 2 re-solves and under mpiexec -n 2
# after 29, 3.3e-6 R_s apart in W and 9.0e-7 N m in the torque, within the error bars' algebraic part of the serial
# solve (one more Newton correction: 4.0e-6 R_s and 2.0e-5 N m; one more full step of P_c before it changed them by
# under 1 %, and was not kept); both far below the mesh's error there, and both solves fail without this end
CENTRIPETAL_SETTLED = 2.0
# Halvings of a P_c update whose re-solve failed (from the last converged flow), before the fixed point fails.
# Measured on paper_open as shipped at 3.2 rad/s (H/R_s = 0.6): the re-solve after the first update (P_c from the
# local flow's Omega to the non-local one's) stalled at ||F|| ~ 1e-4 (DIVERGED_MAX_IT); with halvings the loop
# converged (10 re-solves, 714 steps in all). Either safeguard alone left one of the two cases failing
CENTRIPETAL_CUTS = 3
# Near the free surface of a fast flow the centripetal pressure is most of P (phi rho_s Omega^2 r^2 / 2 against the
# surcharge), and the non-local flow there depends on P through g_loc and mu = |tau| / P: its fixed point can
# fail to contract. Measured on paper_open as shipped at 1 rad/s and H/R_s = 0.8: the loop failed from rest and
# warm from 0.7 rad/s alike (every halving's re-solve diverged near ||F|| = 1e-6); without the centripetal
# pressure the solve converged (226 steps)
CENTRIPETAL_HINT = ("The centripetal pressure's fixed point of the non-local model can fail where it is most of "
                    "the pressure, near the free surface of a fast flow; without it (physics.centripetal_pressure "
                    "= false, an O(Omega_0^2 R_s / g) change) such a case converged (docs/model.md)")


def _converge_centripetal(newton, centripetal, result, scene, done, eps_value, final, max_iterations=100,
                          resolve=None, settled=None, cuts: int = 0) -> int:
    """Relaxed Picard on P_c (Aitken): P_c from Omega, Newton at fixed P_c, until P_c changes by less than
    1e-4 (between continuation stages) or torque_tolerance (at the end) times the pressure scale
    phi rho_s (g H + U^2), U the fastest wall's rim speed (Omega_0 R_s in Jop's cell). Returns the Newton
    re-solves it took (``done``: those before it). ``resolve``: the re-solve, a callable returning a Stage
    (default: newton.solve(eps_value, resume=True)). ``settled``: a callable that says whether the flow, after
    an update of P_c, solves its equations to round-off already; where it does and the re-solve fails, the loop
    ends on that flow. ``cuts``: a re-solve that fails otherwise is tried again from the last converged flow with
    the update halved, so many times."""
    m, g = scene.material, scene.geometry
    reach = {"bottom_disc": g.disc_radius, "bottom_ring": g.outer_radius, "wall": g.outer_radius,
             "inner_wall": g.inner_radius}  # the largest radius of each wall
    rim_speed = max(abs(v) * reach[name] for name, v in walls(scene).items())
    p_scale = m.volume_fraction * m.grain_density * (scene.drive.gravity * g.fill_height + rim_speed**2)
    tolerance = (max(scene.solver.torque_tolerance, 1e-13) if final else 1e-4) * p_scale
    centripetal.restart()
    change, solves = math.inf, 0
    for _ in range(max_iterations):
        change = centripetal.update()
        if change <= tolerance:
            return solves
        # asked before the re-solve: a failed one resets Newton, and its round-off floor (the last Jacobian's)
        quiet = settled is not None and settled()
        converged_flow = newton.u.x.array.copy() if cuts or settled is not None else None
        for cut in range(cuts + 1):
            stage = newton.solve(eps_value, resume=True) if resolve is None else resolve()
            result.stages.append(stage)
            solves += 1
            if stage.converged or quiet or cut == cuts:
                break
            newton.u.x.array[:] = converged_flow
            newton.u.x.scatter_forward()
            centripetal.shorten(0.5)
        if not stage.converged and quiet:
            # the update moved the flow's residual no further than round-off, and the steps could not tell
            # better from worse: the last converged flow solves the equations under this P_c to round-off
            newton.u.x.array[:] = converged_flow
            newton.u.x.scatter_forward()
            return solves
        if not stage.converged:
            residuals = stage.residuals if len(stage.residuals) <= 8 else (
                f"[{', '.join(f'{r:.3e}' for r in stage.residuals[:4])}, ..., "
                f"{', '.join(f'{r:.3e}' for r in stage.residuals[-2:])}] ({len(stage.residuals)})")
            raise ConvergenceError(
                f"Newton failed in centripetal-pressure fixed point iteration {done + solves} "
                f"(regularisation {eps_value:.3e} 1/s): {stage.reason}; residuals {residuals}"
                + ("" if settled is None else f". {CENTRIPETAL_HINT}"))
    raise ConvergenceError(
        f"centripetal-pressure fixed point did not converge in {max_iterations} iterations "
        f"(last change {change:.3e} Pa > {tolerance:.3e} Pa)")


def reaction(residual_form, problem: FlowProblem, wall: str = "bottom_disc") -> float:
    """F(Omega; w_wall) on this rank's owned dofs (sum over ranks for the total), w_wall the wall's indicator (1
    on its boundary dofs, 1/2 at its corners, 0 elsewhere): the torque per radian that the wall exerts on the
    grains, the out-of-balance torque its Dirichlet condition absorbs. F is linear in w, so this is F's
    assembled vector (``residual_form``, compiled) dotted with w_wall: no form of its own to compile."""
    vector = dolfinx.fem.assemble_vector(residual_form)
    vector.scatter_reverse(dolfinx.la.InsertMode.add)
    V = problem.omega.function_space
    owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    return float(vector.array[:owned] @ problem.indicators[wall].x.array[:owned])


def torques(problem: FlowProblem, residual_form=None) -> dict:
    """The torques the walls exert on the grains (N m): every wall's reaction 2 pi F(Omega; w_wall)
    (``reaction``) in ``torques``, and for the driving wall (the disc of a split bottom, else the fastest wall)
    also the stress measure 2 pi int eta r^3 dOmega/dn dl (from the discrete gradient) in ``torque``.
    ``residual_form``: F compiled already (the Newton solver's), else it is compiled here."""
    section, scene = problem.section, problem.scene
    comm = section.mesh.comm
    if residual_form is None:
        residual_form = dolfinx.fem.form(problem.residual, jit_options=JIT_OPTIONS)
    each = {name: 2 * math.pi * comm.allreduce(reaction(residual_form, problem, name), op=MPI.SUM)
            for name in problem.indicators}
    if "stress_torque" not in problem.compiled:  # compiled once per problem (measured 8 ms a time)
        problem.compiled["stress_torque"] = stress_torque_form(section, scene, problem.omega, problem.viscosity)
    return torque_record(section, scene, each, problem.omega, problem.viscosity, problem.compiled["stress_torque"])
