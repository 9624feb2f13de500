"""Rate-independent (Coulomb) narrow shear band of the split-bottom cell: Unger, Torok, Kertesz & Wolf,
PRL 93, 214301 (2004).

As the rate goes to 0 the flow localises on a surface of revolution that separates grains co-rotating with
the disc (r < R_s) from grains at rest; the selected surface minimises the frictional torque

    T = 2 pi mu_s int P(z) r^2 ds,     P = phi rho_s g (H - z) + p_surface,

along its generating curve in the (r, z) section. mu_s and phi rho_s g are overall factors, so here lengths
are in R_s, pressures in phi rho_s g R_s (``surface_pressure`` p = p_surface / (phi rho_s g R_s)) and
``torque`` is T / (2 pi mu_s phi rho_s g R_s^4) = int (H + p - z) r^2 ds; ``torque_ratio`` = torque / (H + p)
= T / (2 pi mu_s P_bottom R_s^3), the FEM solver's torque_normalised.

Euler-Lagrange equation. For int F ds, F = P r^2, stationarity is d(F t)/ds = grad F; with the tangent
t = (cos theta, sin theta):

    theta' = -2 sin(theta) / r - cos(theta) / P.                                            (EL)

Free ends. F = 0 on the axis (r = 0) and on a stress-free surface (P = 0). There the natural boundary
condition F t . delta x = 0 holds at any angle (and a free end could slide along such a boundary at no
cost), so it selects nothing. The end is fixed by regularity instead: theta' stays finite only if the curve
meets the axis at right angles (sin theta = 0) and the stress-free surface vertically (cos theta = 0). The
regular series starts are theta = -pi/2 + s / r_c below the surface (theta' = 2 / r_c when p > 0, where
cos theta = 0 is the ordinary natural condition) and theta = -s / (3 P(z_c)) off the axis.

Branches. open: (R_s, 0) to the surface z = H at r_c; closed (dome): (R_s, 0) to the axis at z_c. Each
stationary curve is a root of r_bottom(q) = 1, where r_bottom is the radius at which (EL), started at the
free end q (r_c or z_c), reaches z = 0 (shooting). Along (EL) r grows and z falls monotonically, so a
stationary curve lies in 0 <= z <= H, r <= R_s < R_o; a trial curve that meets the outer wall is rejected.
A root with dr_bottom/dq > 0 has a Jacobi field without zero (no focal point): a local minimum; the other
sign is a saddle (the barrier between the two branches). Independently, each root is refined as the
stationary point of the exact torque of a polygon of N, then 2N segments (Newton with the exact Hessian,
nodes sliding on fixed lines), whose second variation decides minimum or not. Values are extrapolated
as (4 X_2N - X_N) / 3. The torque converges as N^-2; the end point as N^-2 on a surcharged surface
(p > 0) and as N^-2 ln N at the singular ends (stress-free surface, axis; observed order 1.85-1.89 for
N = 50-1600): there the polygon's end condition reproduces the regular series only up to a factor (last
segment: 4/3 of u^2 / (2 r_c) below the surface, 3/2 of r^2 / (6 P) at the axis; O(N^-2) absolutely).

Disc slip (z_c -> 0): T = int_0^1 (H + p) r^2 dr = (H + p) / 3. It is never a minimum (lifting the curve
by delta z >= 0 changes T by -int r^2 delta z dr < 0 at first order). For large P_b = H + p the dome is
flat, (P_b r^2 z')' = -r^2: z = (1 - r^2) / (6 P_b), T = P_b / 3 - 1 / (90 P_b) + O(P_b^-3). The closed
branch sees p only through H + p (it does not touch the surface).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import eigvalsh_tridiagonal, solve_banded
from scipy.optimize import brentq, minimize_scalar

SHOOT_RTOL = 1e-11  # relative tolerance of the shooting integration (DOP853) for roots and folds
SEARCH_RTOL = 1e-9  # ... for the grid that brackets them
NODES = 200  # polygon nodes of the coarse level (the fine level has 2N)


@dataclass(frozen=True)
class Band:
    """A stationary shear band of one branch (lengths in R_s, torque in 2 pi mu_s phi rho_s g R_s^4).

    ``end``: r_c (open) or z_c (closed). ``end``/``torque``: extrapolated from the polygons of N and 2N
    segments; ``*_error`` = |X_2N - X_N| / 3, the estimated error of the 2N values (an upper bound on that
    of the extrapolation). ``shooting_*``: the independent shooting values. ``stability``: lowest
    eigenvalue of the second variation, delta^2 T / int F eta^2 ds (F = P r^2, eta the normal
    displacement; lumped on the 2N polygon); ``is_minimum`` = stability > 0. r, z: the 2N polygon from the
    disc edge (1, 0) to the free end. nodes = 0 flags a shot returned unrefined (no stationary polygon up
    to 16 N, within ~N^-2 of a fold): errors and stability are then nan, is_minimum from the shooting.
    """

    branch: str
    height_ratio: float
    surface_pressure: float
    r: np.ndarray
    z: np.ndarray
    end: float
    torque: float
    end_error: float
    torque_error: float
    stability: float
    is_minimum: bool
    shooting_end: float
    shooting_torque: float
    nodes: int

    @property
    def torque_ratio(self) -> float:
        """T / (2 pi mu_s P_bottom R_s^3), P_bottom = phi rho_s g H + p_surface."""
        return self.torque / (self.height_ratio + self.surface_pressure)


def disc_slip_torque(height_ratio, surface_pressure=0.0) -> float:
    """Slip along the whole disc (z_c -> 0): int_0^1 P(0) r^2 dr = (H + p) / 3."""
    return (height_ratio + surface_pressure) / 3.0


def band_torque(r, z, fill_height, surface_pressure=0.0) -> float:
    """int P r^2 ds along the polygon (r_i, z_i) with P = fill_height - z + surface_pressure, in any one
    length unit (units of phi rho_s g for P): exact, Simpson's rule being exact for the cubic P r^2 on each
    straight segment. Multiply by 2 pi mu_s phi rho_s g for the torque."""
    x = np.column_stack([r, z]).astype(float)
    return float(_polygon(x, fill_height + surface_pressure)[0])


# ---------------------------------------------------------------------------------------------- shooting


def _el_rhs(s, y, top):
    """(r, z, theta, T)' along arclength; top = H + p, so P = top - z."""
    r, z, theta, _ = y
    P = top - z
    return [math.cos(theta), math.sin(theta), -2.0 * math.sin(theta) / r - math.cos(theta) / P, P * r * r]


