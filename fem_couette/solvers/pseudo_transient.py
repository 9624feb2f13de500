"""Pseudo-transient continuation: F(u) = 0 reached by implicit pseudo-time steps that grow into Newton's.

Each step solves the Newton system with a damping term, (J(u_k) + D_k / tau_k) du = -F(u_k), where
D_k = |diag J(u_k)| gives every unknown a pseudo time step of its own (local time stepping, as in implicit
CFD solvers: rows of very different scales, such as the huge viscosities of rigid zones next to a shear
band, are damped alike). The step is u_{k+1} = u_k + lambda du, with lambda halved, at most
LINE_SEARCH_CUTS times, until ||F|| has grown by at most ACCEPTED_GROWTH. The method is not a descent
method: a small, damped step follows the pseudo-time path, on which ||F|| may rise for a while. tau follows
the switched evolution relaxation (Mulder & van Leer, J. Comput. Phys. 59, 1985), tau_{k+1} = tau_k
max(2, ||F_k|| / ||F_{k+1}||) after a full step; it halves after a shortened step and shrinks tenfold after
a rejected one (the field is then left where it was). As tau grows the step becomes Newton's, and the last
steps converge quadratically (Kelley & Keyes, SIAM J. Numer. Anal. 35, 1998). A stage whose ||F|| has grown
to DIVERGENCE times the least it reached has left the path: it stops (DIVERGED_DTOL) rather than spend its
budget.

A stage in a parameter (eps) can start from the converged state of the last one extrapolated along its tangent
(``tangent_predictor``): one linear solve with the Jacobian.

The steps reuse a :class:`~fem_couette.solvers.newton.Newton`'s residual, Jacobian, linear solver, its
convergence test (absolute ``atol``, or ||F|| at round-off, Newton.roundoff_floor, after a step: here once
the last full step was below SETTLED too, or after two steps from the floor; a stage that stepped from the
floor and then spent its budget or diverged on noise ends at its best state, also at round-off) and its Ctrl-C
handling (``Newton.interrupts_held``); the result is a ``Stage`` like a Newton solve's. Below the floor ||F||
is noise, so the line search measures growth from the floor.
"""

from __future__ import annotations

import math

import numpy as np

from fem_couette._backend import MPI, PETSc, dolfinx
from fem_couette.solvers.newton import INTERRUPTED, ROUNDOFF, Newton, Stage, reason_name

