"""The figures of Jop, PRE 77, 032301 (2008), redrawn from our sweeps (matplotlib, PNG and PDF).

Lengths in R_s, rates in Omega' = Omega / sqrt(g/d), as in the paper. Each function takes plain rows
(dicts) so that it can be redrawn from the committed JSON without solving anything.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fem_couette.analysis.qoi import CLOSED_ABOVE, OPEN_BELOW
from fem_couette.model.laws import fenistein_centre


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, stem: Path) -> list[Path]:
    """The figure as STEM.png (150 dpi) and STEM.pdf; returns both paths."""
    paths = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    fig.savefig(paths[0], dpi=150)
    fig.savefig(paths[1])
    _plt().close(fig)
    return paths


def omega_maps(maps: list[dict], stem: Path) -> list[Path]:
    """Fig. 2a-c: Omega' in the radial section; each map {r, z, field (rad/s), contours, label, rate_unit}."""
    plt = _plt()
    fig, axes = plt.subplots(len(maps), 1, figsize=(6.4, 2.3 * len(maps)), squeeze=False)
    for ax, m in zip(axes[:, 0], maps):
        image = ax.pcolormesh(m["r"], m["z"], np.asarray(m["field"]) / m["rate_unit"], shading="auto",
                              cmap="viridis")
        for line in m["contours"]:
            ax.plot(line["r/R_s"], line["z/R_s"], "w-", lw=1.2)
        ax.set_aspect("equal")
        ax.set_ylabel("z / R_s")
        ax.set_title(m["label"], fontsize=9)
        fig.colorbar(image, ax=ax, label="Omega' = Omega / sqrt(g/d)", shrink=0.9)
    axes[-1, 0].set_xlabel("r / R_s")
    fig.tight_layout()
    return save(fig, stem)


def band_positions(bands: list[dict], stem: Path, fenistein=None, coulomb=None) -> list[Path]:
    """Fig. 2d: band contours z_c(r_c) per H/R_s (open solid, intermediate dashed, closed dotted), the
    surface law (R_s - R_c)/R_s = (H/R_s)^(5/2) (Fenistein et al. 2004) and the Coulomb bands (grey)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 4.6))
    style = {"open": "-", "intermediate": "--", "closed": ":"}
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(bands)))
    for band, colour in zip(bands, colours):
        for k, line in enumerate(band["contours"]):
            ax.plot(line["r/R_s"], line["z/R_s"], style[band["regime"]], color=colour,
                    label=f"H/R_s = {band['height_ratio']:.3f} ({band['regime']})" if k == 0 else None)
    if coulomb:
        for k, c in enumerate(coulomb):
            ax.plot(c["r"], c["z"], "-", color="0.6", lw=0.8, label="Coulomb limit (Unger et al. 2004)" if k == 0 else None)
    if fenistein is not None:
        h = np.linspace(0.0, 0.72, 100)
        ax.plot(fenistein_centre(h), h, "k-.", lw=1.5, label="(R_s - R_c)/R_s = (H/R_s)^(5/2)")
    ax.set_xlim(0, 1.2)
    ax.set_ylim(0, 0.9)
    ax.set_aspect("equal")
    ax.set_xlabel("r_c / R_s")
    ax.set_ylabel("z_c / R_s")
    ax.legend(fontsize=6, loc="upper right", ncol=2)
    fig.tight_layout()
    return save(fig, stem)


def precession(curves: list[dict], stem: Path, coulomb: dict | None = None) -> list[Path]:
    """Fig. 3: omega_p against H/R_s; curves {label, H/R_s list, omega_p list, style}; the Coulomb switch
    (a step from open to closed) with its coexistence range shaded."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for c in curves:
        ax.plot(c["height_ratio"], c["precession"], c.get("style", "o-"), ms=3, label=c["label"])
    if coulomb:
        lo, hi = coulomb["coexistence"]
        ax.axvspan(lo, hi, color="0.85", label="Coulomb: both branches stable")
        h = coulomb["switch_height"]
        ax.plot([0.39, h, h, 0.84], [0, 0, 1, 1], "k:", label=f"Coulomb switch H/R_s = {h:.3f}")
    ax.axhspan(OPEN_BELOW, CLOSED_ABOVE, color="tab:orange", alpha=0.06)
    ax.set_xlabel("H / R_s")
    ax.set_ylabel("omega_p = 1 - Omega(0, H) / Omega_0")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, stem)


def widths(panels: list[dict], stem: Path) -> list[Path]:
    """Fig. 4a-b: surface (radial) and axis (vertical) band widths W/R_s against H/R_s per rate; the
    transition zone 0.03 < omega_p < 0.97 of each rate shaded."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, which in zip(axes, ("surface_width", "axis_width")):
        for p in panels:
            h = np.asarray(p["height_ratio"], dtype=float)
            w = np.array([np.nan if v is None else v for v in p[which]], dtype=float)
            ax.plot(h, w, "o-", ms=3, color=p["colour"], label=p["label"])
            if p.get("zone"):
                ax.axvspan(*p["zone"], color=p["colour"], alpha=0.12)
        ax.set_xlabel("H / R_s")
        ax.set_ylabel("W / R_s")
        ax.set_title("(a) open band at the surface (radial)" if which == "surface_width"
                     else "(b) closed band on the axis (vertical)", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, stem)


def widths_against_rate(series: list[dict], stem: Path) -> list[Path]:
    """Fig. 5: W/R_s against Omega_0' (log-log) with the fitted power law and its exponent."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    for s in series:
        x, y = np.asarray(s["rate"]), np.asarray(s["width"])
        ax.loglog(x, y, "o", color=s["colour"], label=s["label"])
        fit = s.get("fit")
        if fit:
            xx = np.geomspace(x.min(), x.max(), 50)
            ax.loglog(xx, fit["prefactor"] * xx ** fit["exponent"], "-", color=s["colour"],
                      label=f"W ~ Omega'^({fit['exponent']:.3f} +- {fit['uncertainty']:.3f})")
        for label, part in (s.get("partial_fits") or {}).items():  # the same law over a part of the rates
            xx = np.geomspace(part["rate_range"][0], part["rate_range"][1], 20)
            ax.loglog(xx, part["prefactor"] * xx ** part["exponent"], "--", color=s["colour"], lw=1,
                      label=f"{label}: Omega'^({part['exponent']:.3f} +- {part['uncertainty']:.3f})")
    ax.set_xlabel("Omega_0' = Omega_0 / sqrt(g/d)")
    ax.set_ylabel("W / R_s")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, stem)


def coulomb_limit(series: dict, stem: Path) -> list[Path]:
    """The FEM band centre and torque approaching the rate-independent limit as Omega_0 -> 0."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    x = np.asarray(series["rate"])
    for ax, key, limit, label in ((axes[0], "centre", series["coulomb_centre"], "surface band centre r_c / R_s"),
                                  (axes[1], "torque", series["coulomb_torque"], "T / (2 pi mu_s P_bottom R_s^3)")):
        ax.semilogx(x, series[key], "o-", ms=3, label=f"FEM, H/R_s = {series['height_ratio']:.2f}")
        ax.axhline(limit, color="k", ls=":", label="Coulomb limit")
        ax.set_xlabel("Omega_0' = Omega_0 / sqrt(g/d)")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, stem)
