"""The paper's figures, redrawn from the sweeps and the single solves (output.figures)."""

from __future__ import annotations

import math
from pathlib import Path

from fem_couette.model.scene import Scene
from fem_couette.output import figures
from fem_couette.studies.reproduce.analyse import case_qoi
from fem_couette.studies.reproduce.plan import Plan


def draw(data: dict, res: dict, plan: Plan, base: Scene, out: Path, folder: Path) -> list[Path]:
    """All figures into ``folder`` (band contours read from OUT's stored fig2d cases)."""
    s = data["sweeps"]
    paths = figures.omega_maps(res["maps"], folder / "fig2abc_omega_maps")
    finest = max(plan.levels)
    bands = []
    for row in s[f"fig2d_L{finest}"]:
        if row["converged"]:
            qoi = case_qoi(out, f"fig2d_L{finest}", row)
            bands.append({"height_ratio": row["height_ratio"], "regime": row["regime"],
                          "contours": [c for c in qoi["band_contours"].values() if c["r/R_s"]]})
    paths += figures.band_positions(bands, folder / "fig2d_band_positions", fenistein=True,
                                    coulomb=res["coulomb"]["bands"])
    curves = []
    for rate in plan.rates:
        names = [(f"H_up_{rate:g}_L0", "o-", "increasing H"), (f"H_down_{rate:g}_L0", "x--", "decreasing H")]
        if finest:
            names.append((f"H_up_{rate:g}_L{finest}", "s-", "mesh h/2"))
        for name, style, label in names:
            rows = sorted((r for r in s[name] if r["converged"]), key=lambda r: r["height_ratio"])
            curves.append({"label": f"Omega_0 = {rate:g} rad/s, {label}", "style": style,
                           "height_ratio": [r["height_ratio"] for r in rows],
                           "precession": [r["precession"] for r in rows]})
    if "H_up_0.16_paper_grid" in s:
        rows = sorted((r for r in s["H_up_0.16_paper_grid"] if r["converged"]), key=lambda r: r["height_ratio"])
        curves.append({"label": "0.16 rad/s, paper's grid (uniform P1 72 x 72)", "style": "^:",
                       "height_ratio": [r["height_ratio"] for r in rows], "precession": [r["precession"] for r in rows]})
    paths += figures.precession(curves, folder / "fig3_precession", coulomb=res["coulomb"])
    panels = []
    for rate, colour in zip(plan.rates, ("tab:blue", "tab:red")):
        rows = sorted((r for r in s[f"H_up_{rate:g}_L0"] if r["converged"]), key=lambda r: r["height_ratio"])
        t = res["transition"][f"{rate:g}"]["L0"]
        panels.append({"label": f"Omega_0 = {rate:g} rad/s", "colour": colour,
                       "height_ratio": [r["height_ratio"] for r in rows],
                       "surface_width": [r["surface_width"] for r in rows],
                       "axis_width": [r["axis_width"] for r in rows],
                       "zone": (t["start"], t["end"]) if t["start"] is not None and t["end"] is not None else None})
    paths += figures.widths(panels, folder / "fig4_widths")
    rate_unit = math.sqrt(base.drive.gravity / base.material.grain_diameter)
    series = []
    for ratio, colour in ((0.5, "tab:blue"), (0.84, "tab:red")):
        e = res["exponent"][f"{ratio:g}"]
        rows = [r for r in s[f"rate_{ratio:g}_L{finest}"] if r["converged"] and r[e["quantity"]]
                and r["values"]["drive.disc_angular_velocity"] in plan.width_rates]
        series.append({"label": f"H/R_s = {ratio:g} ({e['quantity'].replace('_', ' ')})", "colour": colour,
                       "rate": [r["values"]["drive.disc_angular_velocity"] / rate_unit for r in rows],
                       "width": [r[e["quantity"]] for r in rows], "fit": e,
                       "partial_fits": {f"Omega_0 {k}": v for k, v in res["exponent_ranges"].items()}
                       if ratio == 0.5 else {}})
    paths += figures.widths_against_rate(series, folder / "fig5_widths_rate")
    rows = sorted((r for r in s[f"rate_0.5_L{finest}"] if r["converged"] and r["surface_centre"]),
                  key=lambda r: r["values"]["drive.disc_angular_velocity"])
    c = res["coulomb"]["open_0.5"]
    paths += figures.coulomb_limit({
        "height_ratio": 0.5, "rate": [r["values"]["drive.disc_angular_velocity"] / rate_unit for r in rows],
        "centre": [r["surface_centre"] for r in rows], "torque": [r["torque_normalised"] for r in rows],
        "coulomb_centre": c["surface_centre"], "coulomb_torque": c["torque_ratio"]}, folder / "coulomb_limit")
    return paths