def _free_end_start(branch, q, H, p):
    """Regular series start (s0, y0) of (EL) at the free end q (r_c on the surface, z_c on the axis)."""
    if branch == "open":
        if p > 0:
            return 0.0, [q, H, -math.pi / 2, 0.0]
        s0 = 1e-7 * min(H, q)  # theta = -pi/2 + s / r_c, r = r_c + s^2 / (2 r_c), T = r_c^2 s^2 / 2
        return s0, [q + s0**2 / (2 * q), H - s0, -math.pi / 2 + s0 / q, q * q * s0**2 / 2]
    P = H + p - q
    s0 = 1e-7 * min(1.0, P)  # theta = -s / (3 P), z = z_c - s^2 / (6 P), T = P s^3 / 3
    return s0, [s0, q - s0**2 / (6 * P), -s0 / (3 * P), P * s0**3 / 3]


def _bottom(s, y, top):
    return y[1]


_bottom.terminal, _bottom.direction = True, -1


def _shoot(branch, q, H, p, R_o, dense=False, rtol=SHOOT_RTOL):
    """Integrate (EL) from the free end q to the bottom z = 0. Returns (r_bottom, torque, solution).

    A curve that meets the wall r = R_o at height z_w first gets r_bottom = R_o + z_w (> R_o: rejected,
    and continuous in q for the root finders)."""
    def wall(s, y, top):
        return y[0] - R_o

    def surface(s, y, top):  # a closed curve rising to the surface
        return y[1] - H

    wall.terminal = surface.terminal = True
    surface.direction = 1
    s0, y0 = _free_end_start(branch, q, H, p)
    sol = solve_ivp(_el_rhs, (s0, s0 + 20.0 * (H + R_o)), y0, method="DOP853", args=(H + p,),
                    events=(_bottom, wall, surface), rtol=rtol, atol=rtol * 1e-2,
                    dense_output=dense)
    if sol.t_events[0].size:
        r_b, _, _, T = sol.y_events[0][0]
        return r_b, T, sol
    if sol.t_events[1].size:
        return R_o + sol.y_events[1][0][1], math.nan, sol
    return 2.0 * R_o + H, math.nan, sol  # never reached the bottom


