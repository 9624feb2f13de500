"""The local law's Newton Jacobian is symmetric, the promise on which Newton factorises it as L D L^T
(solvers.steady.build, newton.factorisation_options): the stress is the gradient of a potential of r grad Omega,
the primal-dual term is symmetrised and the Dirichlet rows and columns are zeroed alike. Checked on every cell
kind, both regularisations, the centripetal pressure and a spin-up step, at a field that is not a solution
and with a primal-dual direction lambda that is not g / s (tests/test_parallel.py solves with it under mpiexec -n 2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import fem_couette
from fem_couette._backend import MPI
from fem_couette.model.scene import scale_mesh_sizes
from fem_couette.solvers import steady, transient
from fem_couette.solvers.newton import Newton, relative_asymmetry

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "demos" / "scenes"
COARSE = 0.25  # mesh sizes 4 times the scenes': the property does not depend on the mesh

CELLS = {
    "Jop's cell": ("paper_transition", {}),
    "centripetal pressure": ("paper_closed", {"physics.centripetal_pressure": True}),
    "papanastasiou, primal Newton": ("paper_open", {"physics.regularisation": "papanastasiou",
                                                     "solver.newton": "primal"}),
    "inner cylinder, moving walls": ("paper_open", {"geometry.inner_radius": 0.02,
                                                     "drive.inner_wall_angular_velocity": -0.05,
                                                     "drive.wall_angular_velocity": 0.03,
                                                     "drive.ring_angular_velocity": 0.01}),
    "frictionless bottom": ("annular_shear", {}),
    "Fenistein's cell": ("fenistein2004", {}),
}


def _jacobian(newton):
    """Newton's Jacobian at its current field (and lambda), assembled by its own callback."""
    A = newton.problem.A
    x = newton.u.x.petsc_vec.copy()
    newton.snes.computeJacobian(x, A, A)
    x.destroy()
    return A


def _perturbed(problem) -> None:
    """Omega set to a field that is not a solution, with a gradient in every direction (at Omega = 0 the
    rate-dependent part of the Jacobian, g (g . dg) terms, would vanish): the walls' data plus a smooth bump."""
    x = problem.omega.function_space.tabulate_dof_coordinates()
    r, z = x[:, 0], x[:, 1]
    size = max(float(MPI.COMM_WORLD.allreduce(np.abs(problem.full_drive.x.array).max(initial=0.0), op=MPI.MAX)), 1.0)
    problem.omega.x.array[:] = problem.full_drive.x.array + 0.3 * size * np.sin(40 * r) * np.cos(30 * z)
    problem.eps.value = 1e-3 * size


def _state(scene):
    """A problem of ``scene`` and its Newton at a field that is not a solution (_perturbed), and, where there is
    one, lambda set to a field of |lambda| < 1 that is not g / s."""
    section, _ = steady.build_section(scene, MPI.COMM_WORLD, None)
    problem, newton = steady.build(scene, section)
    _perturbed(problem)
    if newton.dual is not None:
        values = newton.dual.direction.x.array
        values[:] = 0.4 * np.sin(np.arange(values.size))
    return problem, newton


@pytest.mark.parametrize("cell", sorted(CELLS))
def test_the_local_jacobian_is_symmetric(cell):
    name, changes = CELLS[cell]
    scene = fem_couette.load_scene(SCENES / f"{name}.toml", {"solver.tolerances": {}, **changes})
    scene = scale_mesh_sizes(scene, 1.0 / COARSE) if scene.mesh.kind == "graded" else scene
    _, newton = _state(scene)
    A = _jacobian(newton)
    assert A.norm() > 0
    assert relative_asymmetry(A) <= 1e-13  # round-off; a form that is not symmetric is far above it (the last test)
    assert newton.snes.getKSP().getPC().getType() == "cholesky"


def test_a_spin_up_steps_jacobian_is_symmetric():
    scene = fem_couette.load_scene(SCENES / "paper_open.toml", {"solver.tolerances": {}})
    scene = scale_mesh_sizes(scene, 1.0 / COARSE)
    section, problem, stepper = transient._build(scene, MPI.COMM_WORLD, None)
    stepper.set_history(problem.full_drive.x.array.copy(), None)
    stepper.dt.value = 1e-3
    _perturbed(problem)
    A = _jacobian(stepper.newton)
    assert relative_asymmetry(A) <= 1e-13
    assert stepper.newton.snes.getKSP().getPC().getType() == "cholesky"


def test_a_form_that_is_not_symmetric_is_seen():
    """The check itself: a Jacobian made non-symmetric by a first-order term (Omega_r w) is measured so."""
    scene = scale_mesh_sizes(fem_couette.load_scene(SCENES / "paper_open.toml", {"solver.tolerances": {}}),
                             1.0 / COARSE)
    problem, _ = _state(scene)
    skewed = problem.residual + 1e3 * problem.omega.dx(0) * problem.w * problem.dx
    other = Newton(skewed, problem.omega, [problem.bc], atol=1.0)
    assert relative_asymmetry(_jacobian(other)) > 1e-3