ACCEPTED_GROWTH = 1.2  # ||F|| may grow by this factor in one step (a monotone test stalled: see solve())
# Not kept, measured on the non-local paper scenes as shipped (97 / 102 / 143 steps with the above): in the stages
# that start as Newton, Deuflhard's natural monotonicity test instead (a length accepted where the simplified
# correction J^-1 F(u - lambda du), in a norm scaled by each field's largest value, is at most 1 - lambda / 4 of
# du; a step none passes ends the stage) took 112 / 135 / 130, and a length accepted by either test 824 / 269 /
# 166; the fluidity's nodal values moved as g exp(-lambda du_g / g) where the step lowers them (a log update that
# keeps g > 0) took 306 / 438 / 355; a GMRES solve preconditioned by the LU of an earlier step's matrix,
# refactorised after 10 or 30 iterations, refactorised at 131 of 153 steps or took 16.9 s against 8.2 s
# (paper_closed): the matrix changes too much from one step to the next
LINE_SEARCH_CUTS = 8  # halvings of lambda before a step is rejected
# Not kept: a shortened step's length lambda also tried at sqrt(2) lambda, the lower ||F|| kept (one residual
# more a shortened step): 101 / 102 / 204 steps on the paper scenes as shipped against 97 / 102 / 143
GROWTH = 2.0  # the least factor on tau after a full step
# Not kept: a shortened step of length lambda setting tau to at most lambda / (1 - lambda) (the unknowns' own
# damping in place of a global one: the smoothing's stages, which start as Newton at tau = 1e10, crawl at lambda
# = 1/4 for up to 13 steps, paper_closed's first one from ||F|| = 4.9e-4 to 1.5e-4): on the paper scenes as
# shipped paper_open failed and the others took 515 and 566 steps, against 97 / 102 / 143
TAU_MAX = 1e14  # tau beyond this is Newton's step to round-off
# ||F|| / its least value in the stage beyond which the steps have left the path. Measured on the non-local
# model's stages (14 cases of benchmarks/nonlocal_cost.py): a failed smoothing stage's ||F|| rose steadily,
# 13 % a step, to 5-40 times its least value by the budget of 50 steps, while stages that converged rose
# to at most 2-3 times; at 3 a failed stage stopped after 22-29 steps, at 4 after 24-45 (paper_closed: 20
# steps more), and at 2 a converging eps stage stopped (284 steps in all against 96). Not kept either, from the
# step lengths of the 14 cases' stages (3 failed, 71 of their 1584 steps): a stop after 3 steps in a row at
# lambda <= 1/32 would have saved 26 steps and stopped a stage that converged; at 1/64, 15 and the same stage
DIVERGENCE = 3.0
# ||lambda du||_inf / ||u||_inf of the last step below which ||F|| at round-off (Newton.roundoff_floor) means
# converged; a larger step there converges after one more step from the floor. The floor scales with ||J||_inf,
# which the rigid zones' viscosities set, so the fluid rows can still move at it: measured (Jop's cell, P1, h =
# 2 d), a last smoothing stage that started below the floor stopped after one step of 1.2e-5 ||u||, and one
# more Newton correction moved W by 1.5e-5 R_s and the torque by 4.6e-6 relative; stages that ended with steps
# of 4e-7 ||u|| moved by 1e-9
SETTLED = 1e-6
# Newton steps that polish a converged state (polish): at most this many. Measured on the non-local model
# (Jop's cell, A = 0.1, P1, h = d): the last smoothing stage stopped at ||F|| = 9.1e-8, under its round-off floor
# of 2.4e-7 (64 eps ||J|| ||u|| is loose there by three decades: an earlier stage reached 3.2e-11), with an
# algebraic error (one more Newton correction) of 4.4e-5 R_s in W. Two Newton steps lowered ||F|| to 5.4e-9 and
# moved W by 4.37e-5 and then 1.4e-7 (one more correction: 2e-10); the third raised ||F|| and was dropped. With
# the halvings (benchmarks/nonlocal_error_bars.md) all 3 steps were kept on each of the paper scenes and both A
# cases: near round-off a halved step lowers ||F|| by noise, at the cost of the third factorisation; paper_open's
# omega_p, whose full step had been dropped, moved by 5.7e-4 of itself, its algebraic part from 1.0e-3 to 9e-5
POLISH_STEPS = 3


def _residual_norm(snes, vector, b) -> float:
    """||F(vector)||, F left in ``b``."""
    snes.computeFunction(vector, b)
    return b.norm()


def _halving(snes, x, du, trial, b, bound: float, strict: bool = False) -> tuple[float, float] | None:
    """The line search of the steps and of the polish: trial = x - lambda du for lambda = 1, 1/2, ... (at most
    LINE_SEARCH_CUTS halvings), the first whose ||F|| is finite and at most ``bound`` (below it, ``strict``).
    Returns (lambda, ||F||), F(trial) in ``b``; None where no length passes (``b`` then holds F of the last
    trial)."""
    step = 1.0
    for _ in range(LINE_SEARCH_CUTS + 1):
        trial.waxpy(-step, du, x)
        candidate = _residual_norm(snes, trial, b)
        if math.isfinite(candidate) and (candidate < bound if strict else candidate <= bound):
            return step, candidate
        step *= 0.5
    return None


def at_roundoff(newton: Newton, factor: float = 1.0) -> bool:
    """Whether ||F(newton.u)|| is within ``factor`` times the round-off floor (Newton.roundoff_floor, of the last
    Jacobian), where no step can tell a better field from a worse one."""
    problem = newton.problem
    dolfinx.fem.petsc.assign(newton.u, problem.x)
    return _residual_norm(newton.snes, problem.x, problem.b) <= factor * newton.roundoff_floor()


