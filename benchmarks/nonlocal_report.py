"""paper/NONLOCAL.md and paper/nonlocal/*.png from the cases of benchmarks/nonlocal_study.py and the annulus
verification of benchmarks/nonlocal_annulus.py (called by `nonlocal_study.py --report`).

Error bars: where a case was solved on two meshes (h = 1 and 0.7 grain diameters), the value given is the finer
mesh's and its bar is the change between the two, |q(0.7) - q(1)|: for a second-order method the finer mesh's
error is about that change times 0.7^2 / (1 - 0.7^2) ~ 0.96, so the bar is an estimate of the same size, not a
bound. Cases solved on one mesh carry the relative bar measured on the rate group at the same model (stated
where used). Exponents: analysis.fits.power_law, weighted by those bars, with its standard error.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
from pathlib import Path

import numpy as np

from fem_couette.analysis.fits import power_law
from fem_couette.output.folders import write_atomic

HERE = Path(__file__).resolve().parent
PAPER = HERE.parent / "paper"
FIGURES = PAPER / "nonlocal"
WIDTH_LAW, CENTRE_LAW, JAGLA = 2 / 3, 5 / 2, (0.60, 0.02)
BEFORE = "2580707"  # the last commit with the first continuation (benchmarks/nonlocal_jop.py, since replaced)


def _select(rows, group=None, **match):
    out = []
    for r in rows:
        if group is not None and group not in r["groups"]:
            continue
        if all(_value(r, k) == v for k, v in match.items()):
            out.append(r)
    return out


def _value(row, key):
    if key in row:
        return row[key]
    return row["changes"].get(key)


def _fmt(value, digits=4):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _pm(value, error):
    if value is None:
        return "-"
    if error is None:
        return _fmt(value)
    return f"{value:.4g} +- {error:.1g}"


def _pair(rows, rheology, key, meshes=(1.0, 0.7), **match):
    """(value on the finer mesh, |change| between the two ``meshes`` (coarse h, fine h)) of ``key``, or (value,
    None) with the coarse mesh only."""
    fine = [r for r in rows if r["rheology"] == rheology and r["h"] == meshes[1] and r["converged"]
            and all(_value(r, k) == v for k, v in match.items())]
    coarse = [r for r in rows if r["rheology"] == rheology and r["h"] == meshes[0] and r["converged"]
              and all(_value(r, k) == v for k, v in match.items())]
    if fine and coarse and fine[0].get(key) is not None and coarse[0].get(key) is not None:
        return fine[0][key], abs(fine[0][key] - coarse[0][key])
    if coarse and coarse[0].get(key) is not None:
        return coarse[0][key], None
    return None, None


def _figure(name, draw):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 3.8), dpi=120)
    draw(ax)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    FIGURES.mkdir(exist_ok=True)
    image = io.BytesIO()
    fig.savefig(image, format="png")
    plt.close(fig)
    write_atomic(FIGURES / f"{name}.png", image.getvalue())
    return f"nonlocal/{name}.png"


def verification(lines):
    path = HERE / "nonlocal_annulus.json"
    lines += ["## 1. Verification and the regularisations", ""]
    lines += ["- Manufactured solution of the coupled (Omega, g) system (tests/test_nonlocal_manufactured.py, run in "
              "CI): the observed L2 orders are asserted there against 2 (P1) and 3 (P2).",
              "- A -> 0 recovers the local solution of the linear law mu = mu_s + b I (tests/test_nonlocal.py: the "
              "difference falls in proportion to A)."]
    if not path.exists():
        lines += ["- The annulus benchmark (benchmarks/nonlocal_annulus.json) is missing: run it.", ""]
        return
    data = json.loads(path.read_text())
    lines += ["- Annular shear without gravity against the independent 1D solution (analysis.annular, a "
              "finite-volume boundary-value problem in r), from benchmarks/nonlocal_annulus.md:", "",
              "| P (Omega) | P (g) | cells across | max Omega error / Omega_i | max g error / max g | torque error "
              "(relative) |", "|---|---|---|---|---|---|"]
    for r in data["accuracy"]:
        # rows without fluidity_degree predate g one degree below Omega under P2: g had Omega's degree
        lines.append(f"| {r['degree']} | {r.get('fluidity_degree', r['degree'])} | {r['cells']} | {r['omega_error']:.2e} | "
                     f"{r['fluidity_error']:.2e} | {r['torque_error']:.1e} |")
    rates = data["widths"]
    lines += ["", f"  In that cell the width of the sheared layer against the wall's rate: local W ~ rate^"
              f"{rates['local']['exponent']:.3f} +- {rates['local']['error']:.3f}, non-local "
              f"W ~ rate^{rates['nonlocal']['exponent']:.3f} +- {rates['nonlocal']['error']:.3f}.",
              "- Serial against `mpiexec -n 2`: tests/test_nonlocal.py asserts the same torque and profile.", ""]


def regularisations(rows, lines):
    """What eps (the plugs' fluidity floor) and delta (the smoothing at mu_s) change, against the defaults."""
    lines += ["### What the regularisations change", "",
              "Jop's cell, H/R_s = 0.5, h = 1 d: each row changes one of eps (physics.regularisation_size, x "
              "Omega_0; default 1e-4) and delta (physics.fluidity_smoothing, x b I_drive; default 0.5); "
              "differences against the default case at the same rate.", "",
              "| Omega_0 (rad/s) | eps / Omega_0 | delta / (b I_drive) | W/R_s | W - W_default | R_c - R_c,default | "
              "torque / torque_default - 1 | Newton |", "|---|---|---|---|---|---|---|---|"]
    for rate in (0.0016, 0.16):
        default = [r for r in rows if "rate" in r["groups"] and r["h"] == 1.0 and r["rheology"] == "nonlocal"
                   and _value(r, "drive.disc_angular_velocity") == rate and r["converged"]]
        found = [r for r in rows if "regularisation" in r["groups"] and _value(r, "drive.disc_angular_velocity") == rate]
        for r in sorted(default + found, key=lambda r: (-(_value(r, "physics.regularisation_size") or 1e-4),
                                                       -(_value(r, "physics.fluidity_smoothing") or 0.5))):
            eps, delta = _value(r, "physics.regularisation_size") or 1e-4, _value(r, "physics.fluidity_smoothing") or 0.5
            if not r["converged"]:
                lines.append(f"| {rate:g} | {eps:g} | {delta:g} | did not converge | | | | |")
                continue
            if not default:
                continue
            d = default[0]
            lines.append(f"| {rate:g} | {eps:g} | {delta:g} | {r['surface_width']:.5f} | "
                         f"{r['surface_width'] - d['surface_width']:+.1e} | {r['surface_centre'] - d['surface_centre']:+.1e} | "
                         f"{r['torque'] / d['torque'] - 1:+.1e} | {r['newton_iterations']} |")
    lines.append("")


def _extrapolation(h, w) -> str:
    """W = W_0 + c h^p through the three finest meshes: the observed order p and W_0, where the changes are
    monotone (else nothing can be read)."""
    from scipy.optimize import brentq

    d1, d2 = w[0] - w[1], w[1] - w[2]
    if d1 * d2 <= 0:
        return " The changes are not monotone: no order can be read."
    ratio = d1 / d2

    def gap(p):
        return (h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p) - ratio

    try:
        p = brentq(gap, 0.5, 4.0)
    except ValueError:
        return " No order between 0.5 and 4 fits the three finest meshes."
    c = d2 / (h[1] ** p - h[2] ** p)
    return (f" Through the three finest (h = {', '.join(f'{v:g}' for v in h)}): W = W_0 + c h^p with p = {p:.2f} "
            f"and W_0 = {w[2] - c * h[2] ** p:.4f} R_s (finest minus W_0: {c * h[2] ** p:+.4f}).")


GRADED = ("Jop's cell (d = 0.5 mm, R_s = 180 d), H/R_s = 0.5, 0.016 rad/s, graded meshes; h is the cell size along "
          "the band in grain diameters (the other sizes scale with it: 4 h far from the band, so the tails of the "
          "wide non-local zone lie in cells of up to 4 h)")
UNIFORM = ("Jop's cell with d = 1 mm (R_s = 90 d, Henann & Kamrin's grain), H/R_s = 0.5, 0.016 rad/s; cells of h "
           "grain diameters everywhere (h/2 at the disc edge), so the whole zone is resolved at h")


def mesh_objectivity(rows, lines, name="mesh", heading="## 2. Mesh objectivity", note="", description=GRADED,
                     degree=1):
    group = [r for r in rows if name in r["groups"]]
    lines += [heading, "",
              description + f", P{degree}" + ("; h = 0.5 starts from the h = 0.7 solution (mesh sequencing, "
              "its time included)" if any(r["h"] == 0.5 for r in group) else "")
              + ("; the non-local h = 1 and 0.7 start from the next coarser mesh's solution, a chain from h = 1.4 "
                 "(from rest their smoothing continuation stalled), its time included"
                 if name == "objectivity_p2" else "") + "." + note, "",
              "| h (d) | dofs (non-local) | W/R_s non-local | R_c/R_s non-local | dofs (local) | W/R_s local | "
              "R_c/R_s local |", "|---|---|---|---|---|---|---|"]
    series = {"nonlocal": [], "local": []}
    for h in sorted({r["h"] for r in group}, reverse=True):
        cells = []
        for rheology in ("nonlocal", "local"):
            found = [r for r in group if r["h"] == h and r["rheology"] == rheology]
            if found and found[0]["converged"]:
                r = found[0]
                cells += [str(r["dofs"]), _fmt(r["surface_width"]), _fmt(r["surface_centre"])]
                series[rheology].append((h, r["surface_width"]))
            else:
                cells += ["did not converge" if found else "not run", "-", "-"]
        lines.append(f"| {h:g} | " + " | ".join(cells) + " |")
    lines.append("")
    for rheology, points in series.items():
        if len(points) >= 3:
            hs, ws = np.array(points).T
            change = np.abs(np.diff(ws)) / ws[1:]
            lines.append(f"- {rheology}: relative change of W between successive meshes "
                         + ", ".join(f"{c:.2e}" for c in change) + "." + _extrapolation(hs[-3:], ws[-3:]))
    lines.append("")
    if any(series.values()):
        def draw(ax):
            for rheology, points in series.items():
                if points:
                    hs, ws = np.array(points).T
                    ax.plot(hs, ws, "o-", label=rheology)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("h / d along the band")
            ax.set_ylabel("W / R_s (surface band)")
            ax.set_title("mesh objectivity, 0.016 rad/s" + {"mesh": ", graded P1", "surcharge_mesh": ", graded P1, surcharge",
                                                              "mesh_p2": ", graded P2", "objectivity_p1": ", uniform P1",
                                                              "objectivity_p2": ", uniform P2"}.get(name, ""))
        lines += [f"![W against h]({_figure(name, draw)})", ""]


RATE_GRADED = ("Jop's cell (d = 0.5 mm), H/R_s = 0.5: the surface band against the disc's rate, on two graded P1 "
               "meshes (h = 1 and 0.7 d; value on the finer, bar = the change; section 2 shows these meshes are not "
               "converged for the non-local model).")
RATE_CONVERGED = ("Jop's cell with d = 1 mm, H/R_s = 0.5, on the converged meshes of section 2: P2, cells of h = 2 "
                  "and 1.4 d everywhere (value on the finer, bar = the change). The non-local 0.16 rad/s solves start "
                  "from the 0.05 rad/s solution, its time included: from rest their smoothing continuation failed "
                  "on these meshes.")


def rate_independence(rows, lines, name="rate", meshes=(1.0, 0.7), heading="## 3. Rate independence",
                      description=RATE_GRADED):
    group = [r for r in rows if name in r["groups"]]
    rates = sorted({_value(r, "drive.disc_angular_velocity") for r in group})
    lines += [heading, "", description, "",
              "| Omega_0 (rad/s) | W/R_s local | W/R_s non-local | R_c/R_s local | R_c/R_s non-local | torque local "
              "(N m) | torque non-local (N m) |", "|---|---|---|---|---|---|---|"]
    fits = {}
    data = {"local": [], "nonlocal": []}
    for rate in rates:
        cells = []
        for key in ("surface_width", "surface_centre", "torque"):
            for rheology in ("local", "nonlocal"):
                value, error = _pair(group, rheology, key, meshes, **{"drive.disc_angular_velocity": rate})
                cells.append(_pm(value, error))
                if key == "surface_width" and value is not None:
                    data[rheology].append((rate, value, error))
        lines.append(f"| {rate:g} | " + " | ".join(cells) + " |")
    lines.append("")
    for rheology, points in data.items():
        if len(points) < 3:
            continue
        # the mesh error shifts every rate alike: the exponent is fitted on each mesh, its bar the larger of the
        # fine mesh's standard error and the change of the exponent between the two meshes
        each = {}
        for h in meshes:
            on = [(_value(r, "drive.disc_angular_velocity"), r["surface_width"]) for r in group
                  if r["rheology"] == rheology and r["h"] == h and r["converged"] and r["surface_width"]]
            if len(on) >= 3:
                each[h] = power_law(*zip(*sorted(on)))
        if not each:
            continue
        fit = each.get(meshes[1], each.get(meshes[0]))
        change = abs(each[meshes[1]].exponent - each[meshes[0]].exponent) if len(each) == 2 else None
        error = max(fit.exponent_error, change or 0.0)
        fits[rheology] = fit
        lines.append(f"- {rheology}: W ~ Omega_0^b, b = {fit.exponent:.3f} +- {error:.3f} over {fit.points} rates "
                     f"({min(rates):g} to {max(rates):g} rad/s; fit standard error {fit.exponent_error:.3f}"
                     + (f", change with the mesh {change:.3f}" if change is not None else "") + ").")
    lines += ["- The experiments (Fenistein & van Hecke 2003, 2004): profiles proportional to the rate, b = 0.", ""]
    if data["nonlocal"] or data["local"]:
        def draw(ax):
            for rheology, points in data.items():
                if points:
                    x, y, e = zip(*points)
                    ax.errorbar(x, y, yerr=[v or 0 for v in e], fmt="o-", capsize=3, label=rheology + (
                        f", b = {fits[rheology].exponent:.3f}" if rheology in fits else ""))
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("Omega_0 (rad/s)")
            ax.set_ylabel("W / R_s (surface band)")
            ax.set_title("Jop's cell, H/R_s = 0.5" + (", P2, d = 1 mm" if name != "rate" else ", graded P1"))
        lines += [f"![W against Omega_0]({_figure(name, draw)})", ""]
    return fits


def _mesh_bias(rows) -> list[str]:
    """The graded P1 h = 1 mesh of this section against the converged P2 mesh (section 2), same scene: d = 1 mm,
    H/R_s = 0.5, 0.16 rad/s."""
    def find(group, h, rheology):
        return next((r for r in rows if group in r["groups"] and r["h"] == h and r["rheology"] == rheology
                     and r["converged"] and _value(r, "drive.disc_angular_velocity") == 0.16
                     and _value(r, "material.grain_diameter") == 1e-3), None)

    out = []
    for rheology in ("nonlocal", "local"):
        graded, converged = find("grain", 1.0, rheology), find("rate_converged", 1.4, rheology)
        if graded and converged:
            out.append(f"- {rheology}: with d = 1 mm at 0.16 rad/s this section's mesh gives W = "
                       f"{graded['surface_width']:.4f} R_s, the converged P2 mesh {converged['surface_width']:.4f} "
                       f"R_s ({graded['surface_width'] / converged['surface_width'] - 1:+.0%}): the widths below carry "
                       "a bias of that order (not measured case by case).")
    return out + ([""] if out else [])


def growth(rows, lines, relative_bar):
    lines += ["## 4. Growth of the zone", "",
              "One graded P1 mesh (h = 1 d) per case; the bar on W is the relative change between h = 1 and 0.7 "
              "measured on the graded P1 meshes of section 3 at the same model and 0.16 rad/s "
              f"(local {relative_bar.get('local', float('nan')):.1e}, non-local "
              f"{relative_bar.get('nonlocal', float('nan')):.1e}), applied to every case.", ""]
    lines += _mesh_bias(rows)
    figures = {}
    for group, cell_name in (("height_jop", "Jop's cell (R_s = 90 mm, d = 0.5 mm, 0.16 rad/s)"),
                             ("height_fenistein", "Fenistein's cell (R_i = 65, R_s = 85, R_o = 105 mm, d = 0.3 mm, "
                                                  "ring and outer wall at 0.16 rad/s)")):
        found = [r for r in rows if group in r["groups"]]
        heights = sorted({_value(r, "geometry.fill_height") for r in found})
        lines += [f"### W(H) and R_c(H): {cell_name}", "",
                  "| H/R_s | law 1 - (H/R_s)^(5/2) | R_c/R_s local | R_c/R_s non-local | W/R_s local | W/R_s "
                  "non-local | W/d local | W/d non-local |", "|---|---|---|---|---|---|---|---|"]
        series = {"local": [], "nonlocal": []}
        for height in heights:
            by = {r["rheology"]: r for r in found if _value(r, "geometry.fill_height") == height}
            ratio = next((r["height_ratio"] for r in by.values() if r["converged"]), None)
            cells = [_fmt(ratio), _fmt(1 - ratio**CENTRE_LAW) if ratio else "-"]
            for key in ("surface_centre", "surface_width"):
                for rheology in ("local", "nonlocal"):
                    r = by.get(rheology)
                    cells.append(_fmt(r[key]) if r and r["converged"] else "did not converge" if r else "-")
            for rheology in ("local", "nonlocal"):
                r = by.get(rheology)
                if r and r["converged"] and r["surface_width"]:
                    cells.append(f"{r['surface_width'] * r['disc_radius'] / r['grain_diameter']:.1f}")
                    series[rheology].append((ratio, r["surface_width"], r["surface_centre"]))
                else:
                    cells.append("-")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        for rheology, points in series.items():
            if len(points) >= 3:
                h, w, c = (np.array(v) for v in zip(*points))
                bar = relative_bar.get(rheology)
                fit = power_law(h, w, None if bar is None else bar * w)
                centre = power_law(h, 1 - c)
                lines.append(f"- {rheology}: W ~ H^b, b = {fit.exponent:.3f} +- {fit.exponent_error:.3f} "
                             f"(Fenistein: 2/3; Jagla's 3D model {JAGLA[0]} +- {JAGLA[1]}); (R_s - R_c)/R_s ~ "
                             f"(H/R_s)^a, a = {centre.exponent:.3f} +- {centre.exponent_error:.3f} (law: 5/2).")
        lines.append("")
        figures[group] = series

    def draw(ax):
        styles = {"height_jop": "o", "height_fenistein": "s"}
        for group, series in figures.items():
            for rheology, points in series.items():
                if points:
                    h, w, _ = zip(*points)
                    ax.plot(h, w, styles[group] + ("-" if rheology == "nonlocal" else "--"),
                            label=f"{rheology}, {'Jop' if group == 'height_jop' else 'Fenistein'}")
        x = np.linspace(0.1, 0.7, 20)
        ax.plot(x, 0.25 * x ** WIDTH_LAW, "k:", label="~ H^(2/3)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("H / R_s")
        ax.set_ylabel("W / R_s")
    if any(any(s.values()) for s in figures.values()):
        lines += [f"![W against H]({_figure('height', draw)})", ""]

    found = [r for r in rows if "grain" in r["groups"]]
    lines += ["### W against the grain diameter (Jop's cell, H/R_s = 0.5, 0.16 rad/s)", "",
              "| d (mm) | W/R_s local | W/R_s non-local | W/d local | W/d non-local | R_c/R_s local | R_c/R_s "
              "non-local |", "|---|---|---|---|---|---|---|"]
    series = {"local": [], "nonlocal": []}
    for d in sorted({_value(r, "material.grain_diameter") for r in found}):
        by = {r["rheology"]: r for r in found if _value(r, "material.grain_diameter") == d}
        cells = []
        for key in ("surface_width", "w/d", "surface_centre"):
            for rheology in ("local", "nonlocal"):
                r = by.get(rheology)
                if not (r and r["converged"]):
                    cells.append("did not converge" if r else "-")
                elif key == "w/d":
                    cells.append(f"{r['surface_width'] * r['disc_radius'] / d:.1f}")
                else:
                    cells.append(_fmt(r[key]))
                    if key == "surface_width":
                        series[rheology].append((d, r[key]))
        lines.append(f"| {d * 1e3:g} | " + " | ".join(cells) + " |")
    lines.append("")
    for rheology, points in series.items():
        if len(points) >= 3:
            fit = power_law(*zip(*points))
            lines.append(f"- {rheology}: W ~ d^c, c = {fit.exponent:.3f} +- {fit.exponent_error:.3f} (Fenistein "
                         "2004: W ~ d^(1/3) H^(2/3) at fixed H).")
    lines.append("")


def transition(rows, lines):
    found = [r for r in rows if "transition" in r["groups"]]
    lines += ["## 5. The open -> closed transition", "",
              "Jop's cell, h = 1 d; omega_p = 1 - Omega(0, H)/Omega_0 (open < 0.03 < intermediate < 0.97 < closed).",
              "", "| Omega_0 (rad/s) | H/R_s | omega_p local | omega_p non-local | regime local | regime non-local | "
              "W/R_s local | W/R_s non-local |", "|---|---|---|---|---|---|---|---|"]
    series = {}
    for rate in sorted({_value(r, "drive.disc_angular_velocity") for r in found}):
        for height in sorted({_value(r, "geometry.fill_height") for r in found}):
            by = {r["rheology"]: r for r in found if _value(r, "geometry.fill_height") == height
                  and _value(r, "drive.disc_angular_velocity") == rate}
            cells = []
            for key in ("precession", "regime", "surface_width"):
                for rheology in ("local", "nonlocal"):
                    r = by.get(rheology)
                    cells.append(_fmt(r.get(key)) if r and r["converged"] else "did not converge" if r else "-")
                    if key == "precession" and r and r["converged"]:
                        series.setdefault((rheology, rate), []).append((height / 0.09, r["precession"]))
            lines.append(f"| {rate:g} | {height / 0.09:.2f} | " + " | ".join(cells) + " |")
    lines.append("")
    def crossing(h, p, level):
        """H/R_s where omega_p first reaches ``level``, linear between the heights run (None outside)."""
        above = np.nonzero(p >= level)[0]
        if not len(above) or above[0] == 0:
            return None
        i = above[0]
        return float(h[i - 1] + (level - p[i - 1]) * (h[i] - h[i - 1]) / (p[i] - p[i - 1]))

    for (rheology, rate), points in sorted(series.items()):
        h, p = np.array(sorted(points)).T
        middle, low, high = (crossing(h, p, level) for level in (0.5, 0.1, 0.9))
        width = f"{high - low:.3f}" if low is not None and high is not None else "not bracketed by the heights run"
        lines.append(f"- {rheology}, {rate:g} rad/s: omega_p = 1/2 at H/R_s ~ {_fmt(middle, 3)}; from omega_p = 0.1 "
                     f"to 0.9 over Delta(H/R_s) = {width} (linear between the heights run, {np.min(np.diff(h)):.2f} R_s "
                     "apart at the least: a width near that spacing says only that the transition is at most that "
                     "wide).")
    lines.append("")
    if series:
        def draw(ax):
            for (rheology, rate), points in sorted(series.items()):
                h, p = np.array(points).T
                ax.plot(h, p, ("o-" if rheology == "nonlocal" else "s--"), label=f"{rheology}, {rate:g} rad/s")
            ax.set_xlabel("H / R_s")
            ax.set_ylabel("omega_p")
            ax.set_title("Jop's cell: precession of the top")
        lines += [f"![omega_p against H]({_figure('transition', draw)})", ""]


def centripetal(rows, lines):
    """Section 5b: each case of the centripetal group with and without the paper's centripetal pressure."""
    found = [r for r in rows if "centripetal" in r["groups"]]
    if not found:
        return
    lines += ["### With the centripetal pressure (the paper's model)", "",
              "Jop's cell, h = 1 d, 3.2 rad/s (Froude number Omega_0^2 R_s / g = 0.094): each case with P = phi rho_s "
              "(g (H - z) + int_0^r Omega^2 r' dr') against the hydrostatic P of the other sections. The non-local "
              "model's P_c is its own flow's (docs/model.md; tests/test_nonlocal.py checks it against the 1D "
              "annular solution).", "",
              "| H/R_s | rheology | omega_p without | omega_p with | W/R_s without | W/R_s with | (R_s - R_c)/R_s "
              "without | with | torque with / without - 1 | Newton without | with |", "|" + "---|" * 11]
    for height in sorted({_value(r, "geometry.fill_height") for r in found}):
        for rheology in ("local", "nonlocal"):
            by = {bool(_value(r, "physics.centripetal_pressure")): r for r in found if r["rheology"] == rheology
                  and _value(r, "geometry.fill_height") == height}
            off, on = by.get(False), by.get(True)
            if off is None or on is None:
                continue
            if not (off["converged"] and on["converged"]):
                lines.append(f"| {height / 0.09:.2f} | {rheology} | did not converge: "
                             f"{'without' if not off['converged'] else 'with'} |" + " - |" * 8)
                continue

            def inward(r):
                return None if r.get("surface_centre") is None else 1 - r["surface_centre"]

            torque = on["torque"] / off["torque"] - 1 if off.get("torque") and on.get("torque") else None
            lines.append(f"| {height / 0.09:.2f} | {rheology} | {_fmt(off['precession'])} | {_fmt(on['precession'])} | "
                         f"{_fmt(off['surface_width'])} | {_fmt(on['surface_width'])} | {_fmt(inward(off))} | "
                         f"{_fmt(inward(on))} | {_fmt(torque, 3)} | {off['newton_iterations']} | "
                         f"{on['newton_iterations']} |")
    lines.append("")


def cost(rows, lines):
    lines += ["## 6. Cost", "",
              "Every converged non-local case against its local start (the local solve on the same mesh, timed "
              "in the same process; wall time of fem_couette.solve, set-up included). Path: how the case was "
              "solved, by the continuations alone (the cases stored before solvers/pseudo_transient.py) or by "
              "the pseudo-transient path (with its pseudo-time steps among the Newton iterations). The stored "
              "cases predate the eps stages' tangent predictor (solvers/fluidity.py, PREDICTOR), except the hard "
              "cases (solved again with it: the same flows, 924 Newton iterations against 1357) and those on "
              "the shipped mesh (solved again with it and with a stage's end at round-off after noise, "
              "solvers/pseudo_transient.py: 11 of 12 converge, where 10 did; the 10 that converged both times "
              "took 3924 steps against 4594, 1 rad/s at H/R_s = 0.6 633 against 1334); "
              "benchmarks/nonlocal_cost.md solves a set of these cases both ways in one run, with "
              "the path as it is now.", "",
              "| case | dofs | path | Newton non-local | Newton local | wall s non-local | wall s local | ratio |",
              "|---|---|---|---|---|---|---|---|"]
    ratios = []
    for r in rows:
        if r["rheology"] != "nonlocal" or not r["converged"] or not r.get("local"):
            continue
        local = r["local"]
        ratio = r["wall_s"] / local["wall_s"]
        ratios.append(ratio)
        steps = r.get("pseudo_transient_steps")
        path = r.get("path", "continuations") + ("" if steps is None else f" ({steps} steps)")
        lines.append(f"| {r['name']} | {r['dofs']} | {path} | {r['newton_iterations']} | {local['newton_iterations']} | "
                     f"{r['wall_s']:.1f} | {local['wall_s']:.1f} | {ratio:.1f} |")
    if ratios:
        lines += ["", f"Median ratio {np.median(ratios):.1f}, range {min(ratios):.1f} to {max(ratios):.1f} over "
                  f"{len(ratios)} cases (target: 5)."]
    lines += ["", "### On the paper scenes' default meshes (P2, graded: 3 d along the band), from rest", "",
              "The meshes of these scenes before benchmarks/default_answer (0.5 d at the disc's edge), g of degree "
              "2. The scenes as shipped, with g of degree 1 (the default) and 2: benchmarks/nonlocal_cost.md.", "",
              "| scene | rheology | converged | dofs | Newton | wall s | regime | omega_p | diagnosis |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in (r for r in rows if "default" in r["groups"]):
        diagnosis = (r.get("diagnosis") or "-").replace("|", "/")
        lines.append(f"| {r['cell']} | {r['rheology']} | {r['converged']} | {_fmt(r.get('dofs'))} | "
                     f"{_fmt(r.get('newton_iterations'))} | {r['wall_s']:.1f} | {_fmt(r.get('regime'))} | "
                     f"{_fmt(r.get('precession'))} | {diagnosis[:200]} |")
    lines += ["", "### The continuation before and after (same scene, same mesh)", "",
              "Before: benchmarks/nonlocal_jop.json of commit " + BEFORE + " (the eps continuation alone at a fixed "
              "smoothing delta = 1e-3, each stage from the last converged field, a cut step never regrown); after: "
              "the rate group above (delta relative to b I_drive, a predictor, regrown steps, the smoothing "
              "continuation, slow drives from the reference drive). Before solved a different problem, the one "
              "smoothed over delta = 1e-3 (6.9 b I_drive at 0.16 rad/s, 690 at 0.0016), which is easier.", "",
              "| Omega_0 (rad/s) | Newton before | wall s before | Newton after | wall s after |", "|---|---|---|---|---|"]
    try:
        before = json.loads(subprocess.run(["git", "show", f"{BEFORE}:benchmarks/nonlocal_jop.json"], cwd=HERE,
                                           capture_output=True, text=True, check=True).stdout)["rows"]
    except (OSError, subprocess.CalledProcessError, ValueError, KeyError):
        before = []
        lines.append("| (git history not available) | | | | |")
    for old in (r for r in before if r["rheology"] == "nonlocal"):
        after = [a for a in rows if "rate" in a["groups"] and a["h"] == 1.0 and a["rheology"] == "nonlocal"
                 and _value(a, "drive.disc_angular_velocity") == old["rate"] and a["converged"]]
        a = after[0] if after else {}
        lines.append(f"| {old['rate']:g} | {old.get('newton_iterations', 'did not converge')} | {old['wall_s']:.0f} | "
                     f"{_fmt(a.get('newton_iterations'))} | {a.get('wall_s', float('nan')):.0f} |")
    lines.append("")


def hard_shipped(rows, lines):
    found = [r for r in rows if "hard_shipped" in r["groups"]]
    if not found:
        return
    done = sum(bool(r["converged"]) for r in found)
    lines += ["### On the shipped mesh, as a user meets them", "",
              "demos/scenes/paper_open.toml as shipped (P2 Omega and P1 g on its graded mesh: 3 d along the band, "
              "8 d far from it, 0.05 d at the disc's edge; the computed band guide; the centripetal pressure on), "
              f"non-local, from rest, at other drives and heights: {done} of {len(found)} converged.", "",
              "| Omega_0 (rad/s) | H/R_s | converged | dofs | steps | centripetal re-solves | wall s | regime | "
              "omega_p | W/R_s | diagnosis |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(found, key=lambda r: (r["changes"]["drive.disc_angular_velocity"],
                                          r["changes"]["geometry.fill_height"])):
        c = r["changes"]
        diagnosis = (r.get("diagnosis") or "-").replace("|", "/")
        lines.append(f"| {c['drive.disc_angular_velocity']:g} | {c['geometry.fill_height'] / 0.09:.2g} | "
                     f"{r['converged']} | {_fmt(r.get('dofs'))} | {_fmt(r.get('newton_iterations'))} | "
                     f"{_fmt(r.get('centripetal_solves'))} | {r['wall_s']:.0f} | {_fmt(r.get('regime'))} | "
                     f"{_fmt(r.get('precession'))} | {_fmt(r.get('surface_width'))} | {diagnosis[:480]} |")
    lines.append("")


def hard(rows, lines):
    found = [r for r in rows if "hard" in r["groups"]]
    lines += ["## Hard cases of the non-local model", "",
              "Jop's cell (H/R_s = 0.5, 0.16 rad/s, h = 1 d unless the case says otherwise), from rest.", "",
              "| case | converged | path | dofs | Newton | wall s | regime | omega_p | W/R_s | diagnosis |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in found:
        diagnosis = (r.get("diagnosis") or "-").replace("|", "/")
        path = r.get("path", "continuations")  # rows stored before solvers/pseudo_transient.py carry no path
        lines.append(f"| {r['name']} | {r['converged']} | {path} | {_fmt(r.get('dofs'))} | {_fmt(r.get('newton_iterations'))} "
                     f"| {r['wall_s']:.0f} | {_fmt(r.get('regime'))} | {_fmt(r.get('precession'))} | "
                     f"{_fmt(r.get('surface_width'))} | {diagnosis[:300]} |")
    lines.append("")


def write_report(rows: list[dict], machine: dict) -> None:
    lines = ["# The non-local granular fluidity model in the split-bottom cells",
             "", "Generated by `python benchmarks/nonlocal_study.py --report` from the cases in "
             "benchmarks/nonlocal_study/ (one JSON per solve) and benchmarks/nonlocal_annulus.json. Model: Kamrin & "
             "Koval (PRL 108, 178301, 2012), Henann & Kamrin (PNAS 110, 6730, 2013), steady, glass beads "
             "(mu_s = 0.3819, b = (mu_2 - mu_s)/I_0 = 0.9377, A = 0.48); docs/model.md gives the equations and "
             "the regularisations. P1 unless a table says P2 (where the fluidity g is P2 as well: these cases "
             "were solved before g became P1 under P2 Omega by default; benchmarks/nonlocal_cost.md compares both "
             "on the paper scenes as shipped); centripetal pressure off except in its own table (section 5).",
             f"Machine: Python {machine['python']}, {machine['platform']}; {len(rows)} cases, "
             f"{sum(r['converged'] for r in rows)} converged.", ""]
    verification(lines)
    regularisations(rows, lines)
    mesh_objectivity(rows, lines, "objectivity_p2", "## 2. Mesh objectivity", description=UNIFORM, degree=2)
    mesh_objectivity(rows, lines, "objectivity_p1", "### The same cells, P1", description=UNIFORM)
    mesh_objectivity(rows, lines, "mesh", "### Graded meshes (the first study)")
    surcharge = 0.1 * 0.6 * 2450.0 * 9.81 * 0.5e-3
    mesh_objectivity(rows, lines, "surcharge_mesh", "### With Henann & Kamrin's surcharge at the free surface",
                     f" A surcharge p_surface = 0.1 phi rho_s g d = {surcharge:.3g} Pa (physics.surface_pressure) "
                     "keeps P, g_loc and eta = P/g from vanishing at the free surface.")
    mesh_objectivity(rows, lines, "mesh_p2", "### Graded meshes, P2", degree=2)
    found = [r for r in rows if "surcharge_rate" in r["groups"]]
    if found:
        lines += ["With the surcharge, h = 1 d, against the drive:", "",
                  "| Omega_0 (rad/s) | W/R_s local | W/R_s non-local |", "|---|---|---|"]
        for rate in sorted({_value(r, "drive.disc_angular_velocity") for r in found}):
            by = {r["rheology"]: r for r in found if _value(r, "drive.disc_angular_velocity") == rate}
            cells = [_fmt(by[k]["surface_width"]) if k in by and by[k]["converged"] else "-"
                     for k in ("local", "nonlocal")]
            lines.append(f"| {rate:g} | " + " | ".join(cells) + " |")
        lines.append("")
    rate_independence(rows, lines, "rate_converged", (2.0, 1.4), description=RATE_CONVERGED)
    rate_independence(rows, lines, heading="### On the graded P1 meshes of the other sections")
    bars = {}
    for rheology in ("local", "nonlocal"):
        value, error = _pair([r for r in rows if "rate" in r["groups"]], rheology, "surface_width",
                             **{"drive.disc_angular_velocity": 0.16})
        if value and error is not None:
            bars[rheology] = error / value
    growth(rows, lines, bars)
    transition(rows, lines)
    centripetal(rows, lines)
    cost(rows, lines)
    hard(rows, lines)
    hard_shipped(rows, lines)
    write_atomic(PAPER / "NONLOCAL.md", "\n".join(lines) + "\n")
