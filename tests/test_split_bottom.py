"""The whole pipeline on split-bottom scenes: exact rigid rotation, the regimes of Jop (2008), and the
terms a scene does not ask for."""

import math
import signal

import numpy as np
import pytest
from conftest import coarse_scene

import fem_couette
from fem_couette._backend import dolfinx, ufl
from fem_couette.analysis.qoi import DEPTHS
from fem_couette.model.scene import replace
from fem_couette.solvers.centripetal import CentripetalPressure
from fem_couette.solvers.steady import torque_scale


def pressure_at_dofs(sol):
    V = sol.omega.function_space
    p = dolfinx.fem.Function(V)
    p.interpolate(dolfinx.fem.Expression(sol.pressure, V.element.interpolation_points))
    return V.tabulate_dof_coordinates()[:, :2], p.x.array


@pytest.mark.parametrize("centripetal", [False, True])
@pytest.mark.parametrize("degree", [1, 2])
def test_rigid_rotation(centripetal, degree):
    """Disc, ring and wall all at Omega_0: Omega = Omega_0 everywhere, and with the centripetal option
    P = phi rho_s (g (H - z) + Omega_0^2 r^2 / 2)."""
    omega0 = 3.2
    scene = coarse_scene(**{"drive.disc_angular_velocity": omega0, "drive.ring_angular_velocity": omega0,
                            "drive.wall_angular_velocity": omega0, "physics.centripetal_pressure": centripetal,
                            "solver.degree": degree})
    sol = fem_couette.solve(scene)
    assert sol.converged
    assert np.max(np.abs(sol.omega.x.array / omega0 - 1)) < 1e-12
    assert sol.qoi["precession"] == pytest.approx(0, abs=1e-12)
    x, p = pressure_at_dofs(sol)
    m, H = scene.material, scene.geometry.fill_height
    expected = m.volume_fraction * m.grain_density * (scene.drive.gravity * (H - x[:, 1])
                                                      + centripetal * omega0**2 * x[:, 0] ** 2 / 2)
    assert np.max(np.abs(p - expected)) < 1e-10 * np.max(expected)
    # no shear, no torque: both torque measures vanish at the scale of the disc's frictional torque
    scale = 2 * math.pi * torque_scale(scene)
    assert abs(sol.qoi["torque"]["reaction"]) < 1e-8 * scale
    assert abs(sol.qoi["torque"]["boundary"]) < 1e-8 * scale


def test_centripetal_term_is_not_assembled_when_off():
    """Without the option the pressure is a pure expression of z: no coefficient is carried in the form."""
    off = fem_couette.solve(coarse_scene(**{"physics.regularisation_size": 1e-1}))
    assert ufl.algorithms.extract_coefficients(off.pressure) == []
    on = fem_couette.solve(coarse_scene(**{"physics.regularisation_size": 1e-1, "physics.centripetal_pressure": True}))
    assert [c.name for c in ufl.algorithms.extract_coefficients(on.pressure)] == ["centripetal_pressure"]
    assert on.fixed_point_iterations >= 1


@pytest.mark.parametrize("ratio, regime", [(0.5, "open"), (0.84, "closed")])
def test_regimes_of_the_paper(ratio, regime):
    """Jop (2008): the band reaches the surface at H/R_s = 0.5 and closes into a dome at 0.84."""
    scene = coarse_scene(**{"geometry.fill_height": ratio * 0.09, "physics.centripetal_pressure": True})
    sol = fem_couette.solve(scene)
    q = sol.qoi
    assert q["regime"] == regime
    if regime == "open":
        assert q["precession"] < 0.03
        # the surface band lies inside the disc, near Fenistein's (R_s - R_c)/R_s = (H/R_s)^(5/2) = 0.18
        assert 0.7 < q["surface_band"]["centre/R_s"] < 0.95
        assert q["axis_band"] is None
        # below the surface the band lies between the surface centre and the disc edge, moving out with depth
        centres = [q["surface_band"]["centre/R_s"]] + [q["depth_bands"][f"{f:g}"]["centre/R_s"] for f in DEPTHS]
        assert DEPTHS == tuple(sorted(DEPTHS, reverse=True))
        assert all(a < b for a, b in zip(centres, centres[1:])), centres
        assert centres[-1] < 1.0
    else:
        assert q["precession"] > 0.97
        assert 0 < q["axis_band"]["centre/R_s"] < ratio
        assert q["surface_band"] is None and q["depth_bands"] is None


