"""OUT/REPORT.md: one row per claim of the paper (its value, ours with the error bar, the mesh used, a
verdict), all from the computed numbers."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fem_couette.studies.reproduce.plan import HYSTERESIS_FROM, PAPER, Plan


def _f(x, fmt=".4f"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


@dataclass
class Context:
    """What every claim's row reads: the results, the plan, and the transition at 0.16 rad/s on the finest mesh."""

    res: dict
    plan: Plan
    quick: bool

    def __post_init__(self):
        finest = max(self.plan.levels)
        self.fine = f"L{finest}"
        self.resolution = ("graded P2 mesh refined once (h/2; error bar = difference from the default mesh)"
                           if finest else "coarse P1 mesh (--quick: no error bars)")
        self.default = "coarse P1 mesh" if self.quick else "default graded P2 mesh, eps = 1e-4 Omega_0"
        self.t16 = self.res["transition"]["0.16"]
        self.e16 = self.t16.get("error", {})
        self.c16 = self.t16[self.fine]


Row = tuple[str, str, str, str, str]  # claim, paper, ours, mesh / regularisation, verdict


def transition_height(x: Context) -> list[Row]:
    """The height of the open -> closed transition (omega_p = 0.5) at 0.16 rad/s."""
    c16, e16 = x.c16, x.e16
    return [("Transition height (omega_p = 0.5), 0.16 rad/s", f"~{PAPER['transition_height']:.2f}",
             f"{_f(c16['centre'])} +- {_f(e16.get('centre'))}", x.resolution,
             _height_verdict(c16["centre"], e16.get("centre")))]


def transition_width(x: Context) -> list[Row]:
    """Its width (0.03 < omega_p < 0.97), also on the paper's grid."""
    c16, e16 = x.c16, x.e16
    rows = [("Transition width (0.03 < omega_p < 0.97), 0.16 rad/s",
             "narrow; 126.5 d (0.703) intermediate, 130 d (0.722) closed",
             f"{_f(c16['start'])} to {_f(c16['end'])}: {_f(c16['width'])} +- {_f(e16.get('width'))}", x.resolution,
             _width_verdict(x.res, c16))]
    if "0.16 paper grid" in x.res["transition"]:
        pg = x.res["transition"]["0.16 paper grid"]
        rows.append(("... on the paper's grid (uniform P1 72 x 72)", "-",
                     f"{_f(pg['start'])} to {_f(pg['end'])}: width {_f(pg['width'])}, centre {_f(pg['centre'])}",
                     "uniform P1 72 x 72",
                     "the coarse grid shifts and widens the transition" if pg["width"] and c16["width"]
                     and pg["width"] > c16["width"] else "see Fig. 3"))
    return rows


def continuity(x: Context) -> list[Row]:
    """Whether omega_p jumps: the steepest interval, sampled 8x finer."""
    rows = []
    for c in x.res["continuity"].values():
        a, b = c["interval"]
        used = (f"{x.default}, H steps {_step(x.plan)}" if c["level"] == 0 else
                f"graded P2 mesh refined once (h/2), H steps {_step(x.plan, c['rate'])}")
        rows.append((f"Continuity, {c['rate']:g} rad/s: largest omega_p step, and in that interval sampled 8x finer",
                     "continuous", f"{c['step']:.3f} over H/R_s {a:.4f}-{b:.4f}; {c['step_8x_finer']:.3f} 8x finer "
                     f"(ratio {_f(c['ratio'], '.3f')})", used,
                     "continuous: the step shrinks with the sampling" if c["ratio"] is not None and c["ratio"] < 0.5
                     else "a jump: the step does not shrink with the sampling"))
    return rows


def monotone(x: Context) -> list[Row]:
    """Whether omega_p rises with H."""
    return [("omega_p monotone in H (largest decrease)", "rising", f"{_f(x.c16['largest_decrease'], '.2g')}",
             x.resolution, "monotone" if x.c16["largest_decrease"] <= 1e-3 else "not monotone")]


def no_hysteresis(x: Context) -> list[Row]:
    """Increasing and decreasing sweeps give the same omega_p."""
    h = x.res["hysteresis"]
    refined_runs = {k: v for k, v in h.items() if " L" in k}
    return [("No hysteresis (max |omega_p up - down|)", "none",
             f"{_f(h['0.16'], '.2g')} (0.16), {_f(h['3.2'], '.2g')} (3.2)"
             + "".join(f"; h/2: {_f(v, '.2g')} ({k.split()[0]})" for k, v in refined_runs.items()),
             f"{x.default}{' and h/2' if refined_runs else ''}, warm-started sweeps both ways (from H/R_s = "
             f"{HYSTERESIS_FROM:g} down)", "none" if max(h.values()) < 1e-3 else "hysteresis")]


