"""The steady non-local granular fluidity model (model.rheology.Fluidity) as one Newton solve for (Omega, g).

The unknown is the pair (Omega, g) in a mixed Lagrange space (Omega of the scene's degree, g of
``fluidity_degree``: one less, at least 1, by default), with the walls' Dirichlet
data on Omega and zero flux of g on every boundary (natural; what Henann & Kamrin's code uses). The residual
is the sum of the named terms "momentum" (eta = P / g+) and "fluidity" (model.forms), with the exact Jacobian
(UFL's derivative).

The start (``start_from_local``): the converged local mu(I) solution on the same mesh, turned into a pair
(Omega, g) by two linear solves and a scaling. Then (``converge``) pseudo-transient continuation
(solvers.pseudo_transient) at a regularisation eps of 1e-2 of the drive (the plugs' fluidity floor
g_min = eps / mu_s is the local law's regularisation in the same units, so that both models' plugs creep
alike) and a wide smoothing delta at mu_s, and from there to the targets of both, or where that fails by
continuations in eps, then in delta; where the first stage fails, Newton at a large eps (a large floor makes
the first stage easy) and the same path.
A slow or fast drive is solved at the reference drive first and continued in the drive (``reference_drive``,
``change_drive``); a converged neighbour goes straight to the target (``warm_start``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import basix.ufl
import numpy as np

from fem_couette._backend import JIT_OPTIONS, MPI, PETSc, dolfinx, ufl
from fem_couette.discretisation.mesh import SectionMesh
from fem_couette.discretisation.transfer import transfer
from fem_couette.model import forms as weakform
from fem_couette.model.rheology import Fluidity, bottom_pressure, drive_inertial_number
from fem_couette.model.scene import Scene, drive_scale, replace, walls
from fem_couette.solvers import pseudo_transient
from fem_couette.solvers.boundary import torque_record, torque_scale, wall_indicators, wall_values
from fem_couette.solvers.newton import ContinuationResult, ConvergenceError, Newton, continuation


@dataclass
class FluidityProblem:
    """The mixed problem: ``state`` holds (Omega, g) in ``space``; ``omega`` and ``fluidity`` are its parts
    collapsed onto their own spaces (refreshed by ``split``); ``terms`` the named terms."""

    scene: Scene
    section: SectionMesh
    space: object
    state: dolfinx.fem.Function
    omega: dolfinx.fem.Function
    fluidity: dolfinx.fem.Function
    maps: tuple[np.ndarray, np.ndarray]
    bc: object
    omega_bc: object  # the walls' data on Omega's own space
    indicators: dict
    pressure: object
    model: Fluidity
    eps: dolfinx.fem.Constant
    smoothing_target: float  # delta (model.smoothing is the Constant the continuation moves)
    floor: object
    rate_floor: object
    dx: object
    terms: dict

    @property
    def residual(self):
        """F((Omega, g); (w, q)): the sum of the named terms."""
        return weakform.weak_form(self.terms)

    def split(self) -> None:
        """Copy the state's parts into ``omega`` and ``fluidity``."""
        for part, dofs in zip((self.omega, self.fluidity), self.maps):
            part.x.array[:] = self.state.x.array[dofs]
            part.x.scatter_forward()

    def friction_of(self, g):
        """mu = |gamma_dot| / g+ of the collapsed Omega and a fluidity ``g`` (a UFL expression)."""
        r = weakform.radius(self.section.mesh)
        return weakform.fluidity_friction(self.omega, g, r, self.floor, self.rate_floor)

    def friction(self):
        """mu = |gamma_dot| / g+ of the collapsed parts (a UFL expression)."""
        r = weakform.radius(self.section.mesh)
        return weakform.fluidity_friction(self.omega, self.fluidity, r, self.floor, self.rate_floor)

    def viscosity(self):
        """eta = P / g+ of the collapsed fluidity (a UFL expression)."""
        return self.pressure / weakform.fluidity_floor_rate(self.fluidity, self.floor)


def fluidity_degree(scene: Scene) -> int:
    """The Lagrange degree of g: solver.fluidity_degree, or (0, the default) one below Omega's, at least 1.

    Why one below: mu = |gamma_dot| / g+, and |gamma_dot| = r |grad Omega| is a polynomial of one degree less
    than Omega in each cell. Measured with P2 Omega (docs/model.md, benchmarks/nonlocal_cost.md): a P1
    fluidity converged from rest on all three paper scenes' graded meshes (3 d along the band, 8 d far from
    it), where a P2 one converged on one (its eps stage crawled, residuals near 1e-3 for hundreds of
    pseudo-time steps in the creeping outer zone); on Jop's cell with cells of 1.4 d the band width and the
    torque of both are within 0.3 % of each other, in 97 steps against 374. On the 3 d cells of
    paper_transition their band widths differ by 0.015 R_s: there neither is mesh-converged."""
    return scene.solver.fluidity_degree or max(1, scene.solver.degree - 1)


