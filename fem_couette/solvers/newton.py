"""Newton (PETSc SNES) and continuation in the regularisation size.

Newton from rest on a small regularisation stagnates (the viscosity ratio between plugs and bands is huge);
from a large regularisation (a Newtonian-like fluid) down to the target, each stage starts from the last
converged field and needs a few steps. The step in the regularisation grows when Newton is easy and is cut
(and the stage retried from the last converged field) when it fails.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
import weakref
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from fem_couette._backend import JIT_OPTIONS, MPI, PETSc, dolfinx, ufl
from fem_couette.errors import ConvergenceError, SolverOptionError
from fem_couette.interrupts import checkpoint, interrupt_deferred, pending

_REASONS = {v: k for k, v in vars(PETSc.SNES.ConvergedReason).items() if isinstance(v, int)}
_prefix_counter = itertools.count()


__all__ = ["ConvergenceError", "Newton", "SolverOptionError", "check_petsc_options", "continuation"]


def options_text(options: dict) -> str:
    return " ".join(f"-{k} {v}".strip() for k, v in options.items())


# What Newton configures (Newton.__init__), so that an option is tried on the objects it will meet.
_CHECK_BASE = {"snes_type": "newtonls", "snes_linesearch_type": "bt", "ksp_type": "preonly", "pc_type": "lu",
               "pc_factor_mat_solver_type": "mumps"}
_checked: set = set()


@contextmanager
def _silenced():
    """Standard output and error of the C level to /dev/null (-snes_view and monitors print there)."""

    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def _try_options(options: dict) -> tuple[PETSc.Error | None, list[str]]:
    """Configure and run a two-unknown SNES (F(x) = x - 1, identity Jacobian) with ``options`` on top of
    _CHECK_BASE: the PETSc error it raised, if any, and the options of ``options`` it never read."""
    prefix = f"fem_couette_check_{next(_prefix_counter)}_"
    database = PETSc.Options()
    merged = {**_CHECK_BASE, **options}
    for key, value in merged.items():
        database.setValue(prefix + key, value)
    A = PETSc.Mat().createAIJ([2, 2], nnz=1, comm=PETSc.COMM_SELF)
    A.setDiagonal(PETSc.Vec().createWithArray(np.ones(2), comm=PETSc.COMM_SELF))
    A.assemble()
    x, f = PETSc.Vec().createSeq(2, comm=PETSc.COMM_SELF), PETSc.Vec().createSeq(2, comm=PETSc.COMM_SELF)
    snes = PETSc.SNES().create(PETSc.COMM_SELF)
    snes.setOptionsPrefix(prefix)
    snes.setFunction(lambda snes, x, f: (x.copy(f), f.shift(-1.0)), f)
    snes.setJacobian(lambda snes, x, J, P: None, A)
    error = None
    try:
        with _silenced():
            snes.setFromOptions()
            snes.solve(None, x)
    except PETSc.Error as err:
        error = err
    unused = [key for key in options if not database.used(prefix + key)]
    for key in merged:
        database.delValue(prefix + key)
    for obj in (snes, A, x, f):
        obj.destroy()
    return error, unused


def check_petsc_options(options: dict) -> None:
    """Refuse, before any work, a PETSc option that SNES/KSP/PC/Mat never read (misspelt or unknown: PETSc
    itself only warns at exit) or one whose value PETSc rejects, naming it (SolverOptionError). Runs each new
    set of options once per process on a two-unknown problem, on every rank alike."""
    key = tuple(sorted(options.items()))
    if not options or key in _checked:
        return
    error, unused = _try_options(options)
    if unused:
        raise SolverOptionError(f"PETSc option -{unused[0]} is unknown or not used by fem-couette's solver "
                                f"(its options are those of SNES, KSP, PC and Mat: -snes_*, -ksp_*, -pc_*, -mat_*)")
    if error is not None:
        for name, value in options.items():
            if _try_options({name: value})[0] is not None:
                shown = f"-{name} {value}".strip()
                raise SolverOptionError(f"PETSc option {shown}: PETSc rejected "
                                        + (f"the value {value!r}" if value != "" else "it")
                                        + f" (PETSc error {error.ierr})")
        raise SolverOptionError(f"PETSc rejected the options {options_text(options)} together "
                                f"(PETSc error {error.ierr})")
    _checked.add(key)


def reason_name(reason: int) -> str:
    return _REASONS.get(reason, str(reason))


@dataclass
class Stage:
    eps: float
    converged: bool
    iterations: int  # Newton iterations, or pseudo-time steps (each one Jacobian and one factorisation)
    reason: str
    residuals: list[float]
    method: str = "newton"  # or "pseudo-transient", "polish" (Newton steps), "tangent predictor" (one
    # linear solve: its iteration is a Jacobian and a factorisation): solvers.pseudo_transient


@dataclass
class ContinuationResult:
    stages: list[Stage] = field(default_factory=list)

    @property
    def iterations(self) -> int:
        return sum(s.iterations for s in self.stages)


# unknowns: below, serial solves factorise with PETSc's own L D L^T or LU (nested dissection). Its first
# factorisation and 19 more cost least up to 3220 unknowns and MUMPS's from 5041, L D L^T and LU alike, on
# the local law's P2 and P3 systems (benchmarks/symmetric_factorisation.md). LU's threshold stays where
# benchmarks/lu_ordering.md put it, between 1463 and 5041: the LU systems are the non-local model's, whose
# paths are sensitive to round-off (its section 3) and whose studies were made with it
SMALL_SYMMETRIC_SYSTEM = 4000
SMALL_SYSTEM = 2000
# MUMPS analyses (orders) a sparsity pattern once; each step then pays the numeric factorisation, which no
# ordering changed: on paper_closed's non-local system (10851 unknowns, 1.9e5 nonzeros) 19-20 ms with ICNTL(7) =
# 0, 2, 3, 4, 5 or 7 alike, against 69 ms for PETSc's LU with nested dissection, and 13 ms for the Jacobian.
# The analysis is what the ordering changes: the enriched error bars' degree p + 1 solve (steady.enriched) has MUMPS
# order by AMF (approximate minimum fill, ICNTL(7) = 2) below LARGE_SYSTEM unknowns, whose first factorisation (the
# analysis with it) costs a third of the automatic choice's and whose numeric ones cost the same (benchmarks/lu_ordering.md: every ordering
# on P2, P3 and non-local systems of 466-73625 unknowns; the automatic choice cost least at 73625). Not every
# solve: with AMF everywhere the hard case at eps = 1e-9 Omega_0 with the centripetal pressure
# (benchmarks/error_bars_hard_cases.py) failed its fixed point (a change of 6.1e-7 Pa against 9.1e-8 after 100
# iterations; the automatic choice's met it at the 97th), and the non-local paths' steps moved by round-off
# (benchmarks/lu_ordering.md, section 3: paper_closed's over the orderings)
LARGE_SYSTEM = 50_000
AMF = 2  # MUMPS ICNTL(7)
# MUMPS's scaling off (ICNTL(8) = 0), for the enriched solve only (``scaled=False``): its L D L^T numeric
# factorisations of P3 on paper_open's mesh at levels -1 to 1 take 0.83-0.89 of the scaled ones' time
# (benchmarks/symmetric_factorisation.md), and over benchmarks/error_estimates' 40 level-0 meshes the enriched
# estimate's cost fell from a median of 1.50 to 1.43 of the solve (29 of 40 within 1.5, was 19), no solve
# failing and no discretisation part moving by more than 1.1e-4 of itself (one run, the two alternated per
# mesh; the benchmark made again with it: 1.42, 29 of 40). Not tried on every solve: the rows of a Jacobian
# span the plugs' viscosities (~ 1 / eps) and a solve from rest meets them far from its solution, where the
# enriched one starts at its degree-p neighbour, and where it fails the two-level estimate stands in
# (benchmarks/error_bars_hard_cases.md: the same 3 of 34 hard cases failed it with and without the scaling).
# Measured on the non-local path from rest (benchmarks/nonlocal_cost.py's 14 cases, solver.petsc_options
# mat_mumps_icntl_8 = 0, one run against the default): the factorisations took 0.81-0.87 of their time on
# paper_open and paper_transition (the same steps, two runs), but the steps moved by round-off, 1672 in all
# against 1584 (paper_closed 125 against 143; Jop's cell at H/R_s = 0.8, 90 -> 146; at 0.0016 rad/s, 183 ->
# 227), 88.8 s against 88.2 s: not set there
UNSCALED = 0  # MUMPS ICNTL(8)


def relative_asymmetry(A) -> float:
    """||A - A^T||_F / ||A||_F of an assembled PETSc matrix: round-off (~1e-16) for the local law's Jacobians,
    the promise on which steady.build asks for L D L^T (tests/test_symmetric_jacobian.py,
    benchmarks/symmetric_factorisation.py)."""
    difference = A.copy()
    difference.transpose()
    difference.axpy(-1.0, A)
    out = difference.norm() / A.norm()
    difference.destroy()
    return out


def factorisation_package(u, symmetric: bool = False) -> str:
    """MUMPS, except for a small serial system, where PETSc's own factorisation (nested dissection) has less
    overhead per factorisation, measured faster below SMALL_SYMMETRIC_SYSTEM (L D L^T) or SMALL_SYSTEM (LU)
    unknowns and slower above; PETSc's own is serial only."""
    V = u.function_space
    small = SMALL_SYMMETRIC_SYSTEM if symmetric else SMALL_SYSTEM
    return "petsc" if V.mesh.comm.size == 1 and _size(u) < small else "mumps"


