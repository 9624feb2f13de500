"""Error bars (studies.error_bars) against errors known independently: the annular shear cell's closed-form
torque (tests/test_cells.py derives it), a tightly converged Newton solve for the algebraic part, and the
two-level formula on a sequence with a known limit. And the --tolerance loop: it stops where asked, or says
why it cannot, with exit codes 2 and 3."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest
from scipy.optimize import brentq
from test_cells import ANNULAR, ANNULUS

import fem_couette
from fem_couette import cli
from fem_couette.model.scene import SceneError, replace, scale_mesh_sizes
from fem_couette.studies import error_bars

ROOT = Path(__file__).resolve().parent.parent


def test_two_level_formula_recovers_a_known_limit():
    """q_h = q* + C h^p on meshes h and 2h: |q_h - q_H| / (2^p - 1) is exactly |q_h - q*|, for either sign of C
    and p = 1, 2, 3; a quantity missing on either mesh has no estimate."""
    for p in (1, 2, 3):
        for c in (0.3, -2.0):
            h, limit = 0.01, 1.7
            fine = {name: limit + c * h**p for name in error_bars.QUANTITIES}
            coarse = {name: limit + c * (2 * h) ** p for name in error_bars.QUANTITIES}
            coarse["axis_centre"] = None
            errors = error_bars.discretisation_errors(fine, coarse, 2.0, float(p))
            assert errors["axis_centre"] is None
            assert errors["torque"] == pytest.approx(abs(c) * h**p, rel=1e-9)


def test_enriched_scale_recovers_a_p_version_limit():
    """q_p = q* + C p^(-2 s), the p-version converging at twice an h-rate s (Babuska & Suri): the enriched
    difference |q_p - q_(p+1)| times enriched_scale is exactly |q_p - q*|, s being the order assumed_order gives
    (P1 and P2, on the split no-slip bottom and a frictionless one: s = 1, 1.5, 1, 2)."""
    for degree, bottom in ((1, "split"), (2, "split"), (1, "frictionless"), (2, "frictionless")):
        scene = replace(ANNULUS["scene"], **{"solver.degree": degree, "geometry.bottom": bottom})
        s = error_bars.assumed_order(scene)
        assert s == (min(degree, 1.5) if bottom == "split" else degree)
        for c in (0.3, -2.0):
            limit = 1.7
            q_p, q_richer = (limit + c * k ** (-2 * s) for k in (degree, degree + 1))
            assert abs(q_p - q_richer) * error_bars.enriched_scale(scene) == pytest.approx(abs(q_p - limit), rel=1e-12)


@pytest.fixture(scope="module")
def annulus_bars():
    """P2 on 16 and 32 cells across the annulus, each with its two-level error bars."""
    out = {}
    for n in (16, 32):
        sol = fem_couette.solve(replace(ANNULUS["scene"], **{"mesh.cells": [n, 2],
                                                             "solver.error_estimate": "two-level"}))
        out[n] = error_bars.attach(sol)
    return out


def test_a_solve_from_its_own_result_has_the_same_bars(annulus_bars):
    """solve(scene, initial=its own Solution), what `fem-couette solve --initial DIR` does with DIR a result of
    the same scene: Newton has nothing left to do (no iteration, so no factorisation of its own to reuse for the
    algebraic part's correction: PETSc stopped with "Not for unassembled matrix"); the bars are made all the
    same, and they are the first solve's."""
    first = annulus_bars[16]
    again = error_bars.attach(fem_couette.solve(first.scene, initial=first))
    assert again.continuation.iterations == 0
    for name in ("torque", "surface_centre", "surface_width"):
        a, b = getattr(first.error_bars, name), getattr(again.error_bars, name)
        assert b.value == pytest.approx(a.value, rel=1e-9) and b.error == pytest.approx(a.error, rel=1e-6), name
        assert b.algebraic is not None and b.algebraic <= 1e-6 * b.error, (name, b)


def test_annulus_torque_bar_covers_the_closed_form(annulus_bars):
    """The exact torque lies within value +- error, and the bar is informative: less than 10 times the true
    error (measured 3.8 and 5.8: the torque converges faster than the h^p the estimate assumes), and smaller on
    the finer mesh."""
    for n, sol in annulus_bars.items():
        bar = sol.error_bars.torque
        true = abs(bar.value - ANNULUS["torque"])
        assert true <= bar.error < 10 * true, (n, bar, true)
        assert bar.value == sol.quantities.torque
        # the regularisation (eps = 1e-4 Omega_0) and Newton parts are far below the mesh's here
        assert bar.regularisation < 1e-3 * bar.discretisation and bar.algebraic < 1e-6 * bar.discretisation
    assert annulus_bars[32].error_bars.torque.error < annulus_bars[16].error_bars.torque.error
    # a quantity the flow does not have (no axis in an annulus) has no bar
    assert annulus_bars[32].error_bars.precession.error is None


@pytest.mark.parametrize("cells", [16, 32])
def test_enriched_torque_bar_matches_the_closed_form(cells):
    """solver.error_estimate = "enriched" (a warm P3 solve on the same mesh): its discretisation part of the
    torque is within [1/3, 3] of the true error against the closed form (measured 1.11 and 0.98 on 16 and 32
    cells; 0.89 and 0.79 before its p-version scale, 1.25 on this frictionless bottom), without a coarse solve,
    and says which method it is."""
    scene = replace(ANNULUS["scene"], **{"mesh.cells": [cells, 2], "solver.error_estimate": "enriched"})
    sol = error_bars.attach(fem_couette.solve(scene))
    bar = sol.error_bars.torque
    true = abs(bar.value - ANNULUS["torque"])
    assert 1 / 3 <= bar.discretisation / true <= 3, (bar, true)
    assert bar.error >= bar.discretisation and bar.method == error_bars.ENRICHED_METHOD
    assert sol.error_bars.coarse_dofs == 0 and sol.error_bars.note == ""


def test_enriched_and_two_level_regularisation_parts_agree():
    """Both estimates take the regularisation part from the tangent of the solve's own Newton system, so they
    are the same numbers; a solve without one (solver.error_bars = false) gets the enriched bars' from the
    tangent of the degree p + 1 solve instead, which on Jop's cell (the paper scene twice as coarse, two-band
    flow at H/R_s = 0.72) is within a factor of 2 of it for omega_p, the surface band's centre and the torque
    (P2 / P3 measured 1.80, 0.97 and 1.00: on this mesh the P2 and the P3 flow's omega_p depend on eps
    differently, each tangent agreeing with its own flow's secant, test_regularisation_tangent_...)."""
    scene = fem_couette.load_scene(ROOT / "demos/scenes/paper_open.toml", {
        "solver.tolerances": {}, "physics.centripetal_pressure": False, "geometry.fill_height": 0.72 * 0.09,
        "solver.error_estimate": "two-level"})
    sol = fem_couette.solve(scale_mesh_sizes(scene, 2.0))
    two_level = error_bars.estimate(sol)
    rich = error_bars.estimate(replace_solution_scene(sol, {"solver.error_estimate": "enriched"}))
    assert rich.precession.method == error_bars.ENRICHED_METHOD and two_level.precession.method == error_bars.METHOD
    without = replace_solution_scene(sol, {"solver.error_estimate": "enriched"})
    without.qoi = {k: v for k, v in sol.qoi.items() if k != "_regularisation_limit"}
    stand_in = error_bars.estimate(without)
    for name in ("precession", "surface_centre", "torque"):
        a, b = getattr(two_level, name).regularisation, getattr(rich, name).regularisation
        assert a == pytest.approx(b, rel=1e-12), (name, a, b)
        c = getattr(stand_in, name).regularisation
        assert 0.5 <= a / c <= 2, (name, a, c)


def test_enriched_difference_is_that_of_a_degree_p_plus_1_solve_at_round_off():
    """The enriched estimate's P3 solve stops at studies.error_bars.ENRICHED_RTOLS of its stages' first residuals
    and then takes one more Newton correction with its last factorisation (steady.enriched's ``correct``):
    |q_h - q^(p+1)| is then within 2 % of the same difference with the stage at eps run to round-off for every
    quantity, on Jop's cell twice as coarse as shipped at H/R_s = 0.5, 3.2 rad/s (measured 0.6 %; without the
    correction the torque's was 8.3 % off: benchmarks/enriched_algebraic.md has all 80 meshes)."""
    from fem_couette.solvers import steady

    scene = fem_couette.load_scene(ROOT / "demos/scenes/paper_open.toml", {
        "solver.tolerances": {}, "physics.centripetal_pressure": False, "geometry.fill_height": 0.5 * 0.09,
        "drive.disc_angular_velocity": 3.2, "solver.error_bars": False})
    sol = fem_couette.solve(scale_mesh_sizes(scene, 2.0))
    shipped, _ = steady.enriched(sol, error_bars.ENRICHED_FACTOR, error_bars.ENRICHED_RTOLS)
    exact, _ = steady.enriched(sol, error_bars.ENRICHED_FACTOR, (error_bars.ENRICHED_RTOLS[0], 0.0), correct=False)
    fine = sol.quantities
    checked = 0
    for name in error_bars.QUANTITIES:
        if getattr(fine, name) is None or getattr(exact, name) is None:
            continue
        reference = abs(getattr(fine, name) - getattr(exact, name))
        assert abs(getattr(fine, name) - getattr(shipped, name)) == pytest.approx(reference, rel=0.02), name
        checked += 1
    assert checked >= 4


def test_regularisation_tangent_matches_a_second_solve():
    """steady.regularisation_limit (q - eps dq/deps from the tangent of the converged Newton solve, no second
    solve) against the secant of a second solve at 2 eps on the same mesh, q(eps) - q(2 eps), signs included:
    on Jop's cell (two-band, H/R_s = 0.72, the paper mesh twice as coarse, P2) for omega_p, the surface band's
    centre and width, and the torque, whose field and explicit eps-dependences nearly cancel (it is
    stationary). Where q is linear in eps the two are equal; measured 1.06, 1.00, 1.01 and 0.93."""
    from fem_couette.analysis.quantities import Quantities
    from fem_couette.solvers import steady

    scene = scale_mesh_sizes(fem_couette.load_scene(ROOT / "demos/scenes/paper_open.toml", {
        "solver.tolerances": {}, "physics.centripetal_pressure": False, "solver.error_bars": False,
        "geometry.fill_height": 0.72 * 0.09}), 2.0)
    sol = fem_couette.solve(scene)
    problem, newton = steady.build(scene, sol.section)
    steady.converge(problem, newton, sol.omega, steady.Counts())
    qoi = steady.measure(problem, newton)
    here = Quantities.from_qoi(qoi, scene)
    limit = Quantities.from_qoi(steady.regularisation_limit(problem, newton, qoi), scene)
    assert problem.omega.x.array == pytest.approx(sol.omega.x.array, abs=1e-9)  # the field is restored
    eps = scene.physics.regularisation_size
    wider = fem_couette.solve(replace(scene, **{"physics.regularisation_size": 2 * eps,
                                                "solver.regularisation_start": 2 * eps}),
                              initial=sol, section=sol.section)
    for name in ("precession", "surface_centre", "surface_width", "torque"):
        tangent = getattr(here, name) - getattr(limit, name)
        secant = getattr(wider.quantities, name) - getattr(here, name)
        assert 0.75 <= tangent / secant <= 1.25, (name, tangent, secant)


def replace_solution_scene(sol, changes: dict):
    """``sol`` with its scene's keys changed (what the error bars read from it), the solve itself unchanged."""
    sol.scene = replace(sol.scene, **changes)
    return sol


def test_enriched_solve_keeps_the_centripetal_pressure_of_its_start():
    """paper_open as shipped (the centripetal pressure on): the degree p + 1 continuation starts with the P_c of
    the degree-p flow it starts from. It used to start hydrostatic, so that the fixed point after its first
    stage (10 eps) had the whole P_c to find: its re-solve cycled at ||F|| ~ 1e-5 for 30 iterations, and the
    estimate went again from lambda = g / s (2.7 s against 0.9 s, the same bars)."""
    scene = fem_couette.load_scene(ROOT / "demos/scenes/paper_open.toml", {"solver.tolerances": {}})
    assert scene.physics.centripetal_pressure
    lines = []
    error_bars.enriched_errors(fem_couette.solve(scene), log=lines.append)
    assert len(lines) == 2 and all("CONVERGED" in line for line in lines), lines


def test_enriched_falls_back_to_two_level_where_its_solve_fails(monkeypatch):
    """Where the solve of degree p + 1 fails, the bars are the two-level ones, and the note says why; their
    regularisation part from the solve's own tangent, as the enriched bars' is."""
    from fem_couette.errors import ConvergenceError

    def fails(*args, **kwargs):
        raise ConvergenceError("Newton failed at continuation stage 1 (regularisation 1e-3 1/s): DIVERGED_MAX_IT")

    monkeypatch.setattr(error_bars, "enriched", fails)
    scene = replace(ANNULUS["scene"], **{"mesh.cells": [16, 2], "solver.error_estimate": "enriched"})
    bars = error_bars.estimate(fem_couette.solve(scene))
    assert bars.torque.method == error_bars.METHOD and bars.coarse_dofs > 0
    assert "the enriched solve failed (Newton failed at continuation stage 1" in bars.note
    true = abs(bars.torque.value - ANNULUS["torque"])
    assert true <= bars.torque.error


def test_enriched_needs_a_local_law_of_degree_1_or_2():
    for changes in ({"solver.degree": 3}, {"material.rheology": "nonlocal"}):
        with pytest.raises(SceneError, match="solver.error_estimate = 'enriched'"):
            replace(ANNULUS["scene"], **{"solver.error_estimate": "enriched", **changes})


@pytest.mark.parametrize("tolerance", [1e-3, 1e-4, 1e-5])
def test_algebraic_part_measures_the_newton_error(tolerance):
    """Newton stopped early (solver.torque_tolerance loosened): the algebraic part of the torque's bar, one
    more Newton correction, is within a factor 3 of the change to the tightly converged torque."""
    scene = replace(ANNULUS["scene"], **{"mesh.cells": [32, 2], "solver.newton": "primal"})
    tight = fem_couette.solve(scene)
    loose = fem_couette.solve(replace(scene, **{"solver.torque_tolerance": tolerance}))
    true = abs(loose.quantities.torque - tight.quantities.torque)
    estimate = loose.qoi["_algebraic"]["torque"]
    assert true > 0 and 1 / 3 < estimate / true < 3, (estimate, true)


@pytest.fixture(scope="module")
def nonlocal_annulus():
    """The annulus under the non-local model, P2 on 100 cells across, Newton to the scene's tolerance."""
    return replace(ANNULUS["scene"], **{"material.rheology": "nonlocal", "mesh.cells": [100, 2]})


@pytest.mark.parametrize("tolerance", [1e-3, 1e-4])
def test_nonlocal_algebraic_part_measures_the_newton_error(nonlocal_annulus, tolerance):
    """As for the local law, on the mixed (Omega, g) system: Newton stopped early, the algebraic part of the
    torque's bar (one more Newton correction with the Jacobian at the converged state) is within a factor 3 of
    the change to the solve at the scene's tolerance (measured 0.96 and 1.00; that solve's own algebraic part,
    2e-9 N m, is 300 times below the smaller change)."""
    tight = fem_couette.solve(nonlocal_annulus)
    loose = fem_couette.solve(replace(nonlocal_annulus, **{"solver.torque_tolerance": tolerance}))
    true = abs(loose.quantities.torque - tight.quantities.torque)
    estimate = loose.qoi["_algebraic"]["torque"]
    assert tight.qoi["_algebraic"]["torque"] < 0.01 * true
    assert true > 0 and 1 / 3 < estimate / true < 3, (estimate, true)


def test_nonlocal_tolerance_is_met_against_the_1d_reference():
    """--tolerance under the non-local model: from 16 cells across the annulus (torque error 1.6e-5 N m against
    the independent 1D solution of tests/test_nonlocal.py), refined until the torque's estimated error is
    within T = 2e-6 N m: more than one mesh, and the true error within T too."""
    from test_nonlocal import REFERENCE, SCENE

    tolerance = 2e-6
    sol = fem_couette.solve_to_tolerance(replace(SCENE, **{"mesh.cells": [16, 2]}), {"torque": tolerance})
    assert sol.tolerance_steps >= 2
    assert sol.error_bars.torque.error <= tolerance
    assert abs(sol.quantities.torque - REFERENCE.torque) <= tolerance


def test_nonlocal_bars_carry_every_part_and_estimate_the_smoothing():
    """Jop's cell under the non-local model (P1, cells of 2 grains): each quantity's bar has its three parts
    and their sum; the regularisation part includes the smoothing delta's, whose estimate
    |q(4 delta) - q(delta)| / (4^1 - 1) is within a factor 3 of the change from delta to delta / 16 (the
    delta -> 0 limit, on the same mesh) in R_c, W and the torque (measured 1.8, 2.0, 1.5; with the order 2
    assumed before, 0.36, 0.39, 0.30). omega_p is left out: its change (4e-8) falls faster with delta (27
    times per factor 4), and the order 1 over-estimates it 8 times (a safe side, and 1e-4 of its bar)."""
    from test_pseudo_transient import jop_cell_on_cells_of_two_grains

    scene = jop_cell_on_cells_of_two_grains()
    sol = error_bars.attach(fem_couette.solve(scene))
    assert sol.error_bars.note == ""
    for name in ("precession", "surface_centre", "surface_width", "torque"):
        bar = getattr(sol.error_bars, name)
        parts = (bar.discretisation, bar.regularisation, bar.algebraic)
        assert all(p is not None and p >= 0 for p in parts), (name, bar)
        assert bar.error == pytest.approx(sum(parts), rel=1e-12)
        assert bar.algebraic < 0.01 * bar.discretisation, (name, bar)
    delta = scene.physics.fluidity_smoothing
    wider, limit = (fem_couette.solve(replace(scene, **{"physics.fluidity_smoothing": delta * f}), initial=sol)
                    for f in (error_bars.REGULARISATION_FACTOR, 1 / 16))
    estimated = error_bars.regularisation_errors(sol, wider, error_bars.SMOOTHING_ORDER)
    for name in ("surface_centre", "surface_width", "torque"):
        true = abs(getattr(sol.quantities, name) - getattr(limit.quantities, name))
        assert true > 10 * sol.qoi["_algebraic"][name], name  # a change the Newton error cannot fake
        assert 1 / 3 < estimated[name] / true < 3, (name, estimated[name], true)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fem_couette", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def test_tolerance_is_met_against_the_closed_form(tmp_path):
    """solve --tolerance torque=T from 16 cells: more than one mesh, the estimated error at most T, and the true
    error (closed form) too; results.json has each quantity's value, error and parts."""
    tolerance = 5e-6  # N m: about 1/40 of the 16-cell mesh's error
    t0 = time.monotonic()
    done = _cli("solve", ANNULAR, "--set", "mesh.cells=[16, 2]", "--tolerance", f"torque={tolerance}", "--out",
                tmp_path / "out", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    bar = results["error_bars"]["torque"]
    assert results["tolerance_steps"] >= 2
    assert bar["error"] <= tolerance and abs(bar["value"] - ANNULUS["torque"]) <= tolerance
    assert set(bar) == {"value", "error", "discretisation", "regularisation", "algebraic", "method"}
    assert bar["method"] == error_bars.METHOD  # "auto" takes the two-level bars for --tolerance
    assert results["scene"]["solver"]["tolerances"] == {"torque": tolerance}
    w = results["wall_time"]
    assert w["error_bars"] > 0 and w["earlier_steps"] > 0
    # every mesh's solve and estimate is in the total, which the process seen from outside bounds
    assert w["startup"] + w["earlier_steps"] + w["solve"] + w["error_bars"] + w["output"] <= w["total"]
    assert w["total"] <= time.monotonic() - t0
    assert "+-" in done.stdout


def test_tolerance_beyond_the_budget_ends_with_exit_3(tmp_path):
    """A tolerance the cell budget cannot reach: exit 3, one line naming the budget; a bad --tolerance: exit 2."""
    done = _cli("solve", ANNULAR, "--set", "mesh.cells=[16, 2]", "--set", "solver.max_cells=200", "--tolerance",
                "torque=1e-12", "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    assert done.returncode == cli.EXIT_CONVERGENCE == 3, done.stderr
    line = done.stderr.strip()
    assert "\n" not in line and "tolerance not met" in line and "solver.max_cells" in line
    for bad in ("torque", "torque=abc", "width=1e-3", "torque=-1"):
        done = _cli("solve", ANNULAR, "--tolerance", bad, "--out", tmp_path / "bad", "--quiet", cwd=tmp_path)
        assert done.returncode == cli.EXIT_INPUT == 2, (bad, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
        assert not (tmp_path / "bad").exists()


def test_assumed_order():
    """The degree on a frictionless bottom; at most 1.5 where a no-slip bottom's velocity jumps."""
    split = fem_couette.load_scene(ANNULAR.parent / "paper_open.toml")
    assert error_bars.assumed_order(ANNULUS["scene"]) == 2.0
    assert error_bars.assumed_order(split) == 1.5
    assert error_bars.assumed_order(replace(split, **{"solver.degree": 1})) == 1.0


def test_auto_error_estimate_is_enriched_where_it_applies():
    """solver.error_estimate = "auto" (the default): the enriched estimate for the local law at degree 1 or 2,
    the two-level one at degree 3 and for the non-local model; a method named is taken as it is."""
    from fem_couette.model.scene import error_estimate

    scene = ANNULUS["scene"]
    assert scene.solver.error_estimate == "auto"
    assert error_estimate(scene) == "enriched"
    assert error_estimate(replace(scene, **{"solver.degree": 1})) == "enriched"
    assert error_estimate(replace(scene, **{"solver.degree": 3})) == "two-level"
    assert error_estimate(replace(scene, **{"material.rheology": "nonlocal"})) == "two-level"
    assert error_estimate(replace(scene, **{"solver.error_estimate": "two-level"})) == "two-level"


def test_a_default_solve_has_the_enriched_bars():
    """A solve with nothing set carries the enriched bars (no coarse solve), their regularisation part from the
    tangent of the solve's own Newton system."""
    sol = error_bars.attach(fem_couette.solve(replace(ANNULUS["scene"], **{"mesh.cells": [16, 2]})))
    assert sol.error_bars.torque.method == error_bars.ENRICHED_METHOD and sol.error_bars.coarse_dofs == 0
    assert "_regularisation_limit" in sol.qoi  # the regularisation part: the solve's own tangent


def test_tolerances_key_is_checked():
    with pytest.raises(SceneError, match="solver.tolerances"):
        replace(ANNULUS["scene"], **{"solver.tolerances": {"omega": 1e-3}})


def test_sweep_with_a_tolerance_refines_each_case(tmp_path):
    """sweep --tolerance torque=T: every case's torque_error column is at most T, and each case's torque is
    within T of its own closed form (the wall rate is what the sweep varies)."""
    tolerance = 5e-6
    rates = (0.0033671751485073717, 0.005)
    done = _cli("sweep", ANNULAR, "--set", "mesh.cells=[16, 2]", "--vary",
                "drive.inner_wall_angular_velocity=" + ",".join(map(repr, rates)), "--tolerance",
                f"torque={tolerance}", "--out", tmp_path / "sweep", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rows = json.loads((tmp_path / "sweep" / "sweep.json").read_text())["rows"]
    assert len(rows) == 2
    for row, rate in zip(rows, rates, strict=True):
        exact = _annulus_torque(rate)
        assert row["torque_error"] <= tolerance and abs(row["torque"] - exact) <= tolerance, (row, exact)


def _annulus_torque(rate: float) -> float:
    """The closed-form torque 2 pi R_i^2 mu_i P H of the annular scene with its inner wall at ``rate``
    (tests/test_cells.py derives it): mu_i solves Omega(R_i; mu_i) = rate."""
    scene = ANNULUS["scene"]
    m, g, pressure = scene.material, scene.geometry, scene.physics.surface_pressure
    prefactor = m.I_0 * math.sqrt(pressure / m.grain_density) / (2 * m.grain_diameter)

    def wall_rate(mu):
        return prefactor * ((m.mu_2 - m.mu_s) / m.mu_2 * math.log((m.mu_2 - m.mu_s) / (m.mu_2 - mu))
                            - m.mu_s / m.mu_2 * math.log(mu / m.mu_s))

    mu_i = brentq(lambda mu: wall_rate(mu) - rate, m.mu_s * (1 + 1e-12), 0.999 * m.mu_2, xtol=1e-15)
    return 2 * math.pi * g.inner_radius**2 * mu_i * pressure * g.fill_height