def build(scene: Scene, section: SectionMesh, pressure) -> tuple[FluidityProblem, Newton]:
    """The mixed problem on ``section`` under ``pressure`` (a UFL expression, e.g. the local solve's) and its
    Newton solver."""
    mesh = section.mesh
    s, m = scene.solver, scene.material
    element = basix.ufl.element("Lagrange", mesh.basix_cell(), s.degree)
    g_element = basix.ufl.element("Lagrange", mesh.basix_cell(), fluidity_degree(scene))
    W = dolfinx.fem.functionspace(mesh, basix.ufl.mixed_element([element, g_element]))
    V, to_omega = W.sub(0).collapse()
    Q, to_fluidity = W.sub(1).collapse()
    state = dolfinx.fem.Function(W, name="state")
    # g itself is the unknown. Not kept: u = ln g (g = exp(u_h), u_h of the same degree; the same path, the
    # start's g below 1e-3 of its largest set to that): paper_open took 253 steps against 97 and paper_closed
    # 4127 against 143 (its stages failed with singular factorisations: the fluidity's rows scale with exp(u),
    # which vanishes in the plugs), and paper_transition failed.
    # Where the steps crawl: on paper_closed's eps stage the full steps that the line search cut to lambda =
    # 1/16-1/128 raised the fluidity rows to ||F|| ~ 20-1000 (the momentum rows to 0.1-6) at r = 100-109 mm, z =
    # 56-65 mm (the free surface is at 65 mm), where the P1 g undershoots (-6e-5 to 1e-5 1/s): below zero g+ ->
    # g_min^2 / |g| and mu = |gamma_dot| / g+ explodes; the converged flows keep 140-199 negative nodes (of
    # 1302-2207; g down to -8.6e-5 1/s, mu up to 6.3). Not kept, on the paper scenes as shipped: mu capped at
    # 100 (or 20) in "fluidity" only (the flows unchanged, to 4e-9: the cap is never reached there) took 97 /
    # 164 / 134 steps (96 / 285 / 246) against 97 / 102 / 143; a floor bounded below, g+ = g_min + (g + sqrt(g^2
    # + 4 g_min^2)) / 2 (or g_min / 2 + (g + sqrt(g^2 + g_min^2)) / 2), which moved the flows by a regularisation's
    # change (omega_p 7e-5 Omega_0, W 2e-5 R_s), took 131 / 126 / 125 (107 / 222 / 96): the smoothing stages
    # shorter (39-40 steps against 44-76), the eps stage longer or failed; the reaction term lumped (vertex
    # quadrature: no negative node left on paper_closed and paper_transition, g >= 1e-27 1/s) took 172 / 91 / 96
    # (paper_open's eps stage failed and was halved) and is another discretisation: R_c moved by 2.4e-3 - 1.0e-2
    # R_s, the torque by 0.5 %, g's largest value (at the disc's edge) from 123 to 139 1/s; on all 14 cases of
    # benchmarks/nonlocal_cost it took 3714 steps against 1584 and failed at 0.0016 rad/s, and on the P1 Omega
    # cells W moved by up to 0.086 R_s
    omega_part, g_part = ufl.split(state)
    w, q = ufl.TestFunctions(W)

    velocities = walls(scene)
    values, omega_dofs = wall_values(V, section, velocities, scene.geometry)
    omega_bc = dolfinx.fem.dirichletbc(values, omega_dofs)  # the same data on V alone, for the start's solve
    fdim = mesh.topology.dim - 1
    facets = np.unique(np.concatenate([section.facets(name) for name in velocities]))
    dofs = dolfinx.fem.locate_dofs_topological((W.sub(0), V), fdim, facets)
    bc = dolfinx.fem.dirichletbc(values, dofs, W.sub(0))
    indicators = {}
    for name, unit in wall_indicators(V, section, scene).items():
        indicators[name] = dolfinx.fem.Function(W)
        indicators[name].x.array[to_omega] = unit.x.array

    eps = scene.physics.regularisation_size * drive_scale(scene)
    eps = dolfinx.fem.Constant(mesh, PETSc.ScalarType(eps))
    floor, rate_floor = eps / m.mu_s, 1e-3 * eps
    model = Fluidity.from_scene(scene)
    smoothing_target = model.smoothing
    # a Constant, so that the continuation can start from a wider smoothing (converge)
    model = dataclasses.replace(model, smoothing=dolfinx.fem.Constant(mesh, PETSc.ScalarType(smoothing_target)))
    # Pa s: the rows of "fluidity" are then torques, like those of "momentum"
    weight = dolfinx.fem.Constant(mesh, PETSc.ScalarType(bottom_pressure(scene) * m.mu_s / drive_scale(scene)))
    # the local law's degree (3 x Omega's). Not lower: on paper_closed as shipped (P2 Omega, P1 g) degree 4 took 273
    # steps and 5 took 191 against 143 at 6 (and 149 at 8), omega_p, R_c and W within 2e-3 (Omega_0, R_s) of 6's
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": scene.quadrature_degree})
    r = weakform.radius(mesh)
    terms = {"momentum": weakform.fluidity_momentum(omega_part, g_part, w, pressure, floor, dx, r),
             "fluidity": weakform.fluidity(omega_part, g_part, q, model, pressure, floor, rate_floor,
                                           weight, dx, r)}
    problem = FluidityProblem(scene, section, W, state, dolfinx.fem.Function(V, name="Omega"),
                              dolfinx.fem.Function(Q, name="fluidity"), (np.asarray(to_omega), np.asarray(to_fluidity)),
                              bc, omega_bc, indicators, pressure, model, eps, smoothing_target, floor, rate_floor, dx, terms)
    newton = Newton(problem.residual, state, [bc], atol=s.torque_tolerance * torque_scale(scene),
                    max_iterations=s.max_iterations, petsc_options=s.petsc_options)
    return problem, newton