@pytest.mark.parametrize("omega0", [0.16, 1.0])
def test_centripetal_fixed_point_contracts_at_the_froude_number(monkeypatch, omega0):
    """P_c depends on Omega only through Omega^2 R_s / g relative to the hydrostatic part, so one full Picard
    step leaves a fraction of order Fr = Omega_0^2 R_s / g of the pressure change (Fr = 2.3e-4 at 0.16 rad/s,
    9.2e-3 at 1 rad/s; measured 1.2 Fr and 0.8 Fr). With a half first step the second change is half the first."""
    changes = []
    update = CentripetalPressure.update

    def recorded(self):
        changes.append(update(self))
        return changes[-1]

    monkeypatch.setattr(CentripetalPressure, "update", recorded)
    scene = coarse_scene(**{"physics.centripetal_pressure": True, "drive.disc_angular_velocity": omega0})
    fem_couette.solve(scene)
    froude = omega0**2 * scene.geometry.disc_radius / scene.drive.gravity
    assert len(changes) >= 2
    assert changes[1] < 2 * froude * changes[0], (changes, froude)


def test_a_centripetal_update_can_be_taken_back_in_part():
    """CentripetalPressure.shorten(f): P_c <- P_c - (1 - f) w r takes back part of the last relaxed step (what
    the non-local fixed point does when its re-solve fails), and the next Aitken step starts from w f."""
    sol = fem_couette.solve(coarse_scene(**{"physics.centripetal_pressure": True,
                                            "drive.disc_angular_velocity": 3.2}))
    g, m = sol.scene.geometry, sol.scene.material
    pressure = CentripetalPressure(sol.omega, m.volume_fraction, m.grain_density, g.outer_radius,
                                   g.fill_height, g.outer_radius / 40)
    before = pressure.field.x.array.copy()
    pressure.update()  # the first step of a loop is a full one
    full = pressure.field.x.array.copy()
    assert np.max(np.abs(full - before)) > 0
    pressure.shorten(0.25)
    scale = np.max(np.abs(full))
    assert np.max(np.abs(pressure.field.x.array - (before + 0.25 * (full - before)))) <= 1e-12 * scale
    assert pressure._relaxation == pytest.approx(0.25)


class _Loop:
    """Stand-ins for the centripetal loop's collaborators (steady._converge_centripetal): a flow of three
    values, a P_c whose updates change by ``changes`` in turn, and re-solves that converge as ``outcomes`` say,
    each leaving the flow it started from + 1 (what it saw is recorded)."""

    def __init__(self, changes, outcomes):
        from types import SimpleNamespace

        self.u = SimpleNamespace(x=SimpleNamespace(array=np.zeros(3), scatter_forward=lambda: None))
        self.changes, self.outcomes, self.seen, self.shortened = list(changes), list(outcomes), [], []

    def restart(self):
        pass

    def update(self):
        return self.changes.pop(0)

    def shorten(self, factor):
        self.shortened.append(factor)

    def resolve(self):
        from fem_couette.solvers.newton import Stage

        self.seen.append(self.u.x.array.copy())
        self.u.x.array[:] += 1.0
        converged = self.outcomes.pop(0)
        return Stage(0.0, converged, 1, "CONVERGED_ROUNDOFF" if converged else "DIVERGED_DTOL", [1.0])


