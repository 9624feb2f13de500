"""Error bars of a solve's quantities of interest, and solves refined until they meet a requested accuracy.

Each quantity q of a solution on a mesh of size h and element degree p carries three estimated errors, kept
apart because they have different cures:

- discretisation (the two-level estimate: solver.error_estimate = "two-level", and the non-local model's):
  the same scene on a mesh ``COARSENING`` times coarser, Newton warm from the fine field, gives q_H; if
  q_h - q* ~ C h^p then

      e_h ~ |q_h - q_H| / ((H/h)^p - 1),

  p the element degree, at most SINGULAR_ORDER on a no-slip bottom (assumed_order);

- regularisation: if the effect of eps is linear in eps, e_eps ~ eps |dq/deps|: for the local law from the
  tangent of the fine solve's Newton system (steady.regularisation_limit: one factorisation, no second solve);
  for the non-local model (and a local solve run without error bars, which has no tangent) the secant of the
  coarse solve again at ``REGULARISATION_FACTOR`` eps (warm), |q_H(k eps) - q_H(eps)| / (k - 1), plus that of
  its smoothing delta of |mu - mu_s| and (mu - mu_s)^+, a third warm solve at k delta:
  |q_H(k delta) - q_H(delta)| / (k^p - 1) with p = SMOOTHING_ORDER = 1 (delta^2 only as delta -> 0: its comment).
  Not the tangents there: on Jop's cell (P1, cells of 2 grains) they differed from the secants of solves at 2
  eps and 2 delta by factors of 1.3-4 and in one sign (the band's centre in eps), the non-local flow being far
  from linear in eps or in delta at the solve's values;
- algebraic: one more Newton correction of the fine field (the last Jacobian's factorisation, one residual;
  for the non-local model the Jacobian at the converged state): e_alg ~ |q(u - J^-1 F(u)) - q(u)|.

With solver.error_estimate = "enriched", and by default ("auto") wherever it applies (the local law at degree
p <= 2), the first two parts come instead from a warm solve of degree p + 1 on the same mesh (steady.enriched),
at ``ENRICHED_FACTOR`` eps (a stepping stone) and then at eps:

- discretisation: e_h ~ |q_h - q_h^(p+1)| / (1 - (p / (p + 1))^(2 s)) (enriched_scale), s the order
  assumed_order gives the two-level estimate. The richer solution has an error of its own, of q_h's sign
  wherever the disc edge's velocity jump or a yield surface limits both degrees: where the h-version
  converges as h^s, the p-version on a fixed mesh converges as p^(-2 s) (Babuska & Suri, SIAM J. Numer. Anal.
  24, 1987), so e_(p+1) = (p / (p + 1))^(2 s) e_p and q_h - q_h^(p+1) = (1 - (p / (p + 1))^(2 s)) e_h;
- regularisation: eps |dq/deps| from the tangent of the fine solve's own Newton system, as for the two-level
  estimate: it is q_h's regularisation error. The tangent of the degree p + 1 solve, eps |dq^(p+1)/deps|, is
  taken where the fine solve has none (a solve run without solver.error_bars); on 12 meshes (8 of
  benchmarks/error_estimates, four demo scenes) the two differed by factors 0.19-2.8 for omega_p, the surface
  centre and the torque, the whole bars by 0.72-1.06, and the degree p + 1 one cost 0.05-0.23 s against
  0.03-0.12 s.

Where that solve fails, the two-level estimate is used (the note says so).

``error`` is their sum. benchmarks/error_estimates.py measures the effectivity (estimate / true error against
a converged Richardson reference) over many scenes; docs/convergence.md says how to read the bars.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, fields

from fem_couette._backend import MPI
from fem_couette.analysis.quantities import Quantities
from fem_couette.errors import ConvergenceError
from fem_couette.model.scene import ERROR_BAR_QUANTITIES, Scene, error_estimate, replace, scale_mesh_sizes
from fem_couette.solvers.steady import Solution, enriched, solve

COARSENING = 2.0  # H / h of the estimate's coarse mesh: 4x fewer cells, so the estimate costs ~1/4 of the solve
# The order assumed where the bottom is no-slip: the velocity jumps where the disc meets the ring (or a moving wall
# meets the bottom), a corner singularity that holds the quantities below the smooth-solution order p. How far
# below depends on the cells at that corner: benchmarks/error_estimates.md ("Observed orders": the median over
# its references' Richardson triples) measured 1.56 with cells of 0.5 d there (the built-in mesh default) and
# 2.47 with 0.05 d (the paper scenes). The lower one is kept: an order assumed too high under-estimates the
# error, and a --tolerance solve would stop short of its accuracy. A frictionless bottom has no corner: p.
SINGULAR_ORDER = 1.5
REGULARISATION_FACTOR = 4.0
# The enriched estimate's first solve is at this many eps: from the degree-p field, Newton at 4 eps failed in 30
# iterations on Jop's cell at H/R_s = 0.72, 0.16 rad/s, where at 10 eps it converged in 14 (one run each). Scanned
# on the 40 level-0 meshes of benchmarks/error_estimates (benchmarks/enriched_algebraic.md): 10 took 804 Newton
# iterations in all, at most 35 on a mesh; 3 and 5 took fewer on most meshes (medians 18 and 19.5 against 20) but
# up to 104 and 56 on others (884 and 892 in all), 30 took 1147
ENRICHED_FACTOR = 10.0
# Its stages stop where their residual has fallen this much (first at 10 eps, then at eps); the field then takes
# one more Newton correction (steady.enriched). The first is only the start of the second. Measured on the 80
# meshes of benchmarks/error_estimates (benchmarks/enriched_algebraic.md): |q_h - q^(p+1)| within 5.6 % of its
# value with the second stage run to round-off for the torque, 1.1 % for the others, with 1542 Newton iterations
# against 1792; without the correction the torque's was up to 17.6 % off (9 meshes above 5 %): the reaction
# torque is the residual's own moment at the disc. The first stop scanned on the 40 level-0 meshes (the same
# report): 1e-1 and 3e-2 took 800 and 805 iterations in all against 804 (medians 17 and 18 against 20, but up to
# 52 and 56 on a mesh against 35) and 47.5 and 45.5 s against 44.4 s; 1e-3 took 932
ENRICHED_RTOLS = (1e-2, 1e-3)
# The order in delta assumed by the non-local smoothing's part. |x| and x^+ are changed by O(delta) only within
# |mu - mu_s| < delta, a layer of width O(delta), so delta^2 as delta -> 0; at the solves' delta the quantities
# are not there yet. Measured with polished solves (solvers.pseudo_transient.polish), the change from delta to
# 4 delta over that from delta / 4 to delta: 4.9-6.4 in R_c, W and the torque on Jop's cell (P1, h = 2 d,
# 0.16 rad/s), 2.9-7.8 in R_c and W on paper_open and paper_transition as shipped (and 11-14 one step closer to
# 0; omega_p 3 and 30, the torque of paper_transition -8.7, paper_open's omega_p and torque not monotone in
# delta), against 4^2 = 16 for delta^2. The 20-26 that chose order 2 were measured on an earlier path; today's
# gives 4.9-6.4 with or without the polish, and the test's reference (the delta / 16 solve) had stopped early:
# polished, its R_c moved by 4.5e-7. Scored against q(delta) - q(delta / 16) on 10 of those (paper_open's omega_p
# and torque left out), |q(4 delta) - q(delta)| / (4^p - 1) with p = 1 was within [1/3, 3] in 8 (omega_p
# over-estimated 8-9 times: it falls faster, 27 times per factor 4 on the two-grain cell), with p = 2 in 7, and
# its 3 others under-estimates, down to 0.18 (an order assumed too high under-estimates; too low, it errs wide)
SMOOTHING_ORDER = 1.0
QUANTITIES = ERROR_BAR_QUANTITIES
METHOD = (f"two-level: |q_h - q_H| / ((H/h)^p - 1) with H = {COARSENING:g} h (warm solve), p the degree, at most "
          f"{SINGULAR_ORDER:g} on a no-slip bottom; regularisation eps |dq/deps| (the tangent of the Newton solve); "
          f"algebraic: one more Newton correction")
SECANT_METHOD = (f"two-level: |q_h - q_H| / ((H/h)^p - 1) with H = {COARSENING:g} h (warm solve), p the degree, at "
                 f"most {SINGULAR_ORDER:g} on a no-slip bottom; regularisation "
                 f"|q_H({REGULARISATION_FACTOR:g} eps) - q_H(eps)| / {REGULARISATION_FACTOR - 1:g} (non-local: plus "
                 f"|q_H({REGULARISATION_FACTOR:g} delta) - q_H(delta)| / "
                 f"{REGULARISATION_FACTOR**SMOOTHING_ORDER - 1:g} of the smoothing delta); algebraic: one more "
                 f"Newton correction")


ENRICHED_METHOD = ("enriched: |q_h - q_h^(p+1)| / (1 - (p / (p + 1))^(2 s)) with q^(p+1) a warm solve of degree "
                   f"p + 1 on the same mesh, s the degree, at most {SINGULAR_ORDER:g} on a no-slip bottom (the "
                   "p-version's rate twice the h-version's); regularisation eps |dq/deps| (the tangent of the "
                   "solve's Newton system; of the degree p + 1 solve's where it has none); algebraic: one more "
                   "Newton correction")


class ToleranceError(ConvergenceError):
    """The requested accuracy was not reached within the cell or time budget (exit code 3, as a failed
    solve)."""


@dataclass(frozen=True)
class Estimate:
    """One quantity with its error bar: ``value`` on the fine mesh, ``error`` = ``discretisation`` +
    ``regularisation`` + ``algebraic`` (each None where it could not be estimated), in the quantity's unit
    (analysis.quantities.UNITS)."""

    value: float | None
    error: float | None
    discretisation: float | None
    regularisation: float | None
    algebraic: float | None
    method: str = METHOD

    def row(self) -> dict:
        """The estimate as a plain dict (results.json)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class ErrorBars:
    """The Estimate of each studied quantity (QUANTITIES), and what the estimate cost."""

    precession: Estimate
    surface_centre: Estimate
    surface_width: Estimate
    axis_centre: Estimate
    axis_width: Estimate
    torque: Estimate
    coarse_dofs: int
    wall_s: float  # the estimate's time: its coarse solve(s), and the parts the solve computed (correction, tangent)
    note: str = ""  # why a part is missing (a coarse solve that failed)

    def row(self) -> dict:
        """results.json's ``error_bars``."""
        out = {name: getattr(self, name).row() for name in QUANTITIES}
        out.update(coarse_dofs=self.coarse_dofs, wall_s=self.wall_s, note=self.note)
        return out


