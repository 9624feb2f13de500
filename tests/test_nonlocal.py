"""The non-local granular fluidity model (material.rheology = "nonlocal") against independent references.

The reference is analysis.annular's one-dimensional solution of annular shear (finite volumes in r on 20001
nodes, its own code): the torque balance gives mu(r) = mu_i (R_i / r)^2 exactly, so the fluidity equation is a
linear boundary-value problem in r and Omega follows by quadrature. That 1D solver is itself checked against
the closed form of the local linear law mu = mu_s + b I, which the model reduces to as A -> 0.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

import fem_couette
from fem_couette.analysis.annular import nonlocal_annulus
from fem_couette.discretisation.sampling import evaluate
from fem_couette.errors import ConvergenceError
from fem_couette.model.rheology import Fluidity, local_slope
from fem_couette.model.scene import SceneError, replace

ROOT = Path(__file__).resolve().parents[1]
ANNULAR = ROOT / "demos" / "scenes" / "annular_shear.toml"
MPIEXEC = Path(sys.executable).parent / "mpiexec"
SCENE = fem_couette.load_scene(ANNULAR, {"material.rheology": "nonlocal"})


def reference(scene=SCENE, **changes):
    m, g = scene.material, scene.geometry
    args = dict(inner_radius=g.inner_radius, outer_radius=g.outer_radius, height=g.fill_height,
                pressure=scene.physics.surface_pressure, grain_diameter=m.grain_diameter,
                grain_density=m.grain_density, mu_s=m.mu_s, b=local_slope(m), amplitude=m.nonlocal_amplitude,
                wall_rate=scene.drive.inner_wall_angular_velocity, smoothing=Fluidity.from_scene(scene).smoothing)
    return nonlocal_annulus(**(args | changes))


REFERENCE = reference()


def linear_law_annulus(scene, r):
    """The local linear law mu = mu_s + b I between cylinders: r |dOmega/dr| = (mu - mu_s) sqrt(P/rho_s) / (b d)
    with mu = mu_i (R_i/r)^2, so Omega = sqrt(P/rho_s)/(b d) [mu_i R_i^2 / 2 (1/r^2 - 1/r_c^2) - mu_s ln(r_c/r)]
    for r < r_c = R_i sqrt(mu_i / mu_s), 0 beyond; mu_i from the wall's rate."""
    m, g = scene.material, scene.geometry
    scale = math.sqrt(scene.physics.surface_pressure / m.grain_density) / (local_slope(m) * m.grain_diameter)

    def omega(x, mu_i):
        edge = g.inner_radius * math.sqrt(mu_i / m.mu_s)
        x = np.minimum(x, edge)
        return scale * (mu_i * g.inner_radius**2 / 2 * (1 / x**2 - 1 / edge**2) - m.mu_s * np.log(edge / x))

    mu_i = brentq(lambda mu: omega(np.array([g.inner_radius]), mu)[0] - scene.drive.inner_wall_angular_velocity,
                  m.mu_s * (1 + 1e-12), 2 * m.mu_s, xtol=1e-15)
    return omega(r, mu_i), mu_i


def test_the_1d_reference_tends_to_the_local_linear_law_as_A_vanishes():
    """A -> 0 (cooperativity length xi -> 0), delta = 0: the fluidity tends to g_loc and the flow to the linear
    law's closed form. The difference is a layer of width ~ xi ~ A at the band's edge: it falls like A."""
    exact, mu_i = linear_law_annulus(SCENE, REFERENCE.r)
    amplitudes = (0.01, 0.005, 0.0025)
    flows = [reference(amplitude=a, smoothing=0.0) for a in amplitudes]
    errors = [np.max(np.abs(f.omega - exact)) / f.omega[0] for f in flows]
    order = np.polyfit(np.log(amplitudes), np.log(errors), 1)[0]
    assert 0.7 < order < 1.5 and errors[-1] < 0.1, (order, errors)
    mu_s = SCENE.material.mu_s
    assert abs(flows[-1].mu_inner - mu_i) < 0.1 * (mu_i - mu_s), (flows[-1].mu_inner, mu_i)