def solve(newton: Newton, tau0: float, budget: int, eps: float = math.nan) -> Stage:
    """At most ``budget`` pseudo-time steps from newton.u, starting at tau = ``tau0`` (in units of each
    unknown's own diagonal: tau0 = 1 damps the first step by half, a large tau0 starts as Newton).

    Measured on Jop's cell (P1, cells of 1-2 grains, non-local model at the target regularisation): with a
    monotone line search (||F|| must decrease) the steps stalled at ||F|| ~ 5e-3 for 100 steps, lambda = 1/256;
    letting ||F|| grow by 20 % a step, the same solve converged in 44 steps."""
    problem = newton.problem
    snes = newton.snes
    comm = newton.u.function_space.mesh.comm
    x, b, A = problem.x, problem.b, problem.A
    du, trial, best = x.duplicate(), x.duplicate(), x.duplicate()
    ksp = snes.getKSP()
    dolfinx.fem.petsc.assign(newton.u, x)
    residuals: list[float] = []

    tau, reason, steps = tau0, None, 0
    floor, settled, from_floor = 0.0, False, 0  # round-off's ||F||; the last step below SETTLED; steps from the floor
    with newton.interrupts_held():  # a Ctrl-C is raised on leaving it, on every rank together
        try:
            fnorm = _residual_norm(snes, x, b)
            residuals.append(fnorm)
            x.copy(best)
            least = fnorm  # ||F(best)||
            while reason is None:
                if newton.interrupt_requested():
                    reason = INTERRUPTED
                    break
                if not math.isfinite(fnorm):
                    reason = PETSc.SNES.ConvergedReason.DIVERGED_FNORM_NAN
                    break
                if fnorm <= newton.atol:
                    reason = PETSc.SNES.ConvergedReason.CONVERGED_FNORM_ABS
                    break
                if steps >= budget:
                    reason = PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT
                    break
                if fnorm > DIVERGENCE * max(min(residuals), floor):
                    reason = PETSc.SNES.ConvergedReason.DIVERGED_DTOL
                    break
                snes.computeJacobian(x, A, A)
                floor = newton.roundoff_floor()
                at_floor = fnorm <= floor
                if steps > 0 and at_floor and (settled or from_floor >= 2):
                    reason = ROUNDOFF
                    break
                from_floor += at_floor
                diagonal = A.getDiagonal()
                diagonal.abs()
                diagonal.scale(1.0 / tau)
                A.setDiagonal(diagonal, addv=PETSc.InsertMode.ADD_VALUES)
                diagonal.destroy()
                ksp.setOperators(A, A)
                ksp.solve(b, du)  # b = F(x): the step is x - lambda du
                steps += 1
                # below the floor ||F|| is round-off: it cannot tell a better field from a worse one
                found = _halving(snes, x, du, trial, b, ACCEPTED_GROWTH * max(fnorm, floor))
                if found is not None:
                    step, candidate = found
                    settled = step == 1.0 and (du.norm(PETSc.NormType.NORM_INFINITY)
                                               <= SETTLED * x.norm(PETSc.NormType.NORM_INFINITY))
                    trial.copy(x)
                    fnorm = candidate
                    tau = min(tau * max(GROWTH, residuals[-1] / fnorm), TAU_MAX) if step == 1.0 else tau * 0.5
                else:
                    settled = False
                    fnorm = _residual_norm(snes, x, b)  # b holds F(x) again for the next step
                    tau *= 0.1
                residuals.append(fnorm)
                if fnorm < least:
                    x.copy(best)
                    least = fnorm
            if reason in (PETSc.SNES.ConvergedReason.DIVERGED_DTOL, PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT) \
                    and from_floor > 0 and least <= floor:
                # it stepped from the round-off floor, then wandered on noise without the settled step that stops
                # it there: its best state is as converged as the residual can tell. Measured on paper_open as
                # shipped at 1 rad/s, H/R_s = 0.4 (paper/NONLOCAL.md's hard cases): the drive stages from 0.29
                # rad/s reached 0.8-1.5 times the floor, rose to DIVERGED_DTOL, and the continuation in the drive
                # cut its step to 2 % and failed; ended at their best states it converged (951 steps, algebraic
                # errors 3e-8 - 7e-7), and at 0.005 rad/s, H/R_s = 0.6, in 1090 steps against 1692. No stage of
                # benchmarks/nonlocal_cost.py's 14 cases ends so: their steps are unchanged
                best.copy(x)
                residuals.append(least)  # the last residual is the state's, as after any stage
                reason = ROUNDOFF
        except PETSc.Error as err:  # a failed factorisation
            reason = PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE if err.ierr else -1
        finally:
            dolfinx.fem.petsc.assign(x, newton.u)
            newton.u.x.scatter_forward()
            for vector in (du, trial, best):
                vector.destroy()
    finite = bool(comm.allreduce(bool(np.all(np.isfinite(newton.u.x.array))), op=MPI.LAND))
    converged = reason > 0 and finite
    stage = Stage(eps, converged, steps, reason_name(reason), residuals, method="pseudo-transient")
    if not converged:
        newton.reset()  # as after a failed Newton solve: no failure state kept in the linear solver
    return stage