def start_from_local(problem: FluidityProblem, omega_local, viscosity_local) -> None:
    """A start near the model's solution, from the local one, by linear solves.

    With a stress ratio mu_0 held fixed (first the local flow's, eta_local |gamma_dot_local| / P), the fluidity
    equation is linear in g: (A d)^2 lap(g) = |mu_0 - mu_s| (g - g_loc(mu_0)), zero flux. With that g held
    fixed, the momentum equation is linear in Omega (eta = P / g+), with the walls' data. Omega does not change
    when g is scaled by a constant, the stress does (as 1 / scale): g is scaled so that the mean stress ratio
    is the local one's. Measured alternatives that failed: P / eta_local itself (zero in the plugs: Newton
    crawled by damped steps), and repeating the two solves with mu_0 = |gamma_dot| / g+ (a staggered fixed
    point: it diverged).
    """
    scene, model = problem.scene, problem.model
    V, Q = problem.omega.function_space, problem.fluidity.function_space
    mesh = problem.section.mesh
    r = weakform.radius(mesh)
    mu0 = dolfinx.fem.Function(Q, name="mu0")
    rate = ufl.sqrt(r**2 * ufl.inner(ufl.grad(omega_local), ufl.grad(omega_local)) + problem.rate_floor**2)
    # eta_local ~ P: the ratio is finite where P = 0 (the free surface), once 0 / 0 is kept away
    tiny = dolfinx.fem.Constant(mesh, PETSc.ScalarType(1e-12 * bottom_pressure(scene)))
    mu0.interpolate(dolfinx.fem.Expression(viscosity_local * rate / (problem.pressure + tiny),
                                           Q.element.interpolation_points))
    # a P2 node on the free surface can see P = -1e-20 (H - z in round-off): sqrt(P) of the local law is NaN
    mu0.x.array[~np.isfinite(mu0.x.array)] = 0.0
    options = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"}

    g, q = ufl.TrialFunction(Q), ufl.TestFunction(Q)
    distance = model.distance(mu0)
    g_loc = model.local_fluidity(mu0, problem.pressure, weakform.excess(model, mu0))
    fluidity_solve = dolfinx.fem.petsc.LinearProblem(
        (model.length_squared() * ufl.inner(ufl.grad(g), ufl.grad(q)) + distance * g * q) * r * problem.dx,
        distance * g_loc * q * r * problem.dx, u=problem.fluidity, bcs=[], petsc_options=options,
        petsc_options_prefix=f"fem_couette_fluidity_{id(problem)}_", jit_options=JIT_OPTIONS)
    omega, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    eta = problem.pressure / weakform.fluidity_floor_rate(problem.fluidity, problem.floor)
    momentum_solve = dolfinx.fem.petsc.LinearProblem(
        eta * r**2 * ufl.inner(ufl.grad(omega), ufl.grad(w)) * r * problem.dx,
        dolfinx.fem.Constant(mesh, PETSc.ScalarType(0.0)) * w * problem.dx, u=problem.omega,
        bcs=[problem.omega_bc], petsc_options=options,
        petsc_options_prefix=f"fem_couette_omega_{id(problem)}_", jit_options=JIT_OPTIONS)
    def mean(expression):
        value = dolfinx.fem.assemble_scalar(dolfinx.fem.form(expression * r * problem.dx, jit_options=JIT_OPTIONS))
        return mesh.comm.allreduce(value, op=MPI.SUM)

    fluidity_solve.solve()
    momentum_solve.solve()
    # a stress ratio off by a factor (the local law's g_loc is not the non-local one's) puts mu above mu_s in
    # the plugs, where g_loc / g is then huge
    problem.fluidity.x.array[:] *= mean(problem.friction_of(problem.fluidity)) / mean(mu0)
    problem.state.x.array[problem.maps[0]] = problem.omega.x.array
    problem.state.x.array[problem.maps[1]] = problem.fluidity.x.array
    problem.state.x.scatter_forward()
    problem.bc.set(problem.state.x.array)


NONLOCAL_FACTOR = 0.5  # eps ratio per stage, never accelerated: squared steps failed after nearly every easy stage
# delta of the first and eps stages, in b I_drive (physics.fluidity_smoothing's unit). Measured with the
# pseudo-transient path (benchmarks/nonlocal_path_variants.md, 14 cases): 30 took 2860 steps against 1584,
# more on every case (paper scenes 307 / 203 / 350 against 97 / 102 / 143), and 300 failed 5 of the 14 (its
# continuations stalled in eps) and took 356 / 265 / 233 on the paper scenes; on those, 10 failed paper_open
# and took 811 and 962 steps on the others, and from 1000 the first stage failed on all three.
# Not kept either, on the paper scenes as shipped: a continuation in A from the local flow (the problem built
# at A / 16 and the target eps and delta, A doubled per stage), whose first stage failed, 50 steps twice, on
# all three (at the target eps the plugs are as hard for g_loc as for the local law, which needs its eps
# continuation); and the first and eps stages on cells twice as coarse, where the path converged in 219 / 152
# / 130 steps (paper_open's first stage failed in 50 and Newton did it again) at 9-21 ms a step against 40-59
# (wall time over steps): it would save at most the fine mesh's 46 / 40 / 61 steps of those stages, less the
# re-solve after the transfer, for a ratio to the local solve of about 8 on paper_closed, not 5
SMOOTHING_START = 100.0
RECOVER_ITERATIONS = 6  # a stage this easy lets a cut step grow back (at 10: more failed stages, 376 against 301)
STAGE_BUDGET = 12  # Newton iterations per stage: a stage that needs more is cut (a failure cost 30 before)


# Where a solve on cells coarser than a grain along the band fails. Cells of a grain (the sizes below) are what
# Henann & Kamrin's mesh independence asks for; the paper scenes' graded meshes (3 d along the band, 8 d far from
# it) converge with the default P1 fluidity under P2 Omega (benchmarks/nonlocal_cost.md).
RESOLUTION_HINT = ("The non-local model needs cells of about a grain where the fluidity varies (Henann & Kamrin: "
                   "d/3 to d); with larger cells, refine the mesh, e.g. mesh.band_size = 1, mesh.size = 4, "
                   "mesh.surface_size = 1.5, mesh.disc_edge_size = 0.5 (in grain diameters)")