def test_the_1d_reference_converges_at_second_order():
    values = [reference(points=n) for n in (2001, 4001, 8001)]
    mu = [v.mu_inner for v in values]
    order = math.log2(abs(mu[1] - mu[0]) / abs(mu[2] - mu[1]))
    assert 1.7 < order < 2.3, (mu, order)
    assert abs(REFERENCE.mu_inner - mu[2]) < 2 * abs(mu[2] - mu[1])  # 20001 nodes: finer still


@pytest.fixture(scope="module")
def solves():
    """P1 and P2 Omega on the annular scene's uniform mesh, 50 to 200 cells across (0.4 to 0.1 mm, d = 1 mm),
    with the fluidity of the default degree (0: one below Omega's, at least 1) and, under P2, of degree 2."""
    return {(degree, fluidity, n): fem_couette.solve(replace(SCENE, **{
        "solver.degree": degree, "solver.fluidity_degree": fluidity, "mesh.cells": [n, 2]}))
        for degree, fluidity in ((1, 0), (2, 0), (2, 2)) for n in (50, 100, 200)}


def _errors(sol):
    g = sol.scene.geometry
    r = np.linspace(g.inner_radius, g.outer_radius, 2001)
    points = np.column_stack([r, np.full_like(r, 0.5 * g.fill_height)])
    omega = np.max(np.abs(evaluate(sol.omega, points) - np.interp(r, REFERENCE.r, REFERENCE.omega)))
    fluidity = np.max(np.abs(evaluate(sol.fields["fluidity"], points) - np.interp(r, REFERENCE.r, REFERENCE.fluidity)))
    return omega / REFERENCE.omega[0], fluidity / REFERENCE.fluidity.max()


@pytest.mark.parametrize("degree, fluidity, min_order, bar", [(1, 0, 1.2, 3e-3), (2, 0, 1.8, 1e-4),
                                                               (2, 2, 1.8, 1e-4)])
def test_annular_shear_converges_to_the_1d_reference(solves, degree, fluidity, min_order, bar):
    """max |Omega - Omega_1D| / Omega_i and max |g - g_1D| / max g fall under refinement with a fitted order,
    and the torque on the inner cylinder tends to 2 pi R_i^2 mu_i P H of the 1D solution. Under P2 Omega, with
    g of degree 1 (the default) and 2: both orders are 2 (P2's order in H1; tests/test_nonlocal_manufactured)."""
    errors = np.array([_errors(solves[(degree, fluidity, n)]) for n in (50, 100, 200)])
    torques = [abs(solves[(degree, fluidity, n)].quantities.torque / REFERENCE.torque - 1) for n in (50, 100, 200)]
    print(f"P{degree}, fluidity {fluidity}: Omega errors {errors[:, 0]}, g errors {errors[:, 1]}, "
          f"torque errors {torques}")
    order = np.polyfit(np.log([50, 100, 200]), np.log(errors[:, 0]), 1)[0]
    assert -order > min_order, (order, errors)
    assert np.all(np.diff(errors[:, 1]) < 0)
    assert errors[-1, 0] < bar
    assert torques[2] < torques[1] < torques[0] and torques[2] < {1: 3e-3, 2: 1e-5}[degree]


def test_the_fluidity_spreads_the_band_beyond_the_local_one(solves):
    """The local law's band ends at r_c = R_i sqrt(mu_i / mu_s) (a fraction of a grain here); the non-local flow
    creeps beyond it, several grains wide, and g stays positive everywhere (its exponential tail)."""
    sol = solves[(2, 0, 200)]
    g = sol.scene.geometry
    r = np.linspace(g.inner_radius, g.outer_radius, 2001)
    profile = evaluate(sol.omega, np.column_stack([r, np.full_like(r, 0.5 * g.fill_height)])) / REFERENCE.omega[0]
    tenth = r[np.argmax(profile < 0.1)] - g.inner_radius
    local = fem_couette.solve(replace(SCENE, **{"material.rheology": "local", "mesh.cells": [200, 2]}))
    local_profile = evaluate(local.omega, np.column_stack([r, np.full_like(r, 0.5 * g.fill_height)]))
    local_tenth = r[np.argmax(local_profile / REFERENCE.omega[0] < 0.1)] - g.inner_radius
    d = sol.scene.material.grain_diameter
    assert tenth > 3 * d and local_tenth < d, (tenth, local_tenth)
    assert sol.qoi["fluidity"]["min"] > 0


