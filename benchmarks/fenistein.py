"""The Fenistein & van Hecke cell with the local mu(I) law against the experiments' laws for the surface band.

    python benchmarks/fenistein.py [--quick]   # -> benchmarks/fenistein.{json,md,png}
    python benchmarks/fenistein.py --plot      # the figure again from the JSON

Cell: demos/scenes/fenistein2004.toml (R_i = 65 mm, R_s = 85 mm, R_o = 105 mm; disc and inner cylinder at rest,
ring and outer cylinder at 0.16 rad/s; glass beads d = 0.3 mm), fill heights H = 10 ... 50 mm.
Laws (Fenistein & van Hecke, Nature 425, 256, 2003; Fenistein, van de Meent & van Hecke, PRL 92, 094301,
2004; ../shared/REFERENCES.md): the surface band centre (R_s - R_c)/R_s = (H/R_s)^(5/2), and the width growing
roughly as H^(2/3) (W from the same erf fit, Omega/Omega_ring = 1/2 + 1/2 erf((r - R_c)/W)).

Error bars: each height is solved on three graded meshes halving h (the scene's sizes x 1, x 1/2, x 1/4);
the value reported is the finest, its error bar the larger of convergence.richardson's error_finest
(|extrapolated - finest| where the sequence is asymptotic, else the largest change between levels) and
what order 2 would leave after each change (a third of the last, a twelfth of the one before): three
levels can look asymptotic by chance, with an order so high that the extrapolation claims digits the meshes
do not have. The width exponent is fitted
(analysis.fits.power_law, weighted by those bars) on the heights whose band lies clear of the inner cylinder
(R_c - R_i > 3 W); its error bar is the fit's standard error, or the change of the exponent between the two
finest levels where that is larger. Rate: at H = 30 mm the drive is also run 10x slower and 10x faster,
normalised profiles compared (the experiments found them rate-independent).
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

import fem_couette
from fem_couette.analysis.fits import power_law
from fem_couette.model.scene import replace
from fem_couette.output.files import write_json
from fem_couette.studies.convergence import refined, richardson

HERE = Path(__file__).resolve().parent
SCENE = HERE.parent / "demos" / "scenes" / "fenistein2004.toml"
QUICK = "--quick" in sys.argv
HEIGHTS_MM = [10, 20, 30, 40, 50] if QUICK else [10, 15, 20, 25, 30, 35, 40, 45, 50]
LEVELS = (-2, -1, 0) if QUICK else (0, 1, 2)  # h x 2^-level
WIDTH_LAW, CENTRE_LAW = 2 / 3, 5 / 2
RATES = (0.1, 1.0, 10.0)  # times the scene's 0.16 rad/s, at H = 30 mm


def solve(scene) -> dict:
    t0 = time.perf_counter()
    sol = fem_couette.solve(scene)
    q = sol.quantities
    return {"dofs": sol.dofs, "wall_s": time.perf_counter() - t0, "regime": q.regime,
            "centre/R_s": q.surface_centre, "width/R_s": q.surface_width, "torque": q.torque}


def error_bar(values: list[float | None]) -> tuple[float | None, float | None]:
    """(error bar of the finest value, observed order): see the module's docstring."""
    estimate = richardson(values)
    if estimate["error_finest"] is None:
        return None, None
    floor = max(abs(values[-1] - values[-2]) / 3, abs(values[-2] - values[-3]) / 12 if len(values) > 2 else 0)
    return max(estimate["error_finest"], floor), estimate["order"]


def with_error_bars(scene) -> dict:
    """The scene solved at LEVELS: the finest band centre and width with their error bars, and every level."""
    levels = [solve(refined(scene, level)) for level in LEVELS]
    out = {"levels": levels}
    for key in ("centre/R_s", "width/R_s"):
        out[key] = levels[-1][key]
        out[key + ":error"], out[key + ":order"] = error_bar([lv[key] for lv in levels])
    g, d = scene.geometry, scene.material.grain_diameter
    out["W/d"] = out["width/R_s"] * g.disc_radius / d if out["width/R_s"] is not None else None
    return out


def height_row(H_mm: float) -> dict:
    base = fem_couette.load_scene(SCENE, {"geometry.fill_height": H_mm * 1e-3})
    g, d = base.geometry, base.material.grain_diameter
    row = {"H_mm": H_mm, "H/R_s": g.fill_height / g.disc_radius, "H/d": g.fill_height / d,
           **with_error_bars(base)}
    law = (g.fill_height / g.disc_radius) ** CENTRE_LAW
    row["law (R_s-R_c)/R_s"] = law
    row["(R_s-R_c)/R_s"] = 1 - row["centre/R_s"] if row["centre/R_s"] is not None else None
    row["R_c law/R_s"] = 1 - law
    row["difference/R_s"] = row["centre/R_s"] - (1 - law) if row["centre/R_s"] is not None else None
    clear = (row["centre/R_s"] is not None and row["width/R_s"] is not None
             and (row["centre/R_s"] - g.inner_radius / g.disc_radius) > 3 * row["width/R_s"])
    row["clear of the inner cylinder"] = bool(clear)
    return row