# Measured in paper/NONLOCAL.md's hard cases on cells of a grain: every one converges from rest. Jop's cell with
# d = 2 mm (H = 22 d, I_drive = 6.2e-4) failed from its own drive (its first pseudo-transient stage DIVERGED_DTOL,
# then Newton from the former start) and converges from the reference drive (FAST_FACTOR); A = 0.1, which failed
# with the continuations alone, converges by the pseudo-transient path, as does H/R_s = 0.84. A drive near the
# reference one is where the path from the local flow is known to work
FOLD_HINT = ("The path from rest stalled on cells of a grain or finer, which no case of paper/NONLOCAL.md's hard "
             "cases does; try a warm start from a neighbouring solution (fem_couette.solve(scene, initial="
             "solution), which a sweep does for you), such as the same cell at a slower drive")


# with a fluidity of Omega's own degree 2 the paper scenes' graded meshes took 1.8-5.4 times the steps of the
# default P1 fluidity (benchmarks/nonlocal_cost.md), and failed on two of them before a failed eps stage was halved
DEGREE_HINT = ("; with solver.fluidity_degree = 0, g one degree below Omega (the default), the paper scenes' "
               "graded meshes converged in up to 5 times fewer steps than with g of Omega's degree (docs/model.md)")


def hint(scene: Scene) -> str:
    """What to try after a failed non-local solve: a finer mesh where the cells along the band are coarser
    than about a grain, else a warm start; and the default fluidity degree where g has Omega's degree >= 2."""
    coarse = scene.mesh.kind == "graded" and not scene.mesh.file and scene.mesh.band_size > 1.5
    degree = DEGREE_HINT if scene.solver.degree > 1 and fluidity_degree(scene) == scene.solver.degree else ""
    return (RESOLUTION_HINT if coarse else FOLD_HINT) + degree


def converge(problem: FluidityProblem, newton: Newton, log=None,
             result: ContinuationResult | None = None) -> ContinuationResult:
    """From the start to the target regularisation eps and smoothing delta.

    First pseudo-time steps from the linear start at eps = PSEUDO_TRANSIENT_START (times the drive; at most
    solver.regularisation_start, at least the target) with the smoothing delta held at SMOOTHING_START
    b I_drive: with a wide smoothing the steps do not meet the kinks of |mu - mu_s| and (mu - mu_s)^+
    (measured: paper/NONLOCAL.md, section 6). From there the short path (``pseudo_transient_path``); where it
    fails, the continuations from its last converged stage (``continuation_path``). Where the first steps fail,
    the former start: Newton at solver.regularisation_start, whose large floor (eps / mu_s) makes the plugs a
    viscous fluid and mu = |gamma_dot| / g+ well conditioned everywhere, then the same path."""
    scene = problem.scene
    s, scale = scene.solver, drive_scale(scene)
    result = ContinuationResult() if result is None else result  # the caller's: its stages survive a failure
    smoothing = problem.model.smoothing
    wide = SMOOTHING_START * problem.smoothing_target / scene.physics.fluidity_smoothing
    smoothing.value = max(wide, problem.smoothing_target)
    if not (PSEUDO_TRANSIENT and _pseudo_transient_start(problem, newton, result, log)):
        start = s.regularisation_start * scale
        problem.eps.value = start
        with newton.iteration_budget(2 * s.max_iterations):  # from the linear start: the longest stage
            stage = newton.solve(start)
        result.stages.append(stage)
        if log:
            log(f"non-local, regularisation {start:.3e} 1/s: {stage.reason} in {stage.iterations} Newton iterations")
        if not stage.converged:
            raise ConvergenceError(f"the non-local model did not converge from its start (regularisation "
                                   f"{start:.3e} 1/s): {stage.reason} after {stage.iterations} Newton iterations. "
                                   f"{hint(scene)}")
    if not (PSEUDO_TRANSIENT and pseudo_transient_path(problem, newton, result, log)):
        continuation_path(problem, newton, result, log)
    problem.split()
    return result


def _pseudo_transient_start(problem: FluidityProblem, newton: Newton, result: ContinuationResult, log=None) -> bool:
    """The first stage by pseudo-time steps from the linear start, at eps = PSEUDO_TRANSIENT_START x the drive
    (at most solver.regularisation_start, at least the target). Whether it converged; if not, the state is
    the linear start again."""
    scene = problem.scene
    scale = drive_scale(scene)
    linear_start = problem.state.x.array.copy()
    first = max(min(scene.solver.regularisation_start, PSEUDO_TRANSIENT_START) * scale,
                scene.physics.regularisation_size * scale)
    problem.eps.value = first
    stage = pseudo_transient.solve(newton, PSEUDO_TRANSIENT_TAU, PSEUDO_TRANSIENT_START_BUDGET, first)
    result.stages.append(stage)
    if log:
        log(f"non-local, pseudo-transient, regularisation {first:.3e} 1/s: {stage.reason} in {stage.iterations} "
            "steps")
    if not stage.converged:
        if log:
            log("non-local: the pseudo-transient start failed; Newton from the linear start")
        problem.state.x.array[:] = linear_start
        problem.state.x.scatter_forward()
    return stage.converged