def test_normalised_flow_is_rate_independent_unlike_the_local_law():
    """The experiments' hallmark (Fenistein & van Hecke): profiles proportional to the driving rate. Over a
    factor 100 in the wall's rate the normalised non-local profile moves by a few %, the local one by ~30 %."""
    g = SCENE.geometry
    r = np.linspace(g.inner_radius, g.outer_radius, 401)
    points = np.column_stack([r, np.full_like(r, 0.5 * g.fill_height)])
    change = {}
    for rheology in ("local", "nonlocal"):
        profiles = []
        for factor in (0.01, 1.0):
            s = replace(SCENE, **{"material.rheology": rheology, "mesh.cells": [100, 2],
                                  "drive.inner_wall_angular_velocity": factor * SCENE.drive.inner_wall_angular_velocity})
            profiles.append(evaluate(fem_couette.solve(s).omega, points) / s.drive.inner_wall_angular_velocity)
        change[rheology] = float(np.max(np.abs(profiles[0] - profiles[1])))
    assert change["nonlocal"] < 0.05 and change["local"] > 0.2, change


@pytest.mark.skipif(not MPIEXEC.exists(), reason="the venv has no mpiexec (the mpich wheel provides it)")
@pytest.mark.parametrize("changes", [[], ["physics.centripetal_pressure=true", "drive.inner_wall_angular_velocity=3.0"]],
                         ids=["hydrostatic", "centripetal"])
def test_command_line_serial_and_parallel(tmp_path, changes):
    """fem-couette solve with --set material.rheology=nonlocal, serial and mpiexec -n 2: exit 0, the same
    quantities to 1e-8, the fluidity and g_loc in solution.xdmf; with the centripetal pressure's fixed point
    too (a fast drive, continued from the reference drive)."""
    records = []
    for processes in (1, 2):
        command = [sys.executable, "-m", "fem_couette", "solve", str(ANNULAR), "--set",
                   'material.rheology="nonlocal"', "--set", "mesh.cells=[100, 2]", "--out",
                   str(tmp_path / f"n{processes}"), "--quiet", *[a for c in changes for a in ("--set", c)]]
        if processes > 1:
            command = [str(MPIEXEC), "-n", str(processes), *command]
        done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr
        records.append(json.loads((tmp_path / f"n{processes}" / "results.json").read_text()))
    serial, parallel = (r["quantities"] for r in records)
    for key, value in serial.items():
        if isinstance(value, float):
            assert math.isclose(value, parallel[key], rel_tol=1e-8, abs_tol=1e-14), key
    # the error bars, algebraic part included: differences of quantities that agree to 1e-8, so to 2e-8 of the
    # quantity (measured: 2e-10)
    bars = [r["error_bars"] for r in records]
    for name in ("surface_centre", "surface_width", "torque"):
        a, b = bars[0][name], bars[1][name]
        for part in ("discretisation", "regularisation", "algebraic", "error"):
            assert a[part] is not None and abs(a[part] - b[part]) <= 2e-8 * abs(a["value"]), (name, part, a, b)
    xdmf = (tmp_path / "n1" / "solution.xdmf").read_text()
    assert 'Name="fluidity"' in xdmf and 'Name="local_fluidity"' in xdmf


@pytest.mark.parametrize("key, value, needle", [
    ("material.rheology", "granular", "material.rheology"),
    ("material.nonlocal_amplitude", 0.0, "material.nonlocal_amplitude"),
    ("physics.fluidity_smoothing", -1e-3, "physics.fluidity_smoothing"),
    ("solver.fluidity_degree", 4, "solver.fluidity_degree"),
])
def test_bad_nonlocal_keys_are_refused(key, value, needle):
    with pytest.raises(SceneError, match=needle):
        replace(SCENE, **{key: value})


