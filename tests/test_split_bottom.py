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


def test_ctrl_c_inside_newton_is_an_interrupt_not_a_failed_solve(monkeypatch):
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
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)  # a background job ignores SIGINT
    try:
        with pytest.raises(KeyboardInterrupt):
            fem_couette.solve(coarse_scene())
    finally:
        signal.signal(signal.SIGINT, inherited)
    assert tests == [0, 1, 2, 3]