def _search_grid(branch, H, p):
    if branch == "open":
        return np.concatenate([[1e-3, 1e-2], np.linspace(0.1, 1.0, 8)])
    small = min(1e-4 * H, 1e-2 / (H + p))  # r_bottom ~ (6 (H + p) z_c)^(1/2) < 1 there
    return np.concatenate([[small, 1e-3 * H, 1e-2 * H], H * np.linspace(0.1, 1 - 1e-3, 7)])


def _bracket_extremum(branch, H, p, R_o, rtol):
    """Grid values of r_bottom - 1 over the free end q, with its minimum (open) or maximum (closed)
    refined (to 1e-6 in q, so 1e-12 in value, shots at rtol) and inserted. Returns (q, values, extremum)."""
    f = lambda q, tol=SEARCH_RTOL: _shoot(branch, q, H, p, R_o, rtol=tol)[0] - 1.0
    q = list(_search_grid(branch, H, p))
    v = [f(x) for x in q]
    sign = 1.0 if branch == "open" else -1.0
    k = int(np.argmin(sign * np.array(v)))
    lo, hi = q[max(k - 1, 0)], q[min(k + 1, len(q) - 1)]
    ext = minimize_scalar(lambda x: sign * f(x, rtol), bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-6 * hi})
    i = int(np.searchsorted(q, ext.x))
    q.insert(i, ext.x)
    v.insert(i, sign * ext.fun)
    return q, v, sign * ext.fun


def stationary_points(branch, height_ratio, surface_pressure=0.0, outer_radius=1.5):
    """Free ends q (r_c or z_c) of the stationary curves of a branch, by shooting: the roots of
    r_bottom(q) = 1, bracketed on a grid refined at its extremum (so that a pair of roots near a fold is
    caught). Returns ((q, dr_bottom/dq > 0, i.e. local minimum), ...), q ascending."""
    return _roots(branch, *_checked(height_ratio, surface_pressure, outer_radius))


@lru_cache(maxsize=512)
def _roots(branch, H, p, R_o):
    q, v, _ = _bracket_extremum(branch, H, p, R_o, SEARCH_RTOL)
    f = lambda x: _shoot(branch, x, H, p, R_o)[0] - 1.0
    return tuple((float(brentq(f, a, b, xtol=1e-13)), bool(fb > fa))
                 for a, b, fa, fb in zip(q[:-1], q[1:], v[:-1], v[1:]) if fa * fb < 0)


def _extreme_bottom_radius(branch, H, p, R_o):
    """min over r_c (open) / max over z_c (closed) of r_bottom - 1: the branch's minimum exists iff this
    is < 0 (open) / > 0 (closed); it crosses 0 at the fold (saddle-node) heights."""
    return _bracket_extremum(branch, H, p, R_o, SHOOT_RTOL)[2]


# ----------------------------------------------------------------------------------- discrete polygon


def _polygon(x, top):
    """Exact torque int (top - z) r^2 ds of the polygon x (n+1, 2) and its gradient (n+1, 2)."""
    a, b = x[:-1], x[1:]
    m = 0.5 * (a + b)
    F = lambda y: (top - y[:, 1]) * y[:, 0] ** 2
    dF = lambda y: np.column_stack([2 * (top - y[:, 1]) * y[:, 0], -y[:, 0] ** 2])
    e = b - a
    L = np.hypot(e[:, 0], e[:, 1])
    S = (F(a) + 4 * F(m) + F(b)) / 6
    gm = dF(m)
    t = e / L[:, None]
    grad = np.zeros_like(x)
    grad[:-1] += -t * S[:, None] + L[:, None] * (dF(a) + 2 * gm) / 6
    grad[1:] += t * S[:, None] + L[:, None] * (dF(b) + 2 * gm) / 6
    return np.sum(L * S), grad