def test_the_centripetal_pressure_of_the_nonlocal_flow_matches_the_1d_reference(monkeypatch):
    """A fast inner cylinder (3 rad/s) with the centripetal pressure: P rises by phi rho_s int Omega^2 r dr, 2 %
    of P across the band, and the torque by 1.4 % (the 1D solutions with and without it). The 2D fixed point
    runs on the non-local Omega (the local flow's narrower band gives a P_c 8e-3 P off) and matches the 1D one
    (analysis.annular, its own fixed point) in torque, Omega and P far inside that effect."""
    from scipy.integrate import cumulative_trapezoid

    from fem_couette._backend import dolfinx

    rate = 3.0
    scene = replace(SCENE, **{"drive.inner_wall_angular_velocity": rate, "physics.centripetal_pressure": True,
                              "mesh.cells": [100, 2]})
    m, g, surface = scene.material, scene.geometry, scene.physics.surface_pressure
    sol = fem_couette.solve(scene)
    flow = reference(scene, wall_rate=rate, density=m.volume_fraction * m.grain_density)
    without = reference(scene, wall_rate=rate)
    effect = flow.torque / without.torque - 1
    assert effect > 1e-2
    assert abs(sol.quantities.torque / flow.torque - 1) < 1e-3 * effect
    assert sol.fixed_point_iterations >= 1
    r = np.linspace(g.inner_radius, g.outer_radius, 2001)
    points = np.column_stack([r, np.full_like(r, 0.5 * g.fill_height)])
    assert np.max(np.abs(evaluate(sol.omega, points) - np.interp(r, flow.r, flow.omega))) < 1e-4 * rate
    expected = np.interp(r, flow.r, surface + m.volume_fraction * m.grain_density
                         * cumulative_trapezoid(flow.omega**2 * flow.r, flow.r, initial=0.0))
    assert expected[-1] - surface > 1e-2 * surface

    def pressure_error(solution):
        V = solution.omega.function_space
        pressure = dolfinx.fem.Function(V)
        pressure.interpolate(dolfinx.fem.Expression(solution.pressure, V.element.interpolation_points))
        return np.max(np.abs(evaluate(pressure, points) - expected)) / surface

    assert pressure_error(sol) < 1e-4
    assert pressure_error(fem_couette.solve(replace(scene, **{"material.rheology": "local"}))) > 1e-3
    # a warm start from a neighbouring drive converges to the same flow, its P_c from the start's local flow
    neighbour = fem_couette.solve(replace(scene, **{"drive.inner_wall_angular_velocity": 1.05 * rate}))
    warm = fem_couette.solve(scene, initial=neighbour)
    assert warm.quantities.torque == pytest.approx(sol.quantities.torque, rel=1e-8)
    assert pressure_error(warm) < 1e-4

    # a fixed point that fails after a converged warm start: the path from rest, as after a failed warm start
    from fem_couette.solvers import steady

    original, calls = steady._converge_nonlocal_centripetal, []

    def failing_first(*args, **kwargs):
        calls.append(args)
        if len(calls) == 1:
            raise ConvergenceError("Newton failed in centripetal-pressure fixed point iteration 1 (made to fail)")
        return original(*args, **kwargs)

    monkeypatch.setattr(steady, "_converge_nonlocal_centripetal", failing_first)
    lines: list[str] = []
    again = fem_couette.solve(scene, initial=neighbour, log=lines.append)
    assert len(calls) == 2 and any("the continuation from the local start" in line for line in lines), lines
    assert again.quantities.torque == pytest.approx(sol.quantities.torque, rel=1e-8)
    assert pressure_error(again) < 1e-4


def test_the_spin_up_refuses_the_nonlocal_model():
    """Its time stepper integrates the local law: a non-local scene gets one line, not a local answer."""
    from fem_couette.solvers.transient import spinup

    with pytest.raises(SceneError, match="spin-up"):
        spinup(replace(SCENE, **{"mesh.cells": [10, 2]}))