TANGENT_STEP = 1e-3  # relative step of the central difference in the parameter


def tangent_predictor(newton: Newton, parameter, value: float) -> Stage:
    """Move newton.u, a converged state at parameter = p0 (a dolfinx Constant, eps here), to the first-order
    prediction of the state at p = ``value``, and leave the parameter there:

        u(p) ~ u(p0) + (p - p0) du/dp,   J(u(p0)) du/dp = -dF/dp   (F(u(p); p) = 0 differentiated in p),

    with the tangent of Newton.parameter_tangent (a central difference of step TANGENT_STEP p0). The
    prediction is kept only where it lowers ||F(.; value)|| below that of the unchanged state (else u is left
    as it was). Linear in p, not in log p: the plugs creep in proportion to eps, and the regularisation error
    of the band is O(eps), so u is close to linear in eps down to eps = 0 (a prediction linear in log eps,
    4.6 times longer for two decades, raised ||F|| and its stage failed on paper_open). Returns a Stage of one
    iteration (one Jacobian and one factorisation), its residuals ||F|| before and after (none where the
    factorisation failed), reason PREDICTED or NOT_KEPT."""
    problem = newton.problem
    snes = newton.snes
    x, b = problem.x, problem.b
    start = float(parameter.value)
    dolfinx.fem.petsc.assign(newton.u, x)
    with newton.interrupts_held():
        try:
            tangent = newton.parameter_tangent(parameter, TANGENT_STEP, in_log=False)  # -du/dp
        except PETSc.Error:  # a failed factorisation: the state as it was, at the new parameter
            newton.reset()
            parameter.value = value
            return Stage(float(value), True, 1, "NOT_KEPT", [], method="tangent predictor")
        parameter.value = value
        before = _residual_norm(snes, x, b)
        trial = x.copy()
        trial.axpy(start - value, tangent)  # u + (value - start) du/dp
        after = _residual_norm(snes, trial, b)
        kept = math.isfinite(after) and after < before
        # computeFunction copies its argument into newton.u: put back the state kept
        dolfinx.fem.petsc.assign(trial if kept else x, newton.u)
        newton.u.x.scatter_forward()
        for vector in (trial, tangent):
            vector.destroy()
    return Stage(float(value), True, 1, "PREDICTED" if kept else "NOT_KEPT", [before, after],
                 method="tangent predictor")