def coarsened(scene: Scene, factor: float) -> Scene:
    """The scene on a mesh ``factor`` times coarser (every graded size times it; a uniform mesh's cell
    counts divided by it, at least 2)."""
    if scene.mesh.kind == "uniform":
        return replace(scene, **{"mesh.cells": [max(2, round(n / factor)) for n in scene.mesh.cells]})
    return scale_mesh_sizes(scene, factor)


def mesh_ratio(fine: Solution, coarse: Solution) -> float:
    """H / h from the cell counts of two meshes of the same section (h ~ cells^(-1/2) in 2D)."""
    cells = [s.section.mesh.topology.index_map(2).size_global for s in (fine, coarse)]
    return math.sqrt(cells[0] / cells[1])


def _values(source: Solution | Quantities) -> dict[str, float | None]:
    """The studied quantities of a Solution, or of its record of quantities."""
    record = source.quantities if isinstance(source, Solution) else source
    return {name: getattr(record, name) for name in QUANTITIES}


def _difference(a: dict, b: dict, name: str) -> float | None:
    if a.get(name) is None or b.get(name) is None:
        return None
    return abs(a[name] - b[name])


def assumed_order(scene: Scene) -> float:
    """The convergence order the two-level estimate assumes: the element degree p, or min(p, SINGULAR_ORDER)
    where the bottom is no-slip (its velocity jump)."""
    degree = scene.solver.degree
    return float(degree) if scene.geometry.bottom == "frictionless" else min(float(degree), SINGULAR_ORDER)