def test_sweep_and_converge_take_the_nonlocal_model(tmp_path):
    """sweep and converge with --set material.rheology=nonlocal: exit 0, every case converged, and the
    torque of the converge study's levels approaching the 1D reference's."""
    common = ["--set", 'material.rheology="nonlocal"', "--quiet"]
    wall = SCENE.drive.inner_wall_angular_velocity
    done = subprocess.run([sys.executable, "-m", "fem_couette", "sweep", str(ANNULAR), *common, "--set",
                           "mesh.cells=[50, 2]", "--vary", f"drive.inner_wall_angular_velocity={wall},{2 * wall}",
                           "--out", str(tmp_path / "sweep")], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    rows = json.loads((tmp_path / "sweep" / "sweep.json").read_text())["rows"]
    assert len(rows) == 2 and all(r["converged"] for r in rows)
    # rate independent: twice the drive, nearly the same torque (the local law's would grow with the rate)
    assert math.isclose(rows[0]["torque"], rows[1]["torque"], rel_tol=0.02)
    done = subprocess.run([sys.executable, "-m", "fem_couette", "converge", str(ANNULAR), *common, "--set",
                           "mesh.cells=[25, 2]", "--degrees", "2", "--levels", "3", "--out", str(tmp_path / "conv")],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    study = json.loads((tmp_path / "conv" / "convergence.json").read_text())
    torques = [r["torque"] for r in study["rows"] if r["method"] != "adaptive"]
    flow = reference(amplitude=SCENE.material.nonlocal_amplitude, smoothing=Fluidity.from_scene(SCENE).smoothing)
    errors = [abs(t / flow.torque - 1) for t in torques]
    assert errors[-1] < errors[0] and errors[-1] < 1e-3, errors


def test_a_slow_or_fast_drive_starts_from_the_reference_drive():
    """reference_drive: every wall scaled by one factor to I_drive = START_INERTIAL_NUMBER, for a drive below it
    or above FAST_FACTOR times it; none between (at_reference_drive: always, but for the reference itself)."""
    from fem_couette.model.rheology import drive_inertial_number
    from fem_couette.solvers import fluidity

    slow = replace(SCENE, **{"drive.inner_wall_angular_velocity": 1e-3 * SCENE.drive.inner_wall_angular_velocity})
    reference = fluidity.reference_drive(slow)
    assert math.isclose(drive_inertial_number(reference), fluidity.START_INERTIAL_NUMBER, rel_tol=1e-12)
    assert reference.drive.wall_angular_velocity == 0.0 and reference.geometry == slow.geometry
    assert fluidity.reference_drive(reference) is None
    fast = replace(reference, **{"drive.inner_wall_angular_velocity": 20 * reference.drive.inner_wall_angular_velocity})
    assert math.isclose(drive_inertial_number(fluidity.reference_drive(fast)), fluidity.START_INERTIAL_NUMBER,
                        rel_tol=1e-12)
    # between: none, though at_reference_drive scales it (the retry of a path that failed at its own drive),
    # and has nothing to do for the reference itself
    between = replace(reference, **{"drive.inner_wall_angular_velocity": 2 * reference.drive.inner_wall_angular_velocity})
    assert fluidity.reference_drive(between) is None
    assert math.isclose(drive_inertial_number(fluidity.at_reference_drive(between)),
                        fluidity.START_INERTIAL_NUMBER, rel_tol=1e-12)
    assert fluidity.at_reference_drive(reference) is None


def test_warm_start_from_a_nonlocal_solution():
    """solve(scene, initial=a non-local Solution) of a finer mesh and a faster drive: one stage at the target
    regularisation (and the polish), and the same flow as the solve from rest on that mesh (to the solves' algebraic
    accuracy: the walls' imbalance, or round-off. Measured: the walls balanced to 3e-6 of the torque when the
    pseudo-time steps stopped at their round-off floor after any step; since they stop there only after a step
    that settled, both balance to 1.4e-10 and differ by 4.7e-10 of the torque, the reactions' round-off)."""
    coarse = fem_couette.solve(replace(SCENE, **{"mesh.cells": [50, 2]}))
    target = replace(SCENE, **{"mesh.cells": [100, 2],
                               "drive.inner_wall_angular_velocity": 2 * SCENE.drive.inner_wall_angular_velocity})
    warm = fem_couette.solve(target, initial=coarse)
    cold = fem_couette.solve(target)
    # the warm stage, then the polish every non-local solve ends with (pseudo_transient.polish)
    assert [s.method for s in warm.continuation.stages] == ["pseudo-transient", "polish"]
    assert warm.continuation.iterations < cold.continuation.iterations / 3
    # to the algebraic accuracy of the two solves: each one's imbalance between the inner and the outer wall
    imbalance = max(abs(s.quantities.torque_inner_wall + s.quantities.torque_wall) for s in (warm, cold))
    roundoff = 1e-9 * abs(cold.quantities.torque)  # of the reaction sums, whose terms carry eta ~ 1e12 Pa s
    assert abs(warm.quantities.torque - cold.quantities.torque) <= 2 * imbalance + roundoff
    points = np.column_stack([np.linspace(SCENE.geometry.inner_radius, SCENE.geometry.outer_radius, 50),
                              np.full(50, SCENE.geometry.fill_height / 2)])
    relative = (imbalance + roundoff) / abs(cold.quantities.torque)
    assert np.allclose(evaluate(warm.omega, points), evaluate(cold.omega, points), rtol=0,
                       atol=10 * relative * target.drive.inner_wall_angular_velocity)


def test_a_warm_start_is_given_up_after_its_budget_for_the_path_from_rest(monkeypatch):
    """A warm start that has not converged within fluidity.WARM_START_BUDGET pseudo-time steps is given up (the
    failed ones took 38-60 steps before the path from rest, the converged ones 2-13 but one: the budget's
    comment), and the solve goes on from rest to the cold solve's flow, the failed stage first among its stages
    (its steps were left out of the solve's count before). With a budget of 1 step, the annulus' warm start of
    test_warm_start_from_a_nonlocal_solution (4 steps) fails after 1."""
    from fem_couette.solvers import fluidity

    coarse = fem_couette.solve(replace(SCENE, **{"mesh.cells": [50, 2]}))
    target = replace(SCENE, **{"mesh.cells": [100, 2],
                               "drive.inner_wall_angular_velocity": 2 * SCENE.drive.inner_wall_angular_velocity})
    cold = fem_couette.solve(target)
    monkeypatch.setattr(fluidity, "WARM_START_BUDGET", 1)
    lines: list[str] = []
    warm = fem_couette.solve(target, initial=coarse, log=lines.append)
    first = warm.continuation.stages[0]
    assert not first.converged and first.iterations == 1 and first.reason == "DIVERGED_MAX_IT", first
    assert "non-local warm start failed: the continuation from the local start" in lines
    assert warm.converged
    assert math.isclose(warm.quantities.torque, cold.quantities.torque, rel_tol=1e-8)


def test_a_solve_from_a_nonlocal_solution_starts_its_local_solve_from_the_local_flow():
    """A non-local Solution keeps its local solve's Omega (local_omega), and a solve from it starts its own local
    solve there, not from the non-local Omega (from whose wider band local Newton failed twice in 30 iterations
    on paper_transition before its continuation): on the same scene, no local Newton iteration (16 from the
    non-local Omega), and the same flow; a local scene's solve from it starts there too."""
    scene = replace(SCENE, **{"mesh.cells": [50, 2]})
    sol = fem_couette.solve(scene)
    assert sol.local_omega is not None and sol.local_omega is not sol.omega
    again = fem_couette.solve(scene, initial=sol)
    assert again.qoi["local"]["newton_iterations"] == 0
    assert again.quantities.torque == pytest.approx(sol.quantities.torque, rel=1e-9)
    # and so does a local solve from it
    assert fem_couette.solve(replace(scene, **{"material.rheology": "local"}), initial=sol).continuation.iterations == 0


def test_a_failed_solve_names_what_to_try():
    """fluidity.hint: a finer mesh where the cells along the band are coarser than about a grain (the default
    graded mesh, 3 d), else a warm start (the continuation's path turned back on a fine mesh); the default
    fluidity degree where g has Omega's degree (2 or more)."""
    from fem_couette.solvers import fluidity

    jop = fem_couette.load_scene(ROOT / "demos/scenes/paper_open.toml", {"physics.centripetal_pressure": False,
                                                                         "material.rheology": "nonlocal"})
    assert "mesh.band_size = 1" in fluidity.hint(jop)
    assert "warm start" in fluidity.hint(replace(jop, **{"mesh.band_size": 1.0}))
    assert "solver.fluidity_degree" not in fluidity.hint(jop)  # the default: g one degree below Omega
    assert "solver.fluidity_degree = 0" in fluidity.hint(replace(jop, **{"solver.fluidity_degree": 2}))
    assert "solver.fluidity_degree" not in fluidity.hint(replace(jop, **{"solver.degree": 1,
                                                                         "solver.fluidity_degree": 1}))


def test_a_local_solve_takes_a_solution_as_its_start():
    """solve(local scene, initial=a Solution): its Omega is the start (mesh sequencing), as a Function would be."""
    local = replace(SCENE, **{"material.rheology": "local", "mesh.cells": [50, 2]})
    coarse = fem_couette.solve(local)
    fine = replace(local, **{"mesh.cells": [100, 2]})
    warm, cold = fem_couette.solve(fine, initial=coarse), fem_couette.solve(fine, initial=coarse.omega)
    assert warm.continuation.iterations == cold.continuation.iterations
    assert math.isclose(warm.quantities.torque, cold.quantities.torque, rel_tol=1e-12)


@pytest.mark.parametrize("name", ["paper_open", "fenistein2004", "annular_shear"])
def test_the_drive_inertial_number_uses_the_drive_scale(name):
    """model.rheology.drive_inertial_number reads the fastest wall as model.scene.drive_scale does."""
    from fem_couette.model.rheology import drive_inertial_number
    from fem_couette.model.scene import drive_scale

    scene = fem_couette.load_scene(ROOT / "demos" / "scenes" / f"{name}.toml")
    m = scene.material
    pressure = m.volume_fraction * m.grain_density * scene.drive.gravity * scene.geometry.fill_height \
        + scene.physics.surface_pressure
    expected = drive_scale(scene) * m.grain_diameter / math.sqrt(pressure / m.grain_density)
    assert math.isclose(drive_inertial_number(scene), expected, rel_tol=1e-14)


def test_a_paper_scene_converges_on_its_shipped_mesh():
    """Issue 17, item 6: paper_open as shipped (P2 Omega on its graded mesh: 3 d along the band, 8 d far from
    it) under the non-local model converges from rest, with the default fluidity of degree 1 (with a P2 one it
    failed after its eps stage crawled: benchmarks/nonlocal_cost.md), and its flow is open like the local one's
    (omega_p at the creep that eps allows). Converged, not only stopped: one more Newton correction (the error
    bars' algebraic part) moves R_c, W (in R_s) and the relative torque by less than 1e-7 (measured 5e-9, 1e-8
    and 1e-8; 8e-6, 1e-6 and 1e-5 when the centripetal pressure's re-solves stopped at the round-off floor after
    one step)."""
    scene = fem_couette.load_scene(ROOT / "demos/scenes/paper_open.toml", {"material.rheology": "nonlocal",
                                                                         "solver.error_bars": True})
    sol = fem_couette.solve(scene)
    assert sol.fields["fluidity"].function_space.element.basix_element.degree == 1
    assert sol.omega.function_space.element.basix_element.degree == 2
    assert sol.quantities.regime == "open" and abs(sol.quantities.precession) < 1e-3, sol.quantities
    algebraic = sol.qoi["_algebraic"]
    assert algebraic["surface_centre"] < 1e-7 and algebraic["surface_width"] < 1e-7, algebraic
    assert algebraic["torque"] < 1e-7 * abs(sol.quantities.torque), algebraic