PSEUDO_TRANSIENT = True  # False: the continuations alone (benchmarks/nonlocal_cost.py compares both)
PSEUDO_TRANSIENT_DECADES = 2.0  # decades of eps per pseudo-transient stage
# eps of the first pseudo-transient stage, from the linear start, in the drive. Measured on 11 cases of
# benchmarks/nonlocal_cost.py against the former start (Newton at eps = Omega_0, then stages of 2 decades):
# median 96 steps against 127, fewer in 10 of 11 (96 against 125 at H/R_s = 0.5, 83 against 136 at 0.65); at
# 0.0016 rad/s the reference drive took 103 against 151, but a drive stage then failed at its budget of 60 where
# it had converged in 53 (268 against 212 in all). From eps = 1e-4 directly the steps failed (200) in the
# two-band regime (H/R_s = 0.65 and 0.7)
PSEUDO_TRANSIENT_START = 1e-2
# its steps: it took 16-26 in those 11 cases; paper_closed on its default mesh (P2, 3 d along the band) failed
# in 100, then converged from the former start (148 iterations): the budget is what a failure costs
PSEUDO_TRANSIENT_START_BUDGET = 50
PSEUDO_TRANSIENT_BUDGET = 100  # steps per eps stage, then it is halved (STAGE_CUTS)
PSEUDO_TRANSIENT_TAU = 1.0  # tau of each eps stage's first step (0.3 and 10: benchmarks/nonlocal_path_variants.md)
# Each eps stage starts from the tangent predictor (pseudo_transient.tangent_predictor): the field extrapolated
# linearly in eps from the last converged stage. Measured (benchmarks/nonlocal_cost.md, with and without): on the
# paper scenes as shipped (P2, g P1) the stage 1.6e-3 -> 1.6e-5 1/s started at ||F|| 2.3e2-4.1e2 and from the
# prediction at 2.7-11; it took 24 steps against 52 (paper_open), 20 against 42 (paper_transition), 42 against 45
# (paper_closed), to the same flows (quantities within 1e-9). Over the 11 cases on uniform P1 cells, the eps
# stages took 407 steps against 447 (fewer in 7, more in 4: 38 -> 62 at 0.016 rad/s on cells of 2 grains). Not
# kept: tau0 raised after the prediction by ||F||'s drop, as the switched evolution relaxation would (485 of the 11
# cases' steps); stages of one decade with the predictor (439); the predictor, or a secant, in delta (it raised
# ||F|| at every smoothing stage: the kinks at mu_s move); the stepping stones stopped at 1e-2 or 1e-3 of their
# first ||F|| (the first smoothing stage then failed: 172-448 steps on the paper scenes against 95-142)
PREDICTOR = True
# decades of delta per stage. One stage from SMOOTHING_START failed at A = 0.1. Measured with the steps' divergence
# test (pseudo_transient.DIVERGENCE), 0.5 against 1: 1200 against 1354 steps over the 11 cases of
# benchmarks/nonlocal_cost.py (0.0016 rad/s: 191 against 349; the others within 10 either way) and 355 against
# 388 over the three paper scenes (paper_open 106 against 142; paper_closed 128 against 123)
# On today's path (the predictor, the halving polish; benchmarks/nonlocal_path_variants.md, the 11 cases and the
# three paper scenes) 1 decade took 1551 steps against 1584 (fewer in 9 cases, more in 3: paper_open 97 -> 127,
# paper_closed 143 -> 111) and 0.25 took 1924 (1712 in the run before: round-off moves such totals by 10 %): a
# 2 % difference, less than most single changes of the path move one case, and the other way on the former
# path; kept at 0.5
SMOOTHING_DECADES = 0.5
SMOOTHING_BUDGET = 50  # steps of a smoothing stage (those that converged took up to 32), then it is halved;
# a stage that diverges stops sooner (pseudo_transient.DIVERGENCE)
# halvings in a row of a failed stage (eps or delta) before the continuations take over. An eps stage too: on
# paper_transition at H + 0.005 R_s the eps stage (1.6e-3 -> 1.6e-5) ran out of its budget, and the continuations
# then took 388 Newton iterations (506 in all, 33 s, omega_p's algebraic error 3.1e-6), where its halves took 30 +
# 28 steps (225 in all, 12 s, 1.2e-9); with g P2, paper_open and paper_closed converged (663 and 685 steps) where
# the continuations had failed
STAGE_CUTS = 3
NEWTON_TAU = 1e10  # the smoothing's stages start as Newton: damped only after repeated shortened steps (1e4: more
# steps in 13 of 14 cases, benchmarks/nonlocal_path_variants.md)
# Not kept: nonlinear elimination of Omega (Lanzkron, Rose & Wilkes 1996): with g fixed "momentum" is linear in
# Omega, so each line-search trial's Omega was replaced by the solution for the trial's g (L D L^T of Omega's
# block, 14 ms on paper_closed), the momentum rows then zero at every trial. Measured on nonlocal_cost's 14 cases: in
# the eps stages only, 1712 steps against 1584; the single eps stage, where it converged, took 7-18 steps
# against 21-44 on Jop's cell at h = 1 d and 0.16 rad/s (paper_closed 18 against 42, its solve 5.7 s against
# 8.1), but it failed (||F|| wandering at 0.1-0.4 to DIVERGED_DTOL) on cells of 2 grains, at the reference
# drive of 0.0016 and 3.2 rad/s and in Fenistein's cell, whose halves then cost more (154 -> 283, 183 -> 221,
# 164 -> 226); eliminating the stage's start too and damping g's rows alone (the reduced system's own
# pseudo-time) did not save them (109 -> 137) and took paper_closed to 167. In the eps and smoothing stages:
# 89 / 105 / 81 steps on the paper scenes, but 4.2 / 6.3 / 6.5 s against 3.4 / 4.2 / 8.1 (1.0-1.8 s of Omega
# solves), and eliminated trials only for a step that 3 ordinary halvings did not pass, 169 / 98 / 167; in every
# stage paper_open's first stage failed in 50 steps