def discretisation_errors(fine: dict, coarse: dict, ratio: float, order: float) -> dict[str, float | None]:
    """|q_h - q_H| / (ratio^order - 1) for each quantity both solves have."""
    scale = ratio**order - 1.0
    return {name: (None if (d := _difference(fine, coarse, name)) is None else d / scale) for name in QUANTITIES}


def regularisation_errors(reference: Solution, loose: Solution, order: float = 1.0) -> dict[str, float | None]:
    """|q(k x) - q(x)| / (k^order - 1), k = REGULARISATION_FACTOR, for each quantity: the error of a
    regularisation x whose effect goes as x^order, from ``reference`` (at x) and ``loose`` (the same mesh at
    k x)."""
    changes = {name: _difference(_values(reference), _values(loose), name) for name in QUANTITIES}
    scale = REGULARISATION_FACTOR**order - 1
    return {k: (None if v is None else v / scale) for k, v in changes.items()}


def enriched_scale(scene: Scene) -> float:
    """1 / (1 - (p / (p + 1))^(2 s)), s = assumed_order(scene): e_h over |q_h - q_h^(p+1)| where the p-version
    converges at twice the h-version's rate s (the module's docstring). 1.42 for P2 on a no-slip bottom, 1.25 on
    a frictionless one, 1.33 for P1."""
    p = scene.solver.degree
    return 1.0 / (1.0 - (p / (p + 1)) ** (2.0 * assumed_order(scene)))