def broader_transition(x: Context) -> list[Row]:
    """The transition is broader at 3.2 rad/s."""
    t32 = x.res["transition"]["3.2"]
    c32, e32, c16 = t32[x.fine], t32.get("error", {}), x.c16
    return [("Broader transition at 3.2 rad/s", "broader",
             f"{_f(c32['start'])} to {_f(c32['end'])}: width {_f(c32['width'])} +- {_f(e32.get('width'))} "
             f"(0.16 rad/s: {_f(c16['width'])}); centre {_f(c32['centre'])} +- {_f(e32.get('centre'))}", x.resolution,
             "broader" if c32["width"] and c16["width"] and c32["width"] > c16["width"] else
             "not broader" if c32["width"] and c16["width"] else "transition not complete in the swept range")]


def fenistein(x: Context) -> list[Row]:
    """The open band's surface position against (R_s - R_c)/R_s = (H/R_s)^(5/2)."""
    fen = x.res["fenistein"]
    if not fen:
        return []
    dev = max(abs(f["ours"] - f["law"]) for f in fen)
    return [("Open band surface position (R_s - R_c)/R_s vs (H/R_s)^(5/2) (Fenistein 2004)", "follows the law",
             "; ".join(f"{f['height_ratio']:.2f}: {f['ours']:.3f} +- {_f(f['error'], '.3f')} vs {f['law']:.3f}"
                       for f in fen), x.resolution,
             f"below the law by {min(f['law'] - f['ours'] for f in fen):.3f}-{dev:.3f} R_s; mesh error <= "
             f"{_f(max((f['error'] for f in fen if f['error'] is not None), default=None), '.3f')}")]


def width_growth(x: Context) -> list[Row]:
    """The open surface width grows with H."""
    wt = x.res["width_trend"]
    return [("Open surface width grows with H", "grows",
             f"{_f(wt['first']['value'])} +- {_f(wt['first']['error'])} (H/R_s = {wt['heights'][0]:g}) -> "
             f"{_f(wt['last']['value'])} +- {_f(wt['last']['error'])} ({wt['heights'][1]:g})", x.resolution,
             "grows" + (" at every level" if len(wt["monotone"]) > 1 else "") if all(wt["monotone"].values())
             else "not monotone: " + ", ".join(k for k, v in wt["monotone"].items() if not v))]


def broadening(x: Context) -> list[Row]:
    """The bands are broader at the faster rate."""
    b = x.res["broadening"]
    return [(f"Bands broader at {b['rate']:g} rad/s: surface width ratio W({b['rate']:g}) / W(0.16), open heights",
             "broader", f"mean {_f(b['mean']['value'], '.3f')} +- {_f(b['mean']['error'], '.3f')} over H/R_s "
             + ", ".join(f"{h}: {v:.2f}" for h, v in b["per_height"].items()), x.resolution,
             "broader" if b["mean"]["value"] and b["mean"]["value"] > 1 + (b["mean"]["error"] or 0.0)
             else "not broader")]


def _alpha(e: dict) -> str:
    return (f"{e['exponent']:.3f} +- {_f(e['uncertainty'], '.3f')} (fit {_f(e['fit_error'], '.3f')}, mesh "
            f"{_f(e['mesh_error'], '.3f')})")


def width_exponents(x: Context) -> list[Row]:
    """The width exponent alpha (W ~ Omega_0^alpha), over ranges and depths."""
    res = x.res
    rows = [(f"Width exponent alpha (W ~ Omega_0^alpha), H/R_s = {ratio}", f"{PAPER['exponent']}",
             _alpha(res["exponent"][ratio]), x.resolution, _exponent_verdict(res["exponent"][ratio]))
            for ratio in ("0.5", "0.84")]
    for label, e in res["exponent_ranges"].items():
        rows.append((f"... fitted over Omega_0 {label} only (H/R_s = 0.5)", f"{PAPER['exponent']} (range not given)",
                     _alpha(e), x.resolution,
                     f"{_exponent_verdict(e)}; {e['exponent'] - res['exponent']['0.5']['exponent']:+.3f} from the "
                     "whole range"
                     + ("; local slopes " + ", ".join(f"{y['exponent']:.2f}" for y in res["local_exponents"])
                        + _trend(res["local_exponents"]) if label.startswith(">") else "")))
    for f, e in res["exponent_depth"].items():
        rows.append((f"... measured below the surface, on z = {f} H (H/R_s = 0.5)",
                     f"{PAPER['exponent']} (at the surface)", _alpha(e), x.resolution,
                     f"{e['exponent'] - res['exponent']['0.5']['exponent']:+.3f} from the surface value"))
    return rows