def _stages(start: float, target: float, decades: float) -> list[float]:
    """start -> target (start > target) in equal steps in log, of at most ``decades`` decades: the values after
    start, the last one target itself; none where start <= target."""
    if start <= target:
        return []
    count = max(1, math.ceil(math.log10(start / target) / decades - 1e-9))
    return [start * (target / start) ** ((k + 1) / count) for k in range(count - 1)] + [target]


def pseudo_transient_path(problem: FluidityProblem, newton: Newton, result: ContinuationResult, log=None) -> bool:
    """From the first stage's flow: eps down to its target in pseudo-transient stages of
    PSEUDO_TRANSIENT_DECADES decades each (solvers.pseudo_transient, at the wide smoothing), each from the last
    converged flow's tangent predictor (PREDICTOR), then delta down to
    its target in stages of SMOOTHING_DECADES decades that start as Newton; a stage that fails within its
    budget (PSEUDO_TRANSIENT_BUDGET steps for eps, SMOOTHING_BUDGET for delta) or diverges
    (pseudo_transient.DIVERGENCE) is halved in log(eps) or log(delta), at most STAGE_CUTS times in a row.
    Whether it converged: if not, the state, eps and delta are the last converged stage's, for the
    continuations to go on from.

    Measured on Jop's cell (P1; benchmarks/nonlocal_cost.md compares the whole path with the continuations
    alone): one eps stage of 4 decades failed in the closed regime (H/R_s = 0.8) where two of 2 decades
    converged; delta in one jump from SMOOTHING_START took 28-39 steps where its continuation took 127-171
    Newton iterations, but failed at A = 0.1, where three stages converged (76 + 31 + 1 steps); at A = 0.48 and
    H/R_s = 0.5 three stages took 35 steps against 39 for the jump. On the paper scenes' graded meshes (P2 Omega,
    P1 g) the stage from 2.3e-3 to 3.9e-4 failed in 50 steps on paper_open and paper_transition, and its halves
    converged in 7 + 6 and 8 + 6, where the continuations from there had stalled (paper_open, at 1.6e-4); in
    stages of half a decade (SMOOTHING_DECADES) paper_open's converged without a cut. The smoothing's stages
    after the eps stages, although at the first stage's eps they took 32 steps on paper_closed as shipped
    against 78 at the target eps: an eps stage at a narrower delta then failed (with all five delta stages
    first the continuations failed too; with one first, 353 steps against 143; with two, more than 680 steps of
    failed and cut eps stages when it was stopped)."""
    scene = problem.scene
    scale = drive_scale(scene)
    start, target = float(problem.eps.value), scene.physics.regularisation_size * scale
    plan = [("eps", value, PSEUDO_TRANSIENT_TAU) for value in _stages(start, target, PSEUDO_TRANSIENT_DECADES)]
    plan += [("delta", value, NEWTON_TAU)
             for value in _stages(float(problem.model.smoothing.value), problem.smoothing_target, SMOOTHING_DECADES)]
    cuts = 0
    while plan:
        parameter, value, tau = plan.pop(0)
        constant = problem.eps if parameter == "eps" else problem.model.smoothing
        good, before = problem.state.x.array.copy(), float(constant.value)
        if parameter == "eps" and PREDICTOR:
            predicted = pseudo_transient.tangent_predictor(newton, constant, value)
            result.stages.append(predicted)
            if log:
                change = (" -> ".join(f"{r:.2e}" for r in predicted.residuals) or "its factorisation failed")
                log(f"non-local, tangent predictor to regularisation {value:.3e} 1/s: ||F|| {change} "
                    f"({predicted.reason.lower()})")
        constant.value = value
        budget = PSEUDO_TRANSIENT_BUDGET if parameter == "eps" else SMOOTHING_BUDGET
        stage = pseudo_transient.solve(newton, tau, budget, float(problem.eps.value))
        result.stages.append(stage)
        label = (f"regularisation {value:.3e} 1/s" if parameter == "eps" else f"smoothing {value:.3e}")
        if log:
            log(f"non-local, pseudo-transient, {label}: {stage.reason} in {stage.iterations} steps")
        if stage.converged:
            cuts = 0
            continue
        problem.state.x.array[:] = good
        problem.state.x.scatter_forward()
        constant.value = before
        if cuts < STAGE_CUTS:
            # half the stage in log(eps) or log(delta), then its other half
            cuts += 1
            plan[:0] = [(parameter, math.sqrt(before * value), tau), (parameter, value, tau)]
            continue
        if log:
            log(f"non-local: the pseudo-transient path failed; the continuations from {parameter} = {before:.3e}")
        return False
    return True


def continuation_path(problem: FluidityProblem, newton: Newton, result: ContinuationResult, log=None) -> None:
    """The continuations from the current flow (the first stage's, or the last converged pseudo-transient
    stage's): in eps, down to physics.regularisation_size (times the drive), as for the local law, at the wide
    smoothing; then in delta, down to its target, at the target eps (eps first: measured on Jop's cell, H/R_s = 0.5, 0.16 rad/s, delta first took 1016 Newton iterations
    against 302, to the same flow)."""
    scene = problem.scene
    s, scale = scene.solver, drive_scale(scene)
    start, target = float(problem.eps.value), scene.physics.regularisation_size * scale
    smoothing = problem.model.smoothing
    schedule = dict(factor=NONLOCAL_FACTOR, easy_iterations=0, max_cuts=s.max_cuts, log=log, result=result,
                    recover_iterations=RECOVER_ITERATIONS, predictor=True)
    try:
        with newton.iteration_budget(STAGE_BUDGET):
            # each from a converged field (a stage of 0 iterations), so that its first step can be cut too
            for parameter, first, last, label in (
                    (problem.eps, start, target, "non-local, regularisation {:.3e} 1/s"),
                    (smoothing, float(smoothing.value), problem.smoothing_target, "non-local, smoothing {:.3e}")):
                if first > last:
                    continuation(newton, parameter, first, last, label=label, **schedule)
    except ConvergenceError as err:
        raise ConvergenceError(f"{str(err).split('. Try')[0]}. {hint(scene)}") from None