def exponent(rows: list[dict], values, errors) -> dict:
    fit = power_law([r["H/R_s"] for r in rows], values, errors)
    return {"exponent": fit.exponent, "error": fit.exponent_error, "prefactor": fit.prefactor, "points": fit.points}


def fits(rows: list[dict]) -> dict:
    clear = [r for r in rows if r["clear of the inner cylinder"]]
    width = exponent(clear, [r["width/R_s"] for r in clear], [max(r["width/R_s:error"] or 0, 1e-12) for r in clear])
    # the same fit on the second finest level: how far the exponent itself moves with the mesh
    coarser = exponent(clear, [r["levels"][-2]["width/R_s"] for r in clear], None)
    width["mesh_change"] = abs(coarser["exponent"] - width["exponent"])
    width["error_bar"] = max(width["error"], width["mesh_change"])
    centre = exponent(clear, [r["(R_s-R_c)/R_s"] for r in clear],
                      [max(r["centre/R_s:error"] or 0, 1e-12) for r in clear])
    centre["error_bar"] = centre["error"]
    return {"width": width, "centre": centre, "heights_mm": [r["H_mm"] for r in clear]}


def rate_check() -> list[dict]:
    base = fem_couette.load_scene(SCENE, {"geometry.fill_height": 0.030})
    out = []
    rate = base.drive.ring_angular_velocity  # the ring and the outer cylinder's
    for factor in RATES:
        changes = {f"drive.{k}_angular_velocity": factor * rate for k in ("ring", "wall")}
        out.append({"rate/0.16 rad/s": factor, **with_error_bars(replace(base, **changes))})
    return out


def _number(value, digits=4):
    return "-" if value is None else f"{value:.{digits}g}"


def markdown(result: dict) -> str:
    rows, f = result["rows"], result["fits"]
    w, c = f["width"], f["centre"]
    lines = [
        "# The Fenistein & van Hecke cell, local mu(I) law, against the experiments' laws",
        "",
        "Generated by `benchmarks/fenistein.py`" + (" --quick" if result["quick"] else "") + " from "
        "`demos/scenes/fenistein2004.toml` (R_i = 65, R_s = 85, R_o = 105 mm, d = 0.3 mm, ring and outer "
        "cylinder at 0.16 rad/s). Values on the finest of three graded P2 meshes halving h; error bars "
        "are Richardson estimates of the finest mesh's discretisation error (no error bar is given for the "
        "model itself: this is the local law).",
        "",
        "| H (mm) | H/R_s | dofs | R_c/R_s | law 1 - (H/R_s)^(5/2) | R_c - law (R_s) | W/R_s | W/d | fitted |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['H_mm']:g} | {r['H/R_s']:.4f} | {r['levels'][-1]['dofs']} | "
            f"{_number(r['centre/R_s'], 5)} +- {_number(r['centre/R_s:error'], 2)} | {r['R_c law/R_s']:.5f} | "
            f"{_number(r['difference/R_s'], 3)} | {_number(r['width/R_s'])} +- {_number(r['width/R_s:error'], 2)}"
            f" | {_number(r['W/d'], 3)} | {'yes' if r['clear of the inner cylinder'] else 'no (band at R_i)'} |")
    lines += [
        "",
        f"Width: W ~ H^b with b = {w['exponent']:.3f} +- {w['error_bar']:.3f} (fit standard error "
        f"{w['error']:.3f}, change with the mesh {w['mesh_change']:.3f}; {w['points']} heights, "
        f"{', '.join(f'{h:g}' for h in f['heights_mm'])} mm); the experiments' 2/3 is "
        f"{abs(w['exponent'] - WIDTH_LAW) / w['error_bar']:.1f} error bars away.",
        "",
        f"Centre: (R_s - R_c)/R_s ~ (H/R_s)^a with a = {c['exponent']:.3f} +- {c['error_bar']:.3f} "
        f"(prefactor {c['prefactor']:.3f}; the law has a = 5/2, prefactor 1).",
        "",
        "Rate (H = 30 mm): the normalised surface band at other drive rates.",
        "",
        "| rate / 0.16 rad/s | R_c/R_s | W/R_s | W/d |",
        "|---|---|---|---|",
    ]
    for r in result["rates"]:
        lines.append(f"| {r['rate/0.16 rad/s']:g} | {_number(r['centre/R_s'], 5)} +- "
                     f"{_number(r['centre/R_s:error'], 2)} | {_number(r['width/R_s'])} +- "
                     f"{_number(r['width/R_s:error'], 2)} | {_number(r['W/d'], 3)} |")
    slow, fast = result["rates"][0], result["rates"][-1]
    lines += ["", f"Over a factor {fast['rate/0.16 rad/s'] / slow['rate/0.16 rad/s']:g} in rate the width "
              f"changes by a factor {fast['width/R_s'] / slow['width/R_s']:.2f} "
              f"(W ~ rate^{np.log(fast['width/R_s'] / slow['width/R_s']) / np.log(fast['rate/0.16 rad/s'] / slow['rate/0.16 rad/s']):.2f})."]
    lines += ["", "Where the local model fails is read off these numbers in docs/cells.md.", ""]
    return "\n".join(lines)