def rs_scaling(x: Context) -> list[Row]:
    """The R_s scaling of the widths, with and without the centripetal term."""
    res = x.res
    a = res["exponent"]["0.5"]["exponent"]
    width_error = res["rate_0.5_width_error"]
    rows = []
    for label, sc in res["scaling"].items():
        rows.append((f"R_s scaling (lengths / R_s, Omega_0 / R_s^(1/2)), {label}", "invariant without centripetal term",
                     f"max field difference {sc['max |Omega/Omega_0 difference|']:.2g} Omega_0; width "
                     f"{sc['surface width R_s=180d, 360d'][0]:.4f} vs {sc['surface width R_s=180d, 360d'][1]:.4f}"
                     + (f" (mesh error of the width {_f(width_error.get(sc['rate']), '.1e')})"
                        if "on" in label and width_error.get(sc.get("rate")) is not None else ""),
                     f"R_s = 180 d and 360 d, geometrically similar meshes ({x.default})",
                     "invariant" if sc["max |Omega/Omega_0 difference|"] < 1e-3 else "broken by the centripetal term"
                     if "on" in label else "NOT invariant"))
    rows.append(("W / R_s^beta, beta = 1 - alpha/2", "beta = 1 - alpha/2",
                 f"beta = {1 - a / 2:.3f} +- {_f(res['exponent']['0.5']['uncertainty'] / 2, '.3f')} from our alpha",
                 "-", "follows from the invariance above"))
    return rows


def regularisation(x: Context) -> list[Row]:
    """The regularisation's error of the numbers above."""
    causes, ec0 = x.res.get("causes", {}), x.res["exponent_causes"].get("eps_1e-5")
    base_wp = causes.get("as in the sweeps (eps 1e-4 Omega_0, R_o 1.5 R_s, phi 0.6)")
    fine_wp = causes.get("regularisation eps = 1e-5 Omega_0")
    if base_wp is None or fine_wp is None or not ec0:
        return []
    return [("Regularisation error of the numbers above (eps = 1e-4 -> 1e-5 Omega_0)", "-",
             f"omega_p at the transition centre {fine_wp - base_wp:+.1e}; alpha (H/R_s = 0.5) "
             f"{ec0['exponent'] - ec0['default_mesh_exponent']:+.1e}", x.default,
             _regularisation_verdict(fine_wp - base_wp, causes.get("mesh h/2"), base_wp))]


def coulomb_limit(x: Context) -> list[Row]:
    """The rate-independent (Coulomb) limit and how the FEM approaches it."""
    co = x.res["coulomb"]
    rows = [("Coulomb limit (Unger 2004): open/closed switch, coexistence", "-",
             f"switch {co['switch_height']:.4f}; both stable {co['coexistence'][0]:.4f}-{co['coexistence'][1]:.4f}",
             "shooting (ODE tolerance 1e-11 -> 1e-12 moves them < 1e-11)",
             f"FEM centre at 0.16 rad/s: {_f(x.c16['centre'])} +- {_f(x.e16.get('centre'))}")]
    c5 = co["open_0.5"]
    slow = x.res["slowest_open"]
    if slow:
        rows.append(("Rate-independent limit at H/R_s = 0.5 (FEM as Omega_0 -> 0 against the Coulomb band)", "-",
                     "; ".join(f"Omega_0 = {r['rate']:g} rad/s: centre {r['surface_centre']:.4f} +- "
                               f"{_f(r['surface_centre_error'], '.1e')}, torque {r['torque_ratio']:.4f} +- "
                               f"{_f(r['torque_ratio_error'], '.1e')}" for r in slow)
                     + f"; Coulomb (polygons N, 2N): centre {c5['surface_centre']:.4f} +- "
                       f"{c5['surface_centre_error']:.0e}, torque {c5['torque_ratio']:.4f} +- "
                       f"{c5['torque_ratio_error']:.0e}",
                     x.resolution, f"approaches it: centre within "
                     f"{abs(slow[0]['surface_centre'] - c5['surface_centre']):.1e} R_s, torque within "
                     f"{abs(slow[0]['torque_ratio'] / c5['torque_ratio'] - 1):.1%} (mesh errors above)"))
    return rows