# Pseudo-time steps a warm start may take before it counts as failed (then the path from rest). Measured: the warm
# starts that converged took 2 (the same scene), 9-13 (A x 1.1) and 4 (the annulus on cells twice as fine, the
# polish included) steps, and one 40 (an error bar's coarse level of Jop's cell at H/R_s = 0.7); those that failed
# took 38-60 of their budget of 60 before the path from rest (benchmarks/nonlocal_warm_starts.md: H + 0.005 R_s,
# the drive x 1.2, cells twice as fine; 4 of 5 coarse levels of benchmarks/nonlocal_error_bars; a --tolerance step
# of paper_open), a third of that solve's own steps and more
WARM_START_BUDGET = 20


def warm_start(problem: FluidityProblem, newton: Newton, source, result: ContinuationResult, log=None) -> bool:
    """Newton at the target eps and delta from ``source`` (a converged non-local Solution of a neighbouring
    scene or of a coarser mesh: any section that stretches onto this one, discretisation.transfer), Omega and g
    both scaled by the ratio of the drives, at most WARM_START_BUDGET steps. Whether it converged; if not, the
    state is left for a fresh start."""
    ratio = drive_scale(problem.scene) / drive_scale(source.scene)
    transfer(source.omega, problem.omega)
    transfer(source.fields["fluidity"], problem.fluidity)
    problem.state.x.array[problem.maps[0]] = ratio * problem.omega.x.array
    problem.state.x.array[problem.maps[1]] = ratio * problem.fluidity.x.array
    problem.state.x.scatter_forward()
    problem.bc.set(problem.state.x.array)
    stage = _solve_at_target(problem, newton, result, log, "non-local warm start", WARM_START_BUDGET)
    if stage.converged:
        problem.split()
    return stage.converged


def resolve(problem: FluidityProblem, newton: Newton, budget: int | None = None):
    """A re-solve at the current eps and delta from the current (nearly converged) state, such as after an
    update of the centripetal pressure or a warm start: at most ``budget`` (else twice solver.max_iterations)
    pseudo-time steps that start as Newton (NEWTON_TAU), whose round-off stop needs a settled step
    (pseudo_transient.SETTLED).
    Measured on paper_open: SNES's one-iteration re-solves, stopped at the round-off floor after any step, left
    an algebraic error (one more Newton correction) of 1.1e-6 R_s in W and 3.9e-6 in the torque."""
    return pseudo_transient.solve(newton, NEWTON_TAU, budget or 2 * problem.scene.solver.max_iterations,
                                  float(problem.eps.value))


def polish(problem: FluidityProblem, newton: Newton, result: ContinuationResult, log=None) -> None:
    """Full Newton steps from the converged state while they lower ||F|| (pseudo_transient.polish says why),
    recorded in ``result``; the collapsed Omega and g follow."""
    stage = pseudo_transient.polish(newton, eps=float(problem.eps.value))
    result.stages.append(stage)
    problem.split()
    if log:
        log(f"non-local, Newton polish: {stage.reason} after {stage.iterations} Newton iterations")


def _solve_at_target(problem: FluidityProblem, newton: Newton, result: ContinuationResult, log, label: str,
                     budget: int | None = None):
    """One solve from the current state at the scene's target eps (and the problem's delta, built at its
    target), with ``budget`` steps (else twice solver.max_iterations), recorded in ``result``: pseudo-time
    steps that start as Newton (NEWTON_TAU), or Newton itself where PSEUDO_TRANSIENT is off. Measured on Jop's
    cell at 0.0016 rad/s (P1, h = 2 d): the drive's stages took 19 + 13 steps against 38 + 60 (failed) + 13 + 23
    Newton iterations."""
    scene = problem.scene
    problem.eps.value = scene.physics.regularisation_size * drive_scale(scene)
    budget = budget or 2 * scene.solver.max_iterations
    if PSEUDO_TRANSIENT:
        stage = resolve(problem, newton, budget)
    else:
        with newton.iteration_budget(budget):
            stage = newton.solve(float(problem.eps.value))
    result.stages.append(stage)
    if log:
        unit = "steps" if stage.method == "pseudo-transient" else "Newton iterations"
        log(f"{label}: {stage.reason} in {stage.iterations} {unit}")
    return stage


DRIVE_KEYS = ("disc_angular_velocity", "ring_angular_velocity", "wall_angular_velocity",
              "inner_wall_angular_velocity")
START_INERTIAL_NUMBER = 1e-4  # I_drive of the reference drive that a slow or fast one starts from
# A drive above FAST_FACTOR x the reference's starts from the reference too. Measured on Jop's cell (P1, cells of a
# grain, H/R_s 0.3-0.9): from its own drive the path converged up to I_drive = 2.9e-4 (0.3 rad/s, d = 0.5 mm) and at
# 3.4e-4 once (d = 1.1 mm), and failed in all 10 cases from 3.4e-4 (0.35 rad/s) to 6.8e-4 (0.35-0.7 rad/s at d =
# 0.5 mm; d = 1.2-2 mm at 0.16 rad/s; H/R_s 0.3 and 0.7), where from the reference drive all 10 converged (81-204
# steps); at 10 (the former value) all of them failed. Between 1e-4 and 3e-4, 12 of 12 converged from their own
# drive, in 75-218 steps (3 of them from the reference drive: 114 / 91 / 200 steps against 79 / 115 / 130). A start
# that fails anyway is retried from the reference drive (at_reference_drive, solvers.steady.solve_nonlocal)
FAST_FACTOR = 3.0
RATE_STEP = 10.0  # the largest drive ratio between two stages of the continuation in the drive