def _polygon_hessian(x, top):
    """Exact Hessian of the polygon torque: 2x2 blocks per node (n+1, 2, 2) and per segment coupling its
    start a to its end b (n, 2, 2)."""
    a, b = x[:-1], x[1:]
    m = 0.5 * (a + b)
    e = b - a
    L = np.hypot(e[:, 0], e[:, 1])
    t = e / L[:, None]
    S = ((top - a[:, 1]) * a[:, 0] ** 2 + 4 * (top - m[:, 1]) * m[:, 0] ** 2 + (top - b[:, 1]) * b[:, 0] ** 2) / 6
    dF = lambda y: np.column_stack([2 * (top - y[:, 1]) * y[:, 0], -y[:, 0] ** 2])
    hF = lambda y: np.stack([np.column_stack([2 * (top - y[:, 1]), -2 * y[:, 0]]),
                             np.column_stack([-2 * y[:, 0], np.zeros(len(y))])], axis=1)
    gSa, gSb = (dF(a) + 2 * dF(m)) / 6, (dF(b) + 2 * dF(m)) / 6
    curl = (np.eye(2) - t[:, :, None] * t[:, None, :]) * (S / L)[:, None, None]  # S grad^2 L
    outer = lambda u, v: u[:, :, None] * v[:, None, :]
    Haa = -outer(t, gSa) - outer(gSa, t) + L[:, None, None] * (hF(a) + hF(m)) / 6 + curl
    Hbb = outer(t, gSb) + outer(gSb, t) + L[:, None, None] * (hF(b) + hF(m)) / 6 + curl
    Hab = -outer(t, gSb) + outer(gSa, t) + L[:, None, None] * hF(m) / 6 - curl
    node = np.zeros((len(x), 2, 2))
    node[:-1] += Haa
    node[1:] += Hbb
    return node, Hab


def _lines(branch, H, n):
    """Node i = base_i + t_i d_i (i = 0..n; node 0 = (1, 0) fixed). open: horizontal lines z_i = H i / n
    (the last is the surface); closed: rays from (0, -1) at angles pi/4 (through (1, 0)) to pi/2 (the
    axis), uniform in angle. Both carry any monotone curve once."""
    i = np.arange(n + 1) / n
    if branch == "open":
        return np.column_stack([np.zeros(n + 1), H * i]), np.tile([1.0, 0.0], (n + 1, 1)), 1.0
    beta = np.pi / 4 * (1 + i)
    d = np.column_stack([np.cos(beta), np.sin(beta)])
    d[-1] = (0.0, 1.0)
    return np.tile([0.0, -1.0], (n + 1, 1)), d, math.sqrt(2.0)


def _newton(branch, H, p, n, t):
    """Stationary point of the n-node polygon torque in the line coordinates t (nodes 1..n), from t.
    Returns (t, x, torque, lowest eigenvalue of the Hessian over the mass int F eta^2 ds, eta the normal
    displacement: with the weight F of the Jacobi operator its spectrum stays discrete at the singular
    ends, where F = 0)."""
    base, d, t0 = _lines(branch, H, n)
    top = H + p

    def nodes(t):
        x = base + np.concatenate([[t0], t])[:, None] * d
        x[0] = (1.0, 0.0)  # exactly
        return x

    def gradient(t):
        return np.sum(_polygon(nodes(t), top)[1][1:] * d[1:], axis=1)

    def hessian(t):  # tridiagonal in t: the node blocks of the exact Hessian projected on the lines
        node_block, coupling = _polygon_hessian(nodes(t), top)
        diag = np.einsum("ki,kij,kj->k", d[1:], node_block[1:], d[1:])
        off = np.einsum("ki,kij,kj->k", d[1:-1], coupling[1:], d[2:])
        return diag, off

    for _ in range(50):
        g = gradient(t)
        diag, off = hessian(t)
        ab = np.zeros((3, n))
        ab[0, 1:], ab[1], ab[2, :-1] = off, diag, off
        step = solve_banded((1, 1), ab, g)
        t = t - step
        if not np.all(np.isfinite(step)):
            break
        if np.max(np.abs(step)) < 1e-12:
            break
    else:
        raise _NoStationaryPolygon(f"{branch} band, H/R_s = {H}: Newton did not converge on {n} nodes")
    if not np.all(np.isfinite(t)):
        raise _NoStationaryPolygon(f"{branch} band, H/R_s = {H}: Newton diverged on {n} nodes")
    x = nodes(t)
    e = np.diff(x, axis=0)
    L = np.hypot(e[:, 0], e[:, 1])
    tan = e / L[:, None]
    tan_node = np.vstack([tan[:-1] + tan[1:], tan[-1:]])
    normal = np.column_stack([-tan_node[:, 1], tan_node[:, 0]]) / np.hypot(*tan_node.T)[:, None]
    F = (top - x[:, 1]) * x[:, 0] ** 2
    mid = (top - 0.5 * (x[:-1, 1] + x[1:, 1])) * (0.5 * (x[:-1, 0] + x[1:, 0])) ** 2
    half = 0.25 * L * (F[1:] + mid)  # int F ds over the half segment before node i (trapezoidal) ...
    after = 0.25 * L[1:] * (F[1:-1] + mid[1:])  # ... and after it
    mass = (half + np.concatenate([after, [0.0]])) * np.sum(normal * d[1:], axis=1) ** 2
    diag, off = hessian(t)
    w = 1 / np.sqrt(mass)
    lowest = eigvalsh_tridiagonal(diag * w * w, off * w[:-1] * w[1:], select="i", select_range=(0, 0))[0]
    return t, x, _polygon(x, top)[0], lowest