CLAIMS = (transition_height, transition_width, continuity, monotone, no_hysteresis, broader_transition, fenistein,
          width_growth, broadening, width_exponents, rs_scaling, regularisation, coulomb_limit)


def report(res: dict, plan: Plan, quick: bool) -> str:
    """REPORT.md: the table of CLAIMS (one function per claim of the paper, each returning its rows), and the
    tables of the causes tested."""
    x = Context(res, plan, quick)
    rows = [f"| {' | '.join(row)} |" for claim in CLAIMS for row in claim(x)]
    ec = res["exponent_causes"]
    exponent_rows = "\n".join(
        f"| {label} | {c['exponent']:.3f} +- {_f(c['fit_error'], '.3f')} | {c['exponent'] - c['default_mesh_exponent']:+.3f} |"
        for label, c in ec.items())
    causes = "\n".join(f"| {k} | {_f(v, '.4f')} |" for k, v in res["causes"].items())
    default = x.default
    return f"""# Reproduction of Jop, PRE 77, 032301 (2008){' (--quick: coarse mesh, qualitative only)' if quick else ''}

Written by `fem-couette reproduce{' --quick' if quick else ''}`; every number below is computed by it
(`reproduction.json` holds them all, the figures are in `figures/`). This invocation took {res['wall_s']:.0f} s,
reusing what OUT/sweeps already held; its {res['cases']} sweep cases took {res['case_seconds']:.0f} s of solves
when they were computed (run in {res['processes']} processes).

| claim | paper | ours | mesh / regularisation | verdict |
|---|---|---|---|---|
{chr(10).join(rows)}

## Causes tested at our transition centre (H/R_s = {_f(res.get('causes_height'))}, 0.16 rad/s): omega_p

| change | omega_p |
|---|---|
{causes}

## Causes tested for the width exponent at H/R_s = 0.5 ({default}; the same rates, one change each)

Without any change this mesh gives alpha = {_f(next(iter(ec.values()))['default_mesh_exponent'] if ec else None, '.3f')}.

| change | alpha | shift |
|---|---|---|
{exponent_rows}

Figures: {', '.join(res['figures'])}.
"""


def _height_verdict(centre, error) -> str:
    """The paper gives one digit (~0.7, i.e. 0.65-0.75); say where ours falls and by how much it differs."""
    if centre is None:
        return "no transition found"
    d = centre - PAPER["transition_height"]
    inside = abs(d) + (error or 0.0) < 0.05
    return (f"{'within' if inside else 'not within'} the paper's one-digit value (0.65-0.75); "
            f"difference {d:+.4f}")


def _width_verdict(res, c16) -> str:
    maps = {m["label"].split(":")[0]: m for m in res["maps"]}
    regimes = ", ".join(f"{m['height_ratio']:.3f}: {m['regime']} ({m['precession']:.3f})" for m in maps.values())
    return f"ours at the paper's heights: {regimes}"


def _exponent_verdict(e: dict) -> str:
    """Agreement with the paper's exponent within two standard uncertainties."""
    shift = e["exponent"] - PAPER["exponent"]
    u = e["uncertainty"]
    if not math.isfinite(u):
        return f"differs by {shift:+.3f} (no uncertainty)"
    return (f"agrees ({abs(shift) / u:.1f} sigma)" if abs(shift) <= 2 * u else
            f"differs by {shift:+.3f} ({abs(shift) / u:.1f} sigma)")


def _trend(local: list[dict]) -> str:
    slopes = [x["exponent"] for x in local]
    return (" (rising with Omega_0)" if all(b > a for a, b in zip(slopes, slopes[1:])) else
            " (falling with Omega_0)" if all(b < a for a, b in zip(slopes, slopes[1:])) else "")


def _regularisation_verdict(shift: float, refined_value, value) -> str:
    if refined_value is None:
        return "-"
    mesh = abs(refined_value - value)
    return (f"{'negligible' if abs(shift) < 0.1 * mesh else 'not negligible'} against the mesh error of omega_p "
            f"there ({mesh:.1e})")


def _step(plan: Plan, rate: float | None = None) -> str:
    h = np.diff(sorted(plan.heights if rate is None else plan.refined_heights[rate]))
    return f"{h.min():.3f}-{h.max():.3f}"