def at_reference_drive(scene: Scene) -> Scene | None:
    """The scene with every wall's angular velocity scaled by one factor to I_drive = START_INERTIAL_NUMBER;
    None where it is driven so already."""
    current = drive_inertial_number(scene)
    if math.isclose(current, START_INERTIAL_NUMBER, rel_tol=1e-9):
        return None
    factor = START_INERTIAL_NUMBER / current
    return replace(scene, **{f"drive.{k}": getattr(scene.drive, k) * factor for k in DRIVE_KEYS})


def reference_drive(scene: Scene) -> Scene | None:
    """The scene at the reference drive (at_reference_drive), or None where I_drive is between
    START_INERTIAL_NUMBER and FAST_FACTOR times it (the solve then starts at its own drive).

    Why: the start (``start_from_local``) is the local law's flow. Its band narrows as the drive slows
    (W ~ Omega_0^0.31) while the non-local band does not: below I_drive ~ 1e-4 (Jop's cell at 0.016 rad/s and
    slower) Newton did not converge from it. In a fast drive the local law's regime can differ from the
    non-local one's (Jop's cell at 3.2 rad/s and H/R_s = 0.9 failed from it). The non-local flow changes
    little with the drive, so the reference drive's solution, scaled, is a good start (``change_drive``)."""
    if START_INERTIAL_NUMBER <= drive_inertial_number(scene) <= FAST_FACTOR * START_INERTIAL_NUMBER:
        return None
    return at_reference_drive(scene)


def change_drive(source: FluidityProblem, scene: Scene, section: SectionMesh, pressure, result: ContinuationResult,
                 log=None) -> tuple[FluidityProblem, Newton]:
    """Continuation in the drive: from ``source``'s converged flow to ``scene`` (the same cell, every wall
    scaled by one factor), in stages of at most RATE_STEP either way. Each stage starts from the last converged
    state times the drive ratio (Omega and g both scale with the drive in a rate-independent flow) and solves
    at the target regularisation and smoothing; a stage that fails is retried with the ratio's square root, at
    most solver.max_cuts times in a row."""
    target_rate, rate = drive_scale(scene), drive_scale(source.scene)
    state, problem, newton = source.state.x.array.copy(), source, None
    cuts, step = 0, 1.0
    while not math.isclose(rate, target_rate, rel_tol=1e-12):
        step = min(max(target_rate / rate, 1 / RATE_STEP), RATE_STEP) if cuts == 0 else step**0.5
        reached = math.isclose(step * rate, target_rate, rel_tol=1e-12)
        stage_scene = scene if reached else replace(
            scene, **{f"drive.{k}": getattr(scene.drive, k) * (step * rate / target_rate) for k in DRIVE_KEYS})
        problem, newton = build(stage_scene, section, pressure)
        problem.state.x.array[:] = state * step
        problem.state.x.scatter_forward()
        stage = _solve_at_target(problem, newton, result, log, f"non-local, drive {drive_scale(stage_scene):.3e} rad/s")
        if stage.converged:
            state, rate, cuts = problem.state.x.array.copy(), drive_scale(stage_scene), 0
            continue
        cuts += 1
        if cuts > scene.solver.max_cuts:
            raise ConvergenceError(f"the non-local model's continuation in the drive failed at "
                                   f"{drive_scale(stage_scene):.3e} rad/s: {stage.reason} after {stage.iterations} "
                                   f"Newton iterations, {cuts - 1} step cuts. {hint(scene)}")
    problem.split()
    return problem, newton


def torques(problem: FluidityProblem, residual_form) -> dict:
    """As solvers.steady.torques: every wall's reaction 2 pi F((Omega, g); (w_wall, 0)) and, for the driving
    wall, the stress measure 2 pi int (P / g+) r^3 dOmega/dn dl."""
    section, scene = problem.section, problem.scene
    comm = section.mesh.comm
    vector = dolfinx.fem.assemble_vector(residual_form)
    vector.scatter_reverse(dolfinx.la.InsertMode.add)
    W = problem.space
    owned = W.dofmap.index_map.size_local * W.dofmap.index_map_bs
    each = {name: 2 * math.pi * comm.allreduce(float(vector.array[:owned] @ indicator.x.array[:owned]),
                                               op=MPI.SUM)
            for name, indicator in problem.indicators.items()}
    return torque_record(section, scene, each, problem.omega, problem.viscosity())


def fields(problem: FluidityProblem) -> dict[str, dolfinx.fem.Function]:
    """g, mu = |gamma_dot| / g+ and g_loc(mu, P) as Functions of the fluidity's space (for solution.xdmf)."""
    Q = problem.fluidity.function_space
    out = {"fluidity": problem.fluidity}
    mu = problem.friction()
    for name, expression in (("friction", mu), ("local_fluidity", problem.model.local_fluidity(
        mu, problem.pressure, weakform.excess(problem.model, mu)))):
        f = dolfinx.fem.Function(Q, name=name)
        f.interpolate(dolfinx.fem.Expression(expression, Q.element.interpolation_points))
        out[name] = f
    return out


def fluidity_range(problem: FluidityProblem) -> dict[str, float]:
    """min and max of g over the dofs (1/s), over all ranks."""
    values = problem.fluidity.x.array
    comm = problem.section.mesh.comm
    return {"min": comm.allreduce(float(values.min(initial=np.inf)), op=MPI.MIN),
            "max": comm.allreduce(float(values.max(initial=-np.inf)), op=MPI.MAX)}