def _initial_lines(branch, H, n, sol, q):
    """Line coordinates of the shot curve (dense solution sol from the free end q) for n nodes."""
    s = np.linspace(sol.t[0], sol.t_events[0][0], 4000)
    r, z = sol.sol(s)[:2]
    base, d, _ = _lines(branch, H, n)
    if branch == "open":  # r at the levels z_i; z falls along the shot
        return np.interp(base[1:, 1], np.concatenate([z[::-1], [H]]), np.concatenate([r[::-1], [q]]))
    beta = np.arctan2(z + 1, r)  # falls from pi/2 at the axis to pi/4 at (1, 0)
    dist = np.hypot(r, z + 1)
    return np.interp(np.arctan2(d[1:, 1], d[1:, 0]), np.concatenate([beta[::-1], [np.pi / 2]]),
                     np.concatenate([dist[::-1], [q + 1]]))


class _NoStationaryPolygon(RuntimeError):
    """Newton found no stationary polygon near the shot (close to a fold, the polygon's fold being shifted
    by O(N^-2), the pair of stationary points may be gone at this N)."""


def _band(branch, H, p, R_o, n, saddle):
    roots = [q for q, is_min in stationary_points(branch, H, p, R_o) if is_min != saddle]
    if not roots:
        return None
    q = roots[-1] if branch == "open" else roots[0]  # the one nearest the regular end r_c = 1 / z_c = 0
    _, T_shoot, sol = _shoot(branch, q, H, p, R_o, dense=True)
    m = n
    while True:
        try:
            levels = [_newton(branch, H, p, k, _initial_lines(branch, H, k, sol, q)) for k in (m, 2 * m)]
            break
        except _NoStationaryPolygon:
            m *= 2
            if m > 16 * n:  # give the shot, flagged by nodes = 0 and nan errors and stability
                r, z = sol.sol(np.linspace(sol.t_events[0][0], sol.t[0], 4 * n + 1))[:2]
                return Band(branch, H, p, r, z, q, T_shoot, math.nan, math.nan, math.nan, not saddle,
                            q, T_shoot, 0)
    (_, x1, T1, _), (_, x2, T2, lowest) = levels
    j = 0 if branch == "open" else 1
    e1, e2 = x1[-1, j], x2[-1, j]
    return Band(branch=branch, height_ratio=H, surface_pressure=p, r=x2[:, 0].copy(), z=x2[:, 1].copy(),
                end=float(4 * e2 - e1) / 3, torque=float(4 * T2 - T1) / 3, end_error=float(abs(e2 - e1)) / 3,
                torque_error=float(abs(T2 - T1)) / 3, stability=float(lowest), is_minimum=bool(lowest > 0),
                shooting_end=float(q), shooting_torque=float(T_shoot), nodes=2 * m)


def _checked(height_ratio, surface_pressure, outer_radius):
    H, p, R_o = float(height_ratio), float(surface_pressure), float(outer_radius)
    if not (math.isfinite(H) and H > 0):
        raise ValueError(f"height_ratio = {height_ratio}: must be positive and finite")
    if not (math.isfinite(p) and p >= 0):
        raise ValueError(f"surface_pressure = {surface_pressure}: must be non-negative and finite")
    if not (math.isfinite(R_o) and R_o > 1):
        raise ValueError(f"outer_radius = {outer_radius}: must exceed the split radius 1")
    return H, p, R_o