def _size(u) -> int:
    V = u.function_space
    return V.dofmap.index_map.size_global * V.dofmap.index_map_bs


def factorisation_options(u, petsc_options: dict | None = None, amf: bool = False,
                          symmetric: bool = False, scaled: bool = True) -> dict:
    """The PETSc options of a direct solve of a system in u's space, ``petsc_options`` (the user's) on top: the
    factorisation, LU, or with ``symmetric`` L D L^T (PETSc's "cholesky": MUMPS's symmetric indefinite
    factorisation, SYM = 2, which pivots; PETSc's own is L D L^T without pivoting, for the positive definite
    systems it meets here), the package (factorisation_package) and its ordering (PETSc's nested dissection;
    MUMPS's automatic choice, or with ``amf`` AMF below LARGE_SYSTEM unknowns), the ordering set only for the
    package that reads it (PETSc warns at exit of an option never read). ``symmetric`` is the caller's promise
    that the Jacobian is symmetric: only its upper triangle is factorised. A pc_type of the user's chooses the
    factorisation, and the package follows it (LU asked for on a symmetric system: LU's threshold); a MUMPS
    option of the user's (mat_mumps_...) chooses MUMPS, whatever the size. Not
    ``scaled``: MUMPS does not scale the matrix (ICNTL(8) = UNSCALED; measured where UNSCALED is set)."""
    user = petsc_options or {}
    factorisation = user.get("pc_type", "cholesky" if symmetric else "lu")
    # a MUMPS option of the user's asks for MUMPS at any size (PETSc's own would leave it unread)
    chosen = ("mumps" if any(key.startswith("mat_mumps_") for key in user)
              else factorisation_package(u, factorisation == "cholesky"))
    options = {"ksp_type": "preonly", "pc_type": factorisation, "pc_factor_mat_solver_type": chosen, **user}
    package = options["pc_factor_mat_solver_type"]  # the user's, where given
    if package == "petsc":
        options.setdefault("pc_factor_mat_ordering_type", "nd")
    elif package == "mumps":
        if amf and _size(u) < LARGE_SYSTEM:
            options.setdefault("mat_mumps_icntl_7", AMF)
        if not scaled:
            options.setdefault("mat_mumps_icntl_8", UNSCALED)
    return options