def enriched_errors(sol: Solution, log=None) -> tuple[dict, dict]:
    """The enriched estimate's discretisation and regularisation parts (the module's docstring); raises
    ConvergenceError where the solve of degree p + 1 fails."""
    own = sol.qoi.get("_regularisation_limit")  # the tangent of sol's own Newton solve, if it has one
    richer, richer_limit = enriched(sol, ENRICHED_FACTOR, ENRICHED_RTOLS, log, limit=own is None)
    fine, scale = _values(sol), enriched_scale(sol.scene)
    richer = _values(richer)
    if own is not None:
        regularisation = {name: _difference(fine, _values(Quantities.from_qoi(own, sol.scene)), name)
                          for name in QUANTITIES}
    else:
        regularisation = {name: _difference(richer, _values(richer_limit), name) for name in QUANTITIES}
    return ({name: None if (d := _difference(fine, richer, name)) is None else scale * d for name in QUANTITIES},
            regularisation)


def _sum(a: float | None, b: float | None) -> float | None:
    """a + b, either of them None where it is missing (both: None)."""
    return None if a is None and b is None else (a or 0.0) + (b or 0.0)


def estimate(sol: Solution, comm=None, coarse: Solution | None = None) -> ErrorBars:
    """The error bars of ``sol`` (the module's docstring). ``coarse``: a converged solve of the same scene on a
    coarser mesh, if one exists (the previous step of solve_to_tolerance), used instead of a new one by the
    two-level estimate."""
    t0 = time.perf_counter()
    comm = comm or sol.omega.function_space.mesh.comm
    fine = _values(sol)
    note: list[str] = []
    parts, coarse_dofs = None, 0
    method = METHOD if "_regularisation_limit" in sol.qoi else SECANT_METHOD
    if error_estimate(sol.scene) == "enriched":
        try:
            parts, method = enriched_errors(sol), ENRICHED_METHOD
        except ConvergenceError as err:
            note.append(f"the enriched solve failed ({err.args[0].splitlines()[0]}): two-level instead")
    if parts is None:
        parts, coarse_dofs = _two_level_errors(sol, comm, coarse, note)
    discretisation, regularisation = parts
    algebraic = sol.qoi.get("_algebraic") or dict.fromkeys(QUANTITIES)
    estimates = {}
    for name in QUANTITIES:
        each = (discretisation.get(name), regularisation.get(name), algebraic.get(name))
        total = None if fine[name] is None or each[0] is None else sum(p for p in each if p is not None)
        estimates[name] = Estimate(fine[name], total, *each, method=method)
    # its time, and that of its parts the solve computed (the algebraic and the local law's regularisation part)
    wall = time.perf_counter() - t0 + sol.qoi.get("_error_bars_s", 0.0)
    return ErrorBars(**estimates, coarse_dofs=coarse_dofs, wall_s=wall, note="; ".join(note))