# ------------------------------------------------------------------------------------------------- API


def open_band(height_ratio, surface_pressure=0.0, outer_radius=1.5, nodes=NODES, saddle=False):
    """The open band: from (1, 0) to the surface z = H, met vertically at r_c. Returns its local minimum
    (``saddle=True``: the stationary saddle instead), or None where the branch has none at this height."""
    return _band("open", *_checked(height_ratio, surface_pressure, outer_radius), nodes, saddle)


def closed_band(height_ratio, surface_pressure=0.0, outer_radius=1.5, nodes=NODES, saddle=False):
    """The closed band (dome): from (1, 0) to the axis, met at right angles at z_c. Returns its local
    minimum (``saddle=True``: the saddle instead), or None where the branch has none at this height."""
    return _band("closed", *_checked(height_ratio, surface_pressure, outer_radius), nodes, saddle)


def selected(height_ratio, surface_pressure=0.0, outer_radius=1.5, nodes=NODES) -> Band:
    """The state of the rate-independent model: of the existing local minima, the lower torque."""
    bands = [b for b in (open_band(height_ratio, surface_pressure, outer_radius, nodes),
                         closed_band(height_ratio, surface_pressure, outer_radius, nodes)) if b is not None]
    return min(bands, key=lambda b: b.torque)


def coexistence(surface_pressure=0.0, outer_radius=1.5, bracket=(0.2, 1.5), xtol=1e-10):
    """(H_low, H_high): the closed minimum exists for H > H_low, the open one for H < H_high (the fold
    heights, where r_bottom's extremum over the free end crosses 1); both coexist on (H_low, H_high) when
    H_low < H_high; ``bracket`` must hold both. Shooting: the ODE tolerance 1e-11 -> 1e-12 moves them by
    < 1e-11; the tests check the change of existence at +-1e-6."""
    _, p, R_o = _checked(1.0, surface_pressure, outer_radius)
    fold = lambda branch: brentq(lambda H: _extreme_bottom_radius(branch, H, p, R_o), *bracket,
                                 xtol=xtol)
    return fold("closed"), fold("open")


def _shooting_minimum(branch, H, p, R_o):
    roots = [q for q, is_min in stationary_points(branch, H, p, R_o) if is_min]
    q = roots[-1] if branch == "open" else roots[0]
    return _shoot(branch, q, H, p, R_o)[1]


def switch_height(surface_pressure=0.0, outer_radius=1.5, xtol=1e-10, coexistence_range=None):
    """H/R_s where the open and the closed minima have equal torque (root of T_open - T_closed on the
    coexistence range, shooting torques; ``coexistence_range``: a result of coexistence() to reuse);
    moved by < 1e-12 by the ODE tolerance 1e-11 -> 1e-12, tested at +-1e-6. ValueError if no range."""
    _, p, R_o = _checked(1.0, surface_pressure, outer_radius)
    low, high = coexistence_range or coexistence(p, R_o)
    if not low < high:
        raise ValueError(f"no coexistence range (H_low = {low:.6f} >= H_high = {high:.6f})")
    gap = lambda H: _shooting_minimum("open", H, p, R_o) - _shooting_minimum("closed", H, p, R_o)
    eps = 1e-7 * high
    return brentq(gap, low + eps, high - eps, xtol=xtol)


def scan(heights, surface_pressure=0.0, outer_radius=1.5, nodes=NODES) -> list[dict]:
    """One row per H/R_s: both branches' end and torque (None where absent), the selected branch and the
    precession-like indicator (0: open selected, the surface centre turns; 1: closed, it rests)."""
    rows = []
    for H in heights:
        o = open_band(H, surface_pressure, outer_radius, nodes)
        c = closed_band(H, surface_pressure, outer_radius, nodes)
        pick = min((b for b in (o, c) if b is not None), key=lambda b: b.torque)
        rows.append({
            "height_ratio": float(H),
            "open_surface_radius": o and o.end, "open_torque": o and o.torque,
            "open_torque_ratio": o and o.torque_ratio,
            "closed_axis_height": c and c.end, "closed_torque": c and c.torque,
            "closed_torque_ratio": c and c.torque_ratio,
            "selected": pick.branch, "precession": 0.0 if pick.branch == "open" else 1.0,
        })
    return rows