class Newton:
    """SNES Newton with a backtracking line search and MUMPS LU on F(u; w) = 0 with exact Jacobian.

    Convergence is declared on the absolute residual norm ``atol`` (the caller scales it physically),
    with the relative tests switched off so that a warm start is not judged against its own small residual.
    ``bounds``: a converged field outside them is a failure (DIVERGED_OUT_OF_BOUNDS). Omega obeys a maximum
    principle, so a "solution" beyond the boundary values is spurious: with mu(I) saturating at mu_2 the law
    is rate-independent at large I, and Newton can land on fields with |Omega| ~ 1e150 and a small residual.
    ``amf``: MUMPS orders by AMF; ``symmetric``: the Jacobian is symmetric, factorised as L D L^T; not
    ``scaled``: MUMPS does not scale it (factorisation_options).
    """

    def __init__(self, F, u, bcs, atol: float, max_iterations: int = 30, petsc_options: dict | None = None,
                 jit_options: dict | None = None, bounds: tuple[float, float] | None = None, dual=None,
                 amf: bool = False, symmetric: bool = False, scaled: bool = True):
        check_petsc_options(dict(petsc_options or {}))  # a misspelt option fails here, by name, before any work
        self.u = u
        self.bounds = bounds
        self.atol = atol
        self.dual = dual  # a primal_dual.DualDirection: its Jacobian, and lambda updated after each step
        prefix = f"fem_couette_{next(_prefix_counter)}_"
        options = {
            "snes_type": "newtonls",
            "snes_linesearch_type": "bt",
            "snes_atol": atol,
            "snes_rtol": 1e-300,
            "snes_stol": 1e-300,
            "snes_max_it": max_iterations,
            "snes_max_funcs": 20 * max_iterations + 10,  # also for iteration_budget(2 x)
            "snes_divergence_tolerance": -1,
            "snes_error_if_not_converged": False,
            "ksp_error_if_not_converged": False,
        }
        if dual is not None:
            # lambda, not a line search, keeps the primal-dual step in check; bt halves it where it need not
            # (paper_transition: 64 iterations with full steps, 79 with bt).
            options["snes_linesearch_type"] = "basic"
        options.update(factorisation_options(u, petsc_options, amf, symmetric, scaled))  # the user's options on top
        J = dual.jacobian(F, ufl.TestFunction(u.function_space)) if dual is not None else ufl.derivative(F, u)
        self._args = (F, u, bcs, J, prefix, options, jit_options, max_iterations)
        self._budget = max_iterations
        self._rtol = 0.0  # solve()'s
        self.reset()

    @contextmanager
    def iteration_budget(self, iterations: int):
        """Newton solves inside the block may take ``iterations`` steps (rebuilt SNES included)."""
        default, self._budget = self._budget, iterations
        self._apply_budget()
        try:
            yield
        finally:
            self._budget = default
            self._apply_budget()

    def _apply_budget(self) -> None:
        self.snes.setTolerances(max_it=self._budget)
        self.snes.setConvergenceHistory(length=self._budget + 1, reset=True)

    def reset(self):
        """Fresh SNES, KSP and factorisation. After a failed solve (a NaN, a failed factorisation) PETSc
        keeps failure state in the PC: a later solve on the same objects can then report a bogus
        convergence at iteration 0, so a failed Newton is never reused."""
        F, u, bcs, J, prefix, options, jit_options, max_iterations = self._args
        try:
            with interrupt_deferred():
                self.problem = dolfinx.fem.petsc.NonlinearProblem(
                    F, u, bcs=bcs, J=J, petsc_options_prefix=prefix, petsc_options=options,
                    jit_options=JIT_OPTIONS if jit_options is None else jit_options)
        except PETSc.Error as err:
            # dolfinx pushed our prefix and set the options; undo both, or every later solve in this
            # process would silently run with a stale prefix.
            database = PETSc.Options()
            database.prefixPop()
            for key in options:
                database.delValue(f"-{prefix}{key}")
            raise SolverOptionError(
                f"solver.petsc_options: PETSc rejected {options_text(options)} (PETSc error {err.ierr})") from None
        self.snes = self.problem.solver
        self.snes.setTolerances(atol=self.atol, max_it=self._budget)
        self.snes.setConvergenceHistory(length=self._budget + 1, reset=True)
        # The SNES keeps its callbacks alive; bound methods would close a cycle SNES -> Newton -> SNES that
        # Python's collector cannot see through PETSc, leaking every solve's mesh, forms and MPI communicators
        # (15 per solve: MPICH's 2048 ran out after ~130 solves in one process).
        this = weakref.ref(self)
        self.snes.setConvergenceTest(lambda snes, it, norms: this()._converged(snes, it, norms))
        self._roundoff = False
        self._resume = False
        self._interrupts = []
        self._first_norm = math.inf
        if self.dual is not None:
            self.snes.setUpdate(lambda snes, it: this()._update_dual(snes, it))

    def _converged(self, snes, iteration, norms):
        """||F|| <= atol, or (after a step) ||F|| at round-off level: roundoff_floor() explains why a
        residual can stall above atol; stopping there saves the iterations spent on noise."""
        fnorm = norms[2]
        reasons = PETSc.SNES.ConvergedReason
        if self.interrupt_requested():
            return INTERRUPTED  # Newton.solve raises KeyboardInterrupt once SNES has returned
        if not math.isfinite(fnorm):
            return reasons.DIVERGED_FNORM_NAN
        if fnorm <= self.atol:
            return reasons.CONVERGED_FNORM_ABS
        if iteration == 0:
            self._first_norm = fnorm
        elif fnorm <= self._rtol * self._first_norm:
            return reasons.CONVERGED_FNORM_RELATIVE
        if iteration > 0 and fnorm <= self.roundoff_floor():
            self._roundoff = True
            return reasons.CONVERGED_FNORM_ABS
        if iteration >= snes.max_it:
            return reasons.DIVERGED_MAX_IT
        return reasons.CONVERGED_ITERATING

    def _update_dual(self, snes, iteration):
        """Called by SNES before each step's Jacobian."""
        if iteration == 0:
            self.dual.start(snes.getSolution(), self._resume)
        else:
            self.dual.advance(snes.getSolution())

    def solve(self, eps: float = math.nan, resume: bool = False, rtol: float = 0.0) -> Stage:
        """One Newton solve from the current field. ``resume``: that field solves a slightly different problem
        (primal_dual explains what this changes). ``rtol``: ||F|| <= rtol x its first value also converges
        (0: only atol and round-off do)."""
        self._roundoff = False
        self._resume = resume
        self._rtol = rtol
        # Ctrl-C stops SNES at its next convergence test: at most one Newton step later
        with self.interrupts_held():
            try:
                self.problem.solve()
                reason = self.snes.getConvergedReason()
            except PETSc.Error as err:  # a diverged linear solve can surface as an exception
                reason = PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE if err.ierr else -1
            finally:
                self._rtol = 0.0
        history, _ = self.snes.getConvergenceHistory()
        residuals = [float(v) for v in history]
        finite = np.all(np.isfinite(self.u.x.array)) and all(math.isfinite(v) for v in residuals)
        finite = bool(self.u.function_space.mesh.comm.allreduce(finite, op=MPI.LAND))
        if finite and (self._roundoff or (reason == PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH and residuals
                                          and residuals[-1] <= self.roundoff_floor())):
            reason = ROUNDOFF  # the residual cannot be evaluated more accurately than this
        if reason > 0 and finite and self.bounds is not None and not self._within_bounds():
            reason = OUT_OF_BOUNDS
        converged = reason > 0 and finite
        stage = Stage(eps, converged, int(self.snes.getIterationNumber()), reason_name(reason), residuals)
        if not converged:
            self.reset()
        return stage

    def parameter_tangent(self, parameter, step: float = 1e-3, in_log: bool = True):
        """t = -p du/dp (``in_log``: -du/dlog p; else t = -du/dp) of the converged field u in a parameter p (a
        dolfinx Constant, eps): F(u(p); p) = 0 differentiated in p gives J t = p dF/dp, with
        p dF/dp = (F(u; p (1 + d)) - F(u; p (1 - d))) / (2 d) at fixed u (d = ``step``; else J t = dF/dp, the
        same over p) and J the exact Jacobian at u (primal-dual's with lambda = g / s, where its extra
        term vanishes; a solve that converged in one step still has lambda = 0, the lagged-viscosity operator, with
        which omega_p's tangent in eps was 30-fold off and of the wrong sign, the torque's 5e4-fold).
        One assembly and factorisation; p and u are left as they were (the residuals are evaluated at a copy of
        u). Returns a PETSc vector the caller destroys; raises PETSc.Error where the factorisation fails."""
        x = self.u.x.petsc_vec.copy()
        plus, minus, tangent = x.duplicate(), x.duplicate(), x.duplicate()
        value = float(parameter.value)
        try:
            for sign, vector in ((1.0, plus), (-1.0, minus)):
                parameter.value = value * (1.0 + sign * step)
                self.snes.computeFunction(x, vector)
            parameter.value = value
            plus.axpy(-1.0, minus)
            plus.scale(1.0 / (2.0 * step) if in_log else 1.0 / (2.0 * step * value))  # p dF/dp or dF/dp
            if self.dual is not None:
                self.dual.start(x, resume=True)
            A = self.problem.A
            self.snes.computeJacobian(x, A, A)
            ksp = self.snes.getKSP()
            ksp.setOperators(A, A)
            ksp.solve(plus, tangent)
        except BaseException:
            tangent.destroy()
            raise
        finally:
            parameter.value = value
            for vector in (x, plus, minus):
                vector.destroy()
        return tangent

    def correction(self, fresh: bool = False):
        """One more Newton correction of the converged field: du = J^-1 F(u) with the last Jacobian's
        factorisation (a residual and a back substitution, no new LU), or with ``fresh`` the Jacobian at u
        (one assembly and LU more), as a dolfinx Function; u - du is the next iterate. Its effect on a
        quantity estimates the algebraic (Newton) error. Fresh also where the last solve took no iteration (a
        start that had converged already, such as a solve from its own result): it factorised nothing, and
        the linear solver may have no matrix at all (PETSc's "Not for unassembled matrix")."""
        du = dolfinx.fem.Function(self.u.function_space)
        residual = du.x.petsc_vec.duplicate()
        x = self.u.x.petsc_vec.copy()
        self.snes.computeFunction(x, residual)
        if fresh or self.snes.getIterationNumber() == 0:
            A = self.problem.A
            self.snes.computeJacobian(x, A, A)
            self.snes.getKSP().setOperators(A, A)
        self.snes.getKSP().solve(residual, du.x.petsc_vec)
        du.x.scatter_forward()
        for vector in (residual, x):
            vector.destroy()
        return du

    @contextmanager
    def interrupts_held(self):
        """A solve over which Ctrl-C and SIGTERM are held (interrupts.py says why): recorded for
        ``interrupt_requested``, and raised on leaving the block, under mpiexec on every rank together."""
        with interrupt_deferred() as self._interrupts:
            yield
        checkpoint(self.u.function_space.mesh.comm)

    def interrupt_requested(self) -> bool:
        """Ctrl-C during this solve, on any rank (all ranks must stop at the same iteration)."""
        comm = self.u.function_space.mesh.comm
        local = bool(self._interrupts) or pending()
        return comm.allreduce(local, op=MPI.LOR) if comm.size > 1 else local

    def roundoff_floor(self) -> float:
        """64 machine epsilons x ||J||_inf x ||Omega||_inf: below this a residual norm is round-off.

        With regularisations ~1e-9 Omega_0 the rigid zones have eta ~ mu_s P / eps ~ 1e12 Pa s, and the residual
        stalls at this level before reaching the torque tolerance; the line search then fails on noise.
        """
        jacobian = self.problem.A.norm(PETSc.NormType.NORM_INFINITY)
        size = self.problem.x.norm(PETSc.NormType.NORM_INFINITY)
        return 64 * np.finfo(float).eps * jacobian * size

    def _within_bounds(self) -> bool:
        lo, hi = self.bounds
        values = self.u.x.array
        comm = self.u.function_space.mesh.comm
        return (comm.allreduce(float(values.min(initial=np.inf)), op=MPI.MIN) >= lo
                and comm.allreduce(float(values.max(initial=-np.inf)), op=MPI.MAX) <= hi)