def _plain_ticks(ax) -> None:
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    ax.set_xticks([0.1, 0.2, 0.3, 0.4, 0.6])
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(ScalarFormatter())
        axis.set_minor_formatter(NullFormatter())


def plot(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, f = result["rows"], result["fits"]
    H = np.array([r["H/R_s"] for r in rows])
    clear = np.array([r["clear of the inner cylinder"] for r in rows])
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.8))
    shift = np.array([r["(R_s-R_c)/R_s"] for r in rows])
    a.errorbar(H[clear], shift[clear], yerr=[r["centre/R_s:error"] for r, c in zip(rows, clear) if c], fmt="o",
               label="local mu(I), FEM")
    a.plot(H[~clear], shift[~clear], "o", mfc="none", color="C0", label="band at the inner cylinder")
    grid = np.linspace(H.min(), H.max(), 100)
    a.plot(grid, grid ** CENTRE_LAW, "k--", label="experiments: (H/R_s)^(5/2)")
    g = fem_couette.load_scene(SCENE).geometry
    a.axhline(1 - g.inner_radius / g.disc_radius, color="grey", lw=0.8, label="inner cylinder")
    a.set(xscale="log", yscale="log", xlabel="H / R_s", ylabel="(R_s - R_c) / R_s", title="surface band centre")
    _plain_ticks(a)
    a.legend(fontsize=7)
    width = np.array([r["W/d"] for r in rows])
    errors = np.array([(r["width/R_s:error"] or 0) * r["W/d"] / r["width/R_s"] for r in rows])
    b.errorbar(H[clear], width[clear], yerr=errors[clear], fmt="o", label="local mu(I), FEM")
    b.plot(H[~clear], width[~clear], "o", mfc="none", color="C0")
    w = f["width"]
    per_grain = rows[0]["W/d"] / rows[0]["width/R_s"]  # R_s / d
    b.plot(grid, w["prefactor"] * grid ** w["exponent"] * per_grain, "C0-",
           label=f"fit: H^{w['exponent']:.2f} +- {w['error_bar']:.2f}")
    anchor = width[clear][0] / H[clear][0] ** WIDTH_LAW
    b.plot(grid, anchor * grid ** WIDTH_LAW, "k--", label="H^(2/3) (experiments)")
    b.set(xscale="log", yscale="log", xlabel="H / R_s", ylabel="W / d", title="surface band width")
    _plain_ticks(b)
    b.set_yticks([3, 4, 6, 8, 10, 12])
    b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def replot() -> None:
    """The figure again from the committed JSON (``--plot``), without solving."""
    stem = "fenistein_quick" if QUICK else "fenistein"
    plot(json.loads((HERE / f"{stem}.json").read_text()), HERE / f"{stem}.png")


def main() -> None:
    t0 = time.perf_counter()
    rows = [height_row(H) for H in HEIGHTS_MM]
    result = {"machine": {"python": sys.version.split()[0], "platform": platform.platform()}, "quick": QUICK,
              "levels": list(LEVELS), "rows": rows, "fits": fits(rows), "rates": rate_check()}
    result["wall_s"] = time.perf_counter() - t0
    stem = "fenistein_quick" if QUICK else "fenistein"
    write_json(HERE / f"{stem}.json", result)
    (HERE / f"{stem}.md").write_text(markdown(result))
    plot(result, HERE / f"{stem}.png")
    print((HERE / f"{stem}.md").read_text())


if __name__ == "__main__":
    replot() if "--plot" in sys.argv else main()