@pytest.mark.parametrize("quiet", [False, True])
def test_the_centripetal_loop_halves_an_update_its_re_solve_failed_on(quiet):
    """steady._converge_centripetal with cuts: a re-solve that fails is tried again from the last converged flow
    with the P_c update halved; where the update had left the residual at round-off (``settled``), the loop
    ends on the last converged flow instead; where every halving fails too, it raises."""
    from fem_couette.errors import ConvergenceError
    from fem_couette.solvers.newton import ContinuationResult
    from fem_couette.solvers.steady import _converge_centripetal

    scene = coarse_scene(**{"physics.centripetal_pressure": True})
    loop = _Loop(changes=[1.0, 1e-30], outcomes=[False, True])
    solves = _converge_centripetal(loop, loop, ContinuationResult(), scene, 0, 1e-4, True, resolve=loop.resolve,
                                   settled=lambda: quiet, cuts=2)
    if quiet:  # the one failed re-solve, and the flow it started from
        assert solves == 1 and loop.shortened == [] and np.all(loop.u.x.array == 0.0)
    else:  # the second re-solve starts from the converged flow under the halved update, and converges
        assert solves == 2 and loop.shortened == [0.5] and np.all(loop.seen[1] == 0.0)
        assert np.all(loop.u.x.array == 1.0)
    failing = _Loop(changes=[1.0], outcomes=[False, False, False])
    with pytest.raises(ConvergenceError, match="fixed point iteration 3") as failure:
        _converge_centripetal(failing, failing, ContinuationResult(), scene, 0, 1e-4, True, resolve=failing.resolve,
                              settled=lambda: False, cuts=2)
    assert "physics.centripetal_pressure = false" in str(failure.value)  # the non-local loop's hint
    assert failing.shortened == [0.5, 0.5] and all(np.all(seen == 0.0) for seen in failing.seen)


def test_warm_start_with_the_centripetal_pressure_equals_the_cold_solve():
    """A warm start (from H 2 % higher) solves the same problem as the continuation from rest, in fewer Newton
    iterations: the centripetal pressure starts from that of the initial field (at 3.2 rad/s, Froude 0.09)."""
    scene = coarse_scene(**{"physics.centripetal_pressure": True, "drive.disc_angular_velocity": 3.2,
                            "geometry.fill_height": 0.5 * 0.09})
    neighbour = fem_couette.solve(replace(scene, **{"geometry.fill_height": 0.51 * 0.09}))
    cold = fem_couette.solve(scene)
    warm = fem_couette.solve(scene, initial=neighbour.omega)
    assert np.max(np.abs(warm.omega.x.array - cold.omega.x.array)) < 1e-6 * 3.2
    assert warm.qoi["torque"]["reaction"] == pytest.approx(cold.qoi["torque"]["reaction"], rel=1e-8)
    assert warm.continuation.iterations < 0.6 * cold.continuation.iterations
    assert warm.fixed_point_iterations <= cold.fixed_point_iterations


def test_a_finished_solve_is_freed():
    """Nothing keeps a solve alive once its Solution is dropped: long in-process sweeps used to leak every
    solve's mesh and 15 MPI communicators (MPICH has 2048) through the SNES callbacks."""
    import gc
    import weakref

    sol = fem_couette.solve(coarse_scene(**{"physics.regularisation_size": 1e-2, "physics.centripetal_pressure": True}))
    mesh = weakref.ref(sol.omega.function_space.mesh)
    del sol
    gc.collect()
    assert mesh() is None


def test_ctrl_c_inside_newton_is_an_interrupt_not_a_failed_solve(monkeypatch, ctrl_c):
    """Ctrl-C inside a PETSc callback used to reach Python as a PETSc error: the Newton solve "failed" and the
    continuation went on. It now stops SNES at its next convergence test, one step later, and raises
    KeyboardInterrupt. (Here the signal comes from the primal-dual update, called by SNES before step 2.)"""
    from fem_couette.solvers import newton as solver

    tests = []
    converged, update = solver.Newton._converged, solver.Newton._update_dual

    def counting(self, snes, iteration, norms):
        tests.append(iteration)
        return converged(self, snes, iteration, norms)

    def interrupting(self, snes, iteration):
        if iteration == 2:
            signal.raise_signal(signal.SIGINT)
        return update(self, snes, iteration)

    monkeypatch.setattr(solver.Newton, "_converged", counting)
    monkeypatch.setattr(solver.Newton, "_update_dual", interrupting)
    with pytest.raises(KeyboardInterrupt):
        fem_couette.solve(coarse_scene())
    assert tests == [0, 1, 2, 3]
