"""The rate-independent narrow-band model (fem_couette.coulomb) against exact and independent references.

Units: lengths in R_s, pressure in phi rho_s g R_s, torque in 2 pi mu_s phi rho_s g R_s^4 (see the module).

Asymptotic references derived here (p = 0 unless said):
 - thin layer, r = 1 - w(z), w = O(H^2): with z = H zeta, w = H^2 v and eps = H^2 the torque is
   H^2 int (1 - zeta) [1 + eps (-2 v + v'^2 / 2) + eps^2 (v^2 - v v'^2 - v'^4 / 8)] d zeta; order eps gives
   v0 = zeta - zeta^2 / 2 (regular at the surface), order eps^2 gives v1' = (1 - zeta) / 2, so
   1 - r_c = H^2 / 2 + H^4 / 4 + O(H^6) and T = H^2 / 2 - H^4 / 8 - H^6 / 48 + O(H^8);
 - deep layer (closed), P_b = H + p large: small slope, (P_b r^2 z')' = -r^2, z = (1 - r^2) / (6 P_b),
   T = P_b / 3 - 1 / (90 P_b) + O(P_b^-3);
 - the polygon's end conditions at the singular ends (leading order in the segment length): below a
   stress-free surface the last segment has dr = 2 h^2 / (3 r_c) against the series h^2 / (2 r_c), ratio 4/3;
   at the axis dz = r^2 / (4 P) against r^2 / (6 P), ratio 3/2; under a surcharge (regular end) ratio 1.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import quad

from fem_couette.analysis import coulomb as cb

BAND = {"open": cb.open_band, "closed": cb.closed_band}


def order(values):
    """Observed convergence order from values at N, 2N, 4N."""
    a, b, c = values
    return math.log2(abs(a - b) / abs(b - c))


def end_node(band):
    return band.r[-1] if band.branch == "open" else band.z[-1]


def el_residual(band):
    """max |P r theta' + 2 P sin theta + r cos theta| ((EL) times P r) over the middle 80% of the nodes,
    theta' from the turning angle of the polygon over the mean of its two segments."""
    x = np.column_stack([band.r, band.z])
    e = np.diff(x, axis=0)
    L = np.hypot(e[:, 0], e[:, 1])
    theta = np.arctan2(e[:, 1], e[:, 0])
    turn = np.diff(theta)
    curvature = turn / (0.5 * (L[:-1] + L[1:]))
    theta_node = theta[:-1] + 0.5 * turn
    r, P = band.r[1:-1], band.height_ratio + band.surface_pressure - band.z[1:-1]
    residual = np.abs(P * r * curvature + 2 * P * np.sin(theta_node) + r * np.cos(theta_node))
    n = len(residual)
    return residual[n // 10: n - n // 10].max()


@pytest.fixture(scope="module")
def folds():
    return cb.coexistence()


@pytest.fixture(scope="module")
def switch(folds):
    return cb.switch_height(coexistence_range=folds)


# ------------------------------------------------------------------------------------ torque functional


@pytest.mark.parametrize("p", [0.0, 0.3])
def test_polygon_torque_is_the_exact_line_integral(p):
    rng = np.random.default_rng(7)
    r, z, H = rng.uniform(0, 1.5, 6), np.sort(rng.uniform(0, 0.8, 6)), 0.8
    exact = 0.0
    for (r0, z0), (r1, z1) in zip(zip(r[:-1], z[:-1]), zip(r[1:], z[1:])):
        length = math.hypot(r1 - r0, z1 - z0)
        exact += quad(lambda s, r0=r0, r1=r1, z0=z0, z1=z1: (H + p - (z0 + s * (z1 - z0))) * (r0 + s * (r1 - r0)) ** 2,
                      0, 1, epsabs=0, epsrel=1e-13)[0] * length
    assert cb.band_torque(r, z, H, p) == pytest.approx(exact, rel=1e-13)


@pytest.mark.parametrize("H,p", [(0.3, 0.0), (1.2, 0.0), (0.5, 0.25)])
def test_disc_slip_and_vertical_wall_closed_forms(H, p):
    flat = np.linspace(1.0, 0.0, 7)
    assert cb.band_torque(flat, 0 * flat, H, p) == pytest.approx(cb.disc_slip_torque(H, p), rel=1e-14)
    assert cb.disc_slip_torque(H, p) == (H + p) / 3
    wall = np.linspace(0.0, H, 5)  # (1, 0) to (1, H): int (H + p - z) dz
    assert cb.band_torque(1 + 0 * wall, wall, H, p) == pytest.approx(H**2 / 2 + p * H, rel=1e-14)


@pytest.mark.parametrize("factor", [0.25, 3.0])
def test_torque_scales_as_length_to_the_fourth(factor):
    band = cb.open_band(0.45, 0.1, nodes=50)
    H, p = band.height_ratio, band.surface_pressure
    T = cb.band_torque(band.r, band.z, H, p)
    scaled = cb.band_torque(factor * band.r, factor * band.z, factor * H, factor * p)  # P ~ length
    assert scaled == pytest.approx(factor**4 * T, rel=1e-13)
    # dimensional: R_s = 0.09 m, phi rho_s g = 0.6 * 2500 * 9.81 Pa/m, mu_s = 0.38
    R_s, weight, mu_s = 0.09, 0.6 * 2500 * 9.81, 0.38
    T_si = 2 * math.pi * mu_s * weight * cb.band_torque(R_s * band.r, R_s * band.z, R_s * H, R_s * p)
    assert T_si == pytest.approx(2 * math.pi * mu_s * weight * R_s**4 * T, rel=1e-13)
    P_bottom = weight * R_s * (H + p)
    assert T_si / (2 * math.pi * mu_s * P_bottom * R_s**3) == pytest.approx(
        T / (H + p), rel=1e-13)


# ------------------------------------------------------------------------------- discretisation, methods

CASES = [("open", 0.3, 0.0), ("open", 0.72, 0.0), ("open", 0.6, 0.2), ("closed", 0.8, 0.0),
         ("closed", 1.5, 0.0), ("closed", 0.6, 0.3)]


@pytest.mark.parametrize("branch,H,p", CASES)
def test_euler_lagrange_residual_decreases_at_second_order(branch, H, p):
    coarse, fine = (BAND[branch](H, p, nodes=n) for n in (50, 100))
    r1, r2 = el_residual(coarse), el_residual(fine)
    assert abs(math.log2(r1 / r2) - 2) < 0.1


@pytest.mark.parametrize("branch,H,p", CASES)
def test_polygon_converges_at_the_expected_order(branch, H, p):
    bands = [BAND[branch](H, p, nodes=n) for n in (25, 50, 100)]
    torques = [cb.band_torque(b.r, b.z, H, p) for b in bands]
    assert abs(order(torques) - 2) < 0.05  # the polygon Ritz energy: O(N^-2)
    assert all(a > b for a, b in itertools.pairwise(torques))  # an upper bound, decreasing
    ends = order([end_node(b) for b in bands])
    if branch == "open" and p > 0:  # regular end
        assert abs(ends - 2) < 0.05
    else:  # singular end: N^-2 ln N, order 2 - log2(ln 2N / ln N) ~ 1.8 here, rising towards 2
        assert 1.75 < ends < 2.0
    assert abs(order([b.stability for b in bands]) - 2) < 0.3  # second variation converges too


@pytest.mark.parametrize("branch,H,p", CASES + [("open", 0.05, 0.0), ("closed", 10.0, 0.0)])
def test_shooting_and_polygon_agree_within_the_error_estimate(branch, H, p):
    band = BAND[branch](H, p)
    assert band.nodes == 2 * cb.NODES and band.is_minimum
    assert abs(band.end - band.shooting_end) <= band.end_error
    assert abs(band.torque - band.shooting_torque) <= band.torque_error
    assert band.r[0] == 1.0 and band.z[0] == 0.0
    assert (band.z[-1] == H) if branch == "open" else (band.r[-1] == 0.0)  # on the free boundary
    assert abs(end_node(band) - band.end) == pytest.approx(band.end_error, rel=1e-6)  # (4 X_2N - X_N) / 3
    # monotone, inside the container
    assert np.all(np.diff(band.r) < 0) and np.all(np.diff(band.z) > 0)
    assert band.r.max() <= 1.0 and band.z.min() >= 0 and band.z.max() <= H  # R_o = 1.5 never reached


@pytest.mark.parametrize("branch,H,p,reference", [("open", 0.5, 0.0, 4 / 3), ("open", 0.5, 0.1, 1.0),
                                                  ("closed", 1.0, 0.0, 1.5)])
def test_end_segment_matches_the_end_condition(branch, H, p, reference):
    """Below a stress-free surface and at the axis the polygon meets the boundary at right angles
    with the leading-order end conditions of the module docstring; under a surcharge it follows the
    regular series r = r_c + u^2 / r_c."""
    ratios = []
    for n in (25, 50, 100):
        b = BAND[branch](H, p, nodes=n)
        if branch == "open":
            u, k = H - b.z[-2], (1 / (2 * b.r[-1]) if p == 0 else 1 / b.r[-1])
            ratios.append((b.r[-2] - b.r[-1]) / (k * u * u))
        else:
            ratios.append((b.z[-1] - b.z[-2]) / (b.r[-2] ** 2 / (6 * (H + p - b.z[-1]))))
    assert abs(ratios[2] - reference) < abs(ratios[0] - ratios[1])


@pytest.mark.parametrize("branch,H,saddle", [("open", 0.72, False), ("open", 0.72, True),
                                             ("open", 0.74, True), ("closed", 0.72, False),
                                             ("closed", 0.70, True), ("closed", 0.70, False)])
def test_second_variation_agrees_with_the_jacobi_sign(branch, H, saddle):
    """Shooting classifies by the sign of dr_bottom/dq, the polygon by its Hessian: independent."""
    kinds = {is_min for _, is_min in cb.stationary_points(branch, H)}
    assert (not saddle) in kinds
    band = BAND[branch](H, saddle=saddle)
    assert band.is_minimum == (not saddle) and (band.stability > 0) == (not saddle)
    assert abs(band.end - band.shooting_end) <= band.end_error


# ---------------------------------------------------------------------------------------- asymptotics


def test_thin_layer_ends_at_the_disc_edge_with_the_derived_series():
    H = np.array([0.1, 0.05])
    bands = [cb.open_band(h, nodes=50) for h in H]
    rc = np.array([b.shooting_end for b in bands])
    T = np.array([b.shooting_torque for b in bands])
    end_coefficient = (1 - rc - H**2 / 2) / H**4  # -> 1/4 + O(H^2)
    torque_coefficient = (T / H**2 - 0.5 + H**2 / 8) / H**4  # -> -1/48 + O(H^2)
    for c, exact in ((end_coefficient, 0.25), (torque_coefficient, -1 / 48)):
        extrapolated = (4 * c[1] - c[0]) / 3
        assert abs(extrapolated - exact) < abs(c[1] - c[0])
    assert 1 - rc[1] == pytest.approx(H[1] ** 2 / 2, rel=H[1] ** 2)  # r_c -> R_s as H -> 0


def test_deep_layer_flattens_towards_disc_slip():
    P = np.array([10.0, 20.0])
    bands = [cb.closed_band(h, nodes=50) for h in P]
    height = 6 * P * np.array([b.shooting_end for b in bands])  # -> 1 + O(P^-2)
    torque = 90 * P * (np.array([b.shooting_torque for b in bands]) - P / 3)  # -> -1 + O(P^-2)
    for c, exact in ((height, 1.0), (torque, -1.0)):
        extrapolated = (4 * c[1] - c[0]) / 3
        assert abs(extrapolated - exact) < abs(c[1] - c[0])
    assert bands[1].torque_ratio < 1 / 3


@pytest.mark.parametrize("H", [0.75, 1.0, 1.5, 3.0])
def test_dome_beats_disc_slip(H):
    band = cb.closed_band(H, nodes=50)
    assert band.torque < cb.disc_slip_torque(H) and band.torque_ratio < 1 / 3


def test_closed_band_sees_surface_pressure_only_through_H_plus_p():
    a, b = cb.closed_band(0.5, 0.3, nodes=50), cb.closed_band(0.8, 0.0, nodes=50)
    assert a.end == pytest.approx(b.end, rel=1e-12) and a.torque == pytest.approx(b.torque, rel=1e-12)
    assert a.torque_ratio == pytest.approx(b.torque_ratio, rel=1e-12)


# -------------------------------------------------------------------------------- branches, selection


def test_thin_layer_is_open_and_deep_layer_closed():
    assert cb.closed_band(0.2) is None and cb.open_band(1.5) is None
    thin, deep = cb.selected(0.2), cb.selected(1.5)
    assert thin.branch == "open" and thin.is_minimum and 0.9 < thin.end < 1
    assert deep.branch == "closed" and deep.is_minimum and 0 < deep.end < 0.2


def test_coexistence_range_is_where_both_minima_exist_to_1e_6(folds):
    low, high = folds
    assert 0.2 < low < high < 1.5
    has_min = lambda branch, H: any(m for _, m in cb.stationary_points(branch, H))
    assert not has_min("closed", low - 1e-6) and has_min("closed", low + 1e-6)
    assert has_min("open", high - 1e-6) and not has_min("open", high + 1e-6)


def test_switch_height_inside_coexistence_to_1e_6(folds, switch):
    low, high = folds
    assert low < switch < high
    gap = lambda H: cb.open_band(H, nodes=25).shooting_torque - cb.closed_band(H, nodes=25).shooting_torque
    assert gap(switch - 1e-6) < 0 < gap(switch + 1e-6)
    o, c = cb.open_band(switch), cb.closed_band(switch)  # the polygons agree that the torques are equal
    assert abs(o.torque - c.torque) <= o.torque_error + c.torque_error
    assert cb.selected(switch - 0.01).branch == "open" and cb.selected(switch + 0.01).branch == "closed"
    below, above = cb.open_band(switch - 0.01), cb.closed_band(switch + 0.01)
    assert cb.closed_band(switch - 0.01).torque > below.torque  # both exist, the closed one costs more
    assert cb.open_band(switch + 0.01).torque > above.torque


def test_surface_pressure_moves_the_closed_fold_by_p(folds):
    """The closed branch depends on H + p only, so under p = 0.1 its fold is at H_low - 0.1."""
    low = folds[0] - 0.1
    has_min = lambda H: any(m for _, m in cb.stationary_points("closed", H, 0.1))
    assert not has_min(low - 1e-6) and has_min(low + 1e-6)


def test_scan_rows_for_tables_and_figures(switch):
    heights = [0.3, switch - 0.005, switch + 0.005, 1.0]
    rows = cb.scan(heights, nodes=25)
    assert [r["height_ratio"] for r in rows] == heights
    assert [r["selected"] for r in rows] == ["open", "open", "closed", "closed"]
    assert [r["precession"] for r in rows] == [0.0, 0.0, 1.0, 1.0]
    assert rows[0]["closed_axis_height"] is None and rows[3]["open_surface_radius"] is None
    for r in rows[1:3]:  # coexistence: both present
        assert 0 < r["open_surface_radius"] < 1 and 0 < r["closed_axis_height"] < r["height_ratio"]
        assert r["open_torque_ratio"] == pytest.approx(r["open_torque"] / r["height_ratio"])
    assert rows[1]["open_torque"] < rows[1]["closed_torque"] and rows[2]["closed_torque"] < rows[2]["open_torque"]


@pytest.mark.parametrize("kwargs", [{"height_ratio": 0.0}, {"height_ratio": -1.0}, {"height_ratio": math.nan},
                                    {"height_ratio": 0.5, "surface_pressure": -0.1},
                                    {"height_ratio": 0.5, "outer_radius": 1.0}])
def test_bad_input_is_refused(kwargs):
    with pytest.raises(ValueError):
        cb.open_band(**kwargs)