def _two_level_errors(sol: Solution, comm, coarse: Solution | None, note: list[str]) -> tuple[tuple[dict, dict], int]:
    """The two-level estimate's discretisation and regularisation parts (the module's docstring) and the coarse
    solve's dofs; what could not be estimated is None, and ``note`` says why."""
    discretisation = dict.fromkeys(QUANTITIES)
    regularisation = dict.fromkeys(QUANTITIES)
    coarse_dofs = 0
    # the estimate's own solves need no algebraic part of their own (solver.error_bars = false)
    try:
        if coarse is None:
            scene = replace(coarsened(sol.scene, COARSENING), **{"solver.error_bars": False})
            # a computed guide follows sol's bands, so that the two levels differ in their sizes only
            coarse = solve(scene, comm, initial=sol, guide=sol)
        coarse_dofs = coarse.dofs
        discretisation = discretisation_errors(_values(sol), _values(coarse), mesh_ratio(sol, coarse),
                                               assumed_order(sol.scene))
    except ConvergenceError as err:
        note.append(f"no discretisation estimate: the coarse solve failed ({err})")
    limit = sol.qoi.get("_regularisation_limit")
    if limit is not None:  # the local law: eps |dq/deps| from the solve's own tangent, no second solve
        regularisation = {name: _difference(_values(sol), _values(Quantities.from_qoi(limit, sol.scene)), name)
                          for name in QUANTITIES}
    elif coarse is not None:
        physics = sol.scene.physics
        loose = replace(coarse.scene, **{
            "solver.error_bars": False, "physics.regularisation_size": physics.regularisation_size * REGULARISATION_FACTOR,
            "solver.regularisation_start": max(sol.scene.solver.regularisation_start,
                                               physics.regularisation_size * REGULARISATION_FACTOR)})
        try:
            regularisation = regularisation_errors(coarse, solve(loose, comm, initial=coarse, section=coarse.section))
        except ConvergenceError as err:
            note.append(f"no regularisation estimate: the solve at {REGULARISATION_FACTOR:g} eps failed ({err})")
        if sol.scene.material.rheology == "nonlocal":
            # the smoothing delta of |mu - mu_s| and (mu - mu_s)^+ is a regularisation too, estimated alike
            smoother = replace(coarse.scene, **{
                "solver.error_bars": False,
                "physics.fluidity_smoothing": physics.fluidity_smoothing * REGULARISATION_FACTOR})
            try:
                smoothing = regularisation_errors(coarse, solve(smoother, comm, initial=coarse, section=coarse.section),
                                                  SMOOTHING_ORDER)
                regularisation = {name: _sum(regularisation.get(name), smoothing[name]) for name in QUANTITIES}
            except ConvergenceError as err:
                note.append(f"no smoothing estimate: the solve at {REGULARISATION_FACTOR:g} delta failed ({err})")
    return (discretisation, regularisation), coarse_dofs


def attach(sol: Solution, comm=None, coarse: Solution | None = None) -> Solution:
    """``sol`` with ``sol.error_bars`` set (estimate()) and its time in sol.timings.error_bars (max over
    ranks)."""
    comm = comm or sol.omega.function_space.mesh.comm
    sol.error_bars = estimate(sol, comm, coarse)
    sol.timings.error_bars = comm.allreduce(sol.error_bars.wall_s, op=MPI.MAX)
    return sol


def solve_with_error_bars(scene: Scene, comm=None, log=None, initial=None,
                          solved: Callable[[Solution], None] | None = None) -> Solution:
    """What a solve command runs: solve_to_tolerance with solver.tolerances, else the solve with its error
    bars (solver.error_bars), else the plain solve. ``solved(sol)`` is called with each mesh's converged
    solve before its error bars (the command line sends it to be drawn meanwhile)."""
    comm = comm or MPI.COMM_WORLD
    if scene.solver.tolerances:
        return solve_to_tolerance(scene, scene.solver.tolerances, comm, log=log, initial=initial, solved=solved)
    sol = _solved(solve(scene, comm, log=log, initial=initial), solved)
    return attach(sol, comm) if scene.solver.error_bars else sol


def _solved(sol: Solution, solved: Callable[[Solution], None] | None) -> Solution:
    if solved is not None:
        solved(sol)
    return sol


def unmet(bars: ErrorBars, tolerances: dict[str, float]) -> dict[str, tuple[float | None, float]]:
    """The requested quantities whose error exceeds the tolerance (or has none): name -> (error, tolerance)."""
    out = {}
    for name, tolerance in tolerances.items():
        e = getattr(bars, name)
        if e.value is not None and (e.error is None or e.error > tolerance):
            out[name] = (e.error, tolerance)
    return out


MIN_REFINEMENT, MAX_REFINEMENT = 1.3, 2.0  # the bounds of one step of solve_to_tolerance (mesh sizes / step)