def polish(newton: Newton, budget: int = POLISH_STEPS, eps: float = math.nan) -> Stage:
    """Newton steps u <- u - lambda J(u)^-1 F(u) from a converged state, lambda = 1 or the first of its
    LINE_SEARCH_CUTS halvings that lowers ||F||: at most ``budget``, stopping at the first step none of whose
    lengths does (ROUNDOFF: ||F|| is then round-off) or at atol.

    Why: the stages' round-off stop (64 eps ||J||_inf ||u||_inf, Newton.roundoff_floor) can be met far above
    the residual's actual round-off, where the stiff rows of the rigid zones set ||J||_inf, and a stage that
    ends there with damped steps leaves an algebraic error; where the state is at round-off already, the
    first step does not lower ||F|| and is dropped, the state unchanged (POLISH_STEPS gives the measurement).
    The halvings: with full steps only, the two-grain cell with a round-off floor 1000 times too high
    (tests/test_pseudo_transient.py) ended at ||F|| = 1.5e-5 with W 2.5e-4 R_s off, and its full step raised
    ||F||; with them three steps brought W to 3e-9 and the torque from 8.7e-5 to 2.9e-7 relative.
    Each step, dropped ones included, costs a Jacobian and a factorisation and is counted in the Stage. The
    result is always converged: a state that was.

    What it leaves, measured after the polish on benchmarks/nonlocal_cost.py's 14 cases (default path): one more
    Newton correction of 7e-14 - 8e-10 ||u||_inf on 8 of them, 3.4e-9 on paper_open, and 2.5e-8 - 1.0e-6 on 5
    whose polish lowered ||F|| by a few % a step, below the round-off floor (Jop's cell at 0.0016 rad/s: 7.4e-8
    -> 7.2e-8, floor 2.6e-7); there the error bars' algebraic part (that correction's change of each quantity)
    was at most 1.1e-7 in omega_p / Omega_0, 6.6e-8 R_s in W and 5e-6 of the torque: noise in directions the
    quantities barely see. Where a state only looks converged the algebraic part says so: on paper_transition
    reached with the first and eps stages' smoothing at 30 b I_drive instead of 100 (a path variant,
    benchmarks/nonlocal_path_variants.md) the stages ended at ||F|| = 8.1e-7 under a floor of 8.0e-7, where the
    Newton step raised ||F|| at every length tried (1 to 1/100) and from which pseudo-time steps at tau0 = 1 or
    1e10 diverged; its omega_p / Omega_0 was 4.2e-4 off the default path's flow (||F|| = 6e-14 on the same
    mesh), and its algebraic part 4.2e-4."""
    problem = newton.problem
    snes = newton.snes
    x, b, A = problem.x, problem.b, problem.A
    du, trial = x.duplicate(), x.duplicate()
    ksp = snes.getKSP()
    dolfinx.fem.petsc.assign(newton.u, x)

    reason, steps, residuals = PETSc.SNES.ConvergedReason.CONVERGED_ITS, 0, []
    with newton.interrupts_held():
        try:
            fnorm = _residual_norm(snes, x, b)
            residuals.append(fnorm)
            while steps < budget:
                if newton.interrupt_requested():
                    reason = INTERRUPTED
                    break
                if fnorm <= newton.atol:
                    reason = PETSc.SNES.ConvergedReason.CONVERGED_FNORM_ABS
                    break
                snes.computeJacobian(x, A, A)
                ksp.setOperators(A, A)
                ksp.solve(b, du)  # b = F(x)
                steps += 1
                found = _halving(snes, x, du, trial, b, fnorm, strict=True)
                if found is None:
                    reason = ROUNDOFF
                    break
                trial.copy(x)
                fnorm = found[1]
                residuals.append(fnorm)
        except PETSc.Error:  # a failed factorisation: the state stays the last accepted one
            reason = ROUNDOFF
            newton.reset()
        finally:
            dolfinx.fem.petsc.assign(x, newton.u)
            newton.u.x.scatter_forward()
            for vector in (du, trial):
                vector.destroy()
    return Stage(eps, reason != INTERRUPTED, steps, reason_name(reason), residuals, method="polish")

