"""solvers.newton.continuation: the secant predictor and the recovery of a cut step, on problems whose
solution path is known in closed form."""

from __future__ import annotations

import math

import numpy as np

import fem_couette  # noqa: F401  (imports the backend in the right order)
from fem_couette._backend import MPI, PETSc, dolfinx, ufl
from fem_couette.solvers.newton import Newton, continuation


def _problem(path):
    """F(u; w) = int (u - path(eps)) w dx = 0 on the unit square: u = path(eps) exactly, at every eps."""
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, 4, 4)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    u, w = dolfinx.fem.Function(V), ufl.TestFunction(V)
    eps = dolfinx.fem.Constant(mesh, PETSc.ScalarType(1.0))
    F = (u - path(eps)) * w * ufl.dx(metadata={"quadrature_degree": 2})
    u.x.array[:] = 1.0  # the solution at eps = 1 for both paths below
    return Newton(F, u, [], atol=1e-12), eps, u


def test_predictor_is_exact_on_a_path_linear_in_log_eps():
    """u(eps) = 1 + ln(eps): the secant in log(eps) through two converged fields is the next one, so every
    stage after the second starts converged (0 Newton iterations); without the predictor each needs one."""
    counts = {}
    for predictor in (False, True):
        newton, eps, u = _problem(lambda e: 1.0 + ufl.ln(e))
        result = continuation(newton, eps, 1.0, 1e-4, factor=0.5, easy_iterations=-1, predictor=predictor)
        assert result.stages[-1].converged
        assert np.allclose(u.x.array, 1.0 + math.log(result.stages[-1].eps), atol=1e-10)
        counts[predictor] = [stage.iterations for stage in result.stages]
    assert all(n == 1 for n in counts[False][1:])
    assert all(n == 0 for n in counts[True][2:]), counts[True]
    assert len(counts[True]) == len(counts[False])  # the same eps sequence: the predictor only moves the start


def test_cut_step_grows_back_up_to_the_first_factor():
    """A stage that fails is retried with a shorter step; with recover_iterations, easy stages let the step
    grow back (factor^1.5), never beyond the first factor; without, the cut step stays cut."""
    def run(recover):
        newton, eps, u = _problem(lambda e: 1.0 + ufl.ln(e))
        original = newton.solve
        failed = []

        def solve(value=math.nan, resume=False, rtol=0.0):  # the first try below eps = 0.3 fails, once
            if value < 0.3 and not failed:
                failed.append(value)
                stage = original(value, resume, rtol)
                stage.converged = False
                return stage
            return original(value, resume, rtol)

        newton.solve = solve
        result = continuation(newton, eps, 1.0, 1e-3, factor=0.25, easy_iterations=-1, recover_iterations=recover)
        ratios = [b.eps / a.eps for a, b in zip(result.stages, result.stages[1:]) if a.converged]
        return result, ratios

    stuck, ratios_stuck = run(0)
    recovered, ratios = run(1)
    assert recovered.stages[-1].converged and stuck.stages[-1].converged
    assert min(ratios) >= 0.25 * (1 - 1e-12)  # never beyond the first factor
    assert math.isclose(ratios[-2], 0.25, rel_tol=1e-9)  # grown back to it before the (clipped) last step
    assert len(recovered.stages) < len(stuck.stages)