def solve_to_tolerance(scene: Scene, tolerances: dict[str, float], comm=None, log=None,
                       initial=None, solved: Callable[[Solution], None] | None = None) -> Solution:
    """Solve, estimate, and refine the mesh (every size scaled, Newton warm from the last field) until each
    requested quantity's error is within its tolerance; the step before serves as the next estimate's coarse
    level. The first mesh is the scene's: starting 4 times coarser was faster on easy scenes but, in the
    transition, both coarse levels missed the bands alike and the estimate passed omega_p far off as met (one
    run, commit f8d6546). The refinement of a step is predicted from the worst ratio error/tolerance
    and the assumed order p, h_new = h (0.8 tolerance / error)^(1/p), between MIN_REFINEMENT and MAX_REFINEMENT
    times finer. At most 2 times finer a step: in the two-band regime a coarse mesh's estimate carries its mesh
    noise, and a step 4 times finer (16 times the cells) solved far more than the tolerance needed, while a
    step that proves too small costs at most the next step's quarter again (measured on the five two-band
    scenes of benchmarks/default_answer: commit 3c409a5's message). Raises
    ToleranceError when solver.max_cells or solver.time_budget would be exceeded. ``solved``: as in
    solve_with_error_bars.

    solver.error_estimate = "auto" takes the two-level estimate here (each step's coarse level is then the step
    before): in benchmarks/error_estimates both estimates met every tolerance and stayed within it through the
    transition, the two-level runs in 0.47-0.57 of the enriched runs' time in 5 of 6 cases (1.32 in the sixth;
    one run each), and the default answer of the paper scenes (benchmarks/default_answer) was measured with it.
    And a loop that trusts bars right on average stops where the true error may still exceed the tolerance:
    demo_error_bars' annulus from 16 cells, torque to 1.5e-6 N m, stopped after 3 meshes at an estimate of
    1.2e-6 and a true error of 2.2e-6 with the enriched bars; the two-level ones, which mostly err wide, took
    5 meshes to a true error of 2.6e-7."""
    unknown = sorted(set(tolerances) - set(QUANTITIES))
    if unknown:
        raise ValueError(f"--tolerance: unknown quantity {', '.join(unknown)} (one of {', '.join(QUANTITIES)})")
    t0 = time.perf_counter()
    comm = comm or MPI.COMM_WORLD
    if scene.solver.error_estimate == "auto":
        scene = replace(scene, **{"solver.error_estimate": "two-level"})
    budget = scene.solver
    order = assumed_order(scene)
    sol = attach(_solved(solve(scene, comm, log=log, initial=initial), solved), comm)
    steps, earlier = 1, 0.0  # earlier: the seconds of the steps before the last
    while missing := unmet(sol.error_bars, tolerances):
        worst = max((e / t if e is not None else 4.0**order) for e, t in missing.values())
        # to two decimals: the estimates of a serial and an MPI run agree to 1e-8 only, and Gmsh made different
        # meshes (3662 and 3664 dofs) of sizes that differed in their last digits
        refine = round(min(MAX_REFINEMENT, max(MIN_REFINEMENT, (worst / 0.8) ** (1.0 / order))), 2)
        cells = sol.section.mesh.topology.index_map(2).size_global
        elapsed = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)  # every rank takes the same branch
        # the next solve costs about refine^2 times the cells; its time grows at least as fast
        if cells * refine**2 > budget.max_cells or elapsed * (1 + refine**2) > budget.time_budget:
            worst_line = ", ".join(f"{name} error {text(e)} > {t:g}" for name, (e, t) in missing.items())
            raise ToleranceError(
                f"tolerance not met after {steps} mesh(es) and {elapsed:.1f} s ({worst_line}); the next mesh "
                f"({cells * refine**2:.0f} cells) would exceed solver.max_cells = {budget.max_cells} or "
                f"solver.time_budget = {budget.time_budget:g} s: raise them, or ask for less")
        if log:
            log(f"tolerance: {', '.join(f'{n} error {text(e)} > {t:g}' for n, (e, t) in missing.items())}: mesh "
                f"{refine:.2f} times finer")
        previous = sol
        earlier += sol.timings.total + sol.timings.error_bars
        scene = coarsened(scene, 1.0 / refine)
        # a computed guide follows the last step's bands
        sol = attach(_solved(solve(scene, comm, log=log, initial=previous, guide=previous), solved), comm,
                     coarse=previous)
        steps += 1
    sol.tolerance_steps = steps
    sol.timings.earlier_steps = comm.allreduce(earlier, op=MPI.MAX)
    return sol


def text(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2g}"


__all__ = ["COARSENING", "ErrorBars", "Estimate", "Quantities", "ToleranceError", "attach", "estimate",
           "solve_to_tolerance", "solve_with_error_bars", "unmet"]