ROUNDOFF = 100  # reasons of our own, beyond PETSc's
OUT_OF_BOUNDS = -100
INTERRUPTED = -101
_REASONS[ROUNDOFF] = "CONVERGED_ROUNDOFF"
_REASONS[OUT_OF_BOUNDS] = "DIVERGED_OUT_OF_BOUNDS"
_REASONS[INTERRUPTED] = "DIVERGED_INTERRUPTED"


def continuation(newton: Newton, eps: dolfinx.fem.Constant, start: float, target: float, factor: float,
                 easy_iterations: int = 4, max_cuts: int = 6,
                 after_stage: Callable[[Stage], None] | None = None,
                 log: Callable[[str], None] | None = None,
                 result: ContinuationResult | None = None, resume: bool = False,
                 label: str = "regularisation {:.3e} 1/s", recover_iterations: int = 0,
                 predictor: bool = False, stepping_rtol: float = 0.0, final_rtol: float = 0.0) -> ContinuationResult:
    """Solve for eps = start, ..., target with automatic step control.

    Each stage divides eps by 1/factor. Easy stage (<= easy_iterations): factor <- factor^2, fairly easy
    (<= 2 easy_iterations): factor <- factor^1.5 (both bounded by 1e-4), so that a step cut is recovered.
    Failed stage: the field goes back to the last converged one and the step is shortened, factor <-
    sqrt(factor); after ``max_cuts`` cuts in a row, ConvergenceError. ``after_stage`` runs after each
    converged stage (e.g. a fixed-point update of the pressure). ``resume``: the first stage's Newton solve
    starts as Newton.solve(resume=True) does. ``label``: how a stage's parameter is named in the log and the
    error (any decreasing parameter: here the local and the non-local model's regularisations).
    ``recover_iterations``: a stage that needed at most this many iterations lets a cut step grow back,
    factor <- factor^1.5, never beyond the first ``factor`` (0: a cut step stays cut). ``predictor``: each
    stage starts from the secant extrapolation in log(eps) of the last two converged fields,
    u_1 + (u_1 - u_0) log(eps / eps_1) / log(eps_1 / eps_0), instead of u_1 (the step's first residual is then
    second order in the step, not first). ``stepping_rtol``: a stage above the target also converges where its
    residual has fallen by this factor (0: only at Newton's tolerance): a stage on the way is only the next
    one's start, and the last iterations of a stage are those the quantities barely move in. ``final_rtol``:
    the same for the stage at the target (for a solve whose quantities need less than Newton's tolerance).
    """
    result = ContinuationResult() if result is None else result
    first = len(result.stages)  # stages of earlier tries (a start at the target) are not this continuation's
    u = newton.u
    last_good = u.x.array.copy()
    before = None  # the converged field before last_good, and its eps (for the predictor)
    nominal = factor
    current, previous, cuts = start, None, 0
    while True:
        eps.value = current
        if predictor and before is not None:
            slope = math.log(current / previous) / math.log(previous / before[1])
            u.x.array[:] = last_good + slope * (last_good - before[0])
            u.x.scatter_forward()  # both fields carry the same wall data: so does the extrapolation
        stage = newton.solve(current, resume=resume and previous is None and cuts == 0,
                             rtol=stepping_rtol if current > target else final_rtol)
        result.stages.append(stage)
        if log:
            log(f"{label.format(current)}: {stage.reason} in {stage.iterations} Newton iterations")
        if stage.converged:
            cuts = 0
            if after_stage:
                after_stage(stage)
            if predictor and previous is not None:
                before = (last_good.copy(), previous)
            last_good[:] = u.x.array
            if current <= target:
                return result
            if previous is None and stage.iterations == 0:
                pass  # the start was already converged: nothing measured about the step yet
            elif stage.iterations <= easy_iterations:
                factor = max(factor**2, 1e-4)
            elif stage.iterations <= 2 * easy_iterations:
                factor = max(factor**1.5, 1e-4)
            elif stage.iterations <= recover_iterations:
                factor = max(factor**1.5, min(factor, nominal))
            previous, current = current, max(target, current * factor)
            continue
        u.x.array[:] = last_good
        u.x.scatter_forward()
        cuts += 1
        if previous is None or cuts > max_cuts:
            history = ", ".join(f"{r:.3e}" for r in stage.residuals)
            raise ConvergenceError(
                f"Newton failed at continuation stage {len(result.stages) - first} ({label.format(current)}): "
                f"{stage.reason} after {stage.iterations} iterations, {cuts - 1} step cuts; residuals [{history}]. "
                f"Try gentler continuation steps (a larger solver.continuation_factor, e.g. 0.1), "
                f"solver.newton = 'primal', a larger physics.regularisation_size, or a finer mesh.")
        factor = math.sqrt(current / previous)
        if factor > 1 - 1e-6:  # the step has shrunk to nothing: cutting it again would loop for ever
            raise ConvergenceError(f"Newton failed at continuation stage {len(result.stages) - first} "
                                   f"({label.format(current)}): {stage.reason}, and the step cannot be cut further")
        current = previous * factor
