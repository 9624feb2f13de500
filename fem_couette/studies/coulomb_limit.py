"""``fem-couette coulomb``: the rate-independent companion (fem_couette.coulomb) evaluated for a scene, written
as OUT/coulomb.{json,csv,png}. The model lives in coulomb.py; this module is its study and output."""

from __future__ import annotations

import csv
import io as _io
import time
from pathlib import Path

import numpy as np

from fem_couette._backend import MPI
from fem_couette.analysis import coulomb
from fem_couette.model.scene import Scene, SceneError, _fmt
from fem_couette.output import folders
from fem_couette.studies.sweep import duration

UNITS_COULOMB = ("lengths in R_s; surface_pressure in phi rho_s g R_s; torques in 2 pi mu_s phi rho_s g R_s^4; "
                 "*_torque_ratio = T / (2 pi mu_s P_bottom R_s^3), the FEM's torque_normalised")


def _coulomb_row(coulomb, H: float, p: float, R_o: float) -> dict:
    try:
        return coulomb.scan([H], p, R_o)[0]
    except ValueError:  # neither branch has a minimum at this height (a gap between the folds)
        return {"height_ratio": float(H), "open_surface_radius": None, "open_torque": None,
                "open_torque_ratio": None, "closed_axis_height": None, "closed_torque": None,
                "closed_torque_ratio": None, "selected": None, "precession": None}


COULOMB_FILES = folders.OUTPUTS["coulomb"]


def coulomb_study(scene: Scene, heights: list[float], out, comm=MPI.COMM_WORLD, log=None,
                  force: bool = False) -> dict:
    """The rate-independent narrow-band model (fem_couette.coulomb) for the scene's surface pressure
    p_surface / (phi rho_s g R_s) and outer radius R_o / R_s: coexistence range, switch height, a scan of
    both branches over ``heights`` (H/R_s) and the branch selected at the scene's own height. Writes
    OUT/coulomb.json (all of it), coulomb.csv (the scan rows) and coulomb.png (``out``: a path or an open
    folders.OutputFolder; committed with coulomb.json last, fem_couette.folders); computed on rank 0."""

    m, g = scene.material, scene.geometry
    if g.inner_radius > 0 or g.bottom != "split":
        key, value = (("geometry.inner_radius", _fmt(g.inner_radius)) if g.inner_radius > 0
                      else ("geometry.bottom", repr(g.bottom)))
        raise SceneError(f"{key} = {value}: the Coulomb companion models Jop's cell (a split bottom, no inner "
                         "cylinder; its curves end on the axis), not this one")
    weight = m.volume_fraction * m.grain_density * scene.drive.gravity * g.disc_radius
    if not weight > 0:
        raise SceneError(f"drive.gravity = {_fmt(scene.drive.gravity)}: the Coulomb model measures pressures in "
                         "phi rho_s g R_s and needs gravity")
    p, R_o = scene.physics.surface_pressure / weight, g.outer_radius / g.disc_radius
    H_scene = g.fill_height / g.disc_radius
    study = None
    if comm.rank == 0:
        notes = []
        try:
            low, high = coulomb.coexistence(p, R_o)
            coexistence = {"low": low, "high": high}
        except ValueError as err:
            coexistence = None
            notes.append(f"fold heights not found in H/R_s 0.2-1.5 ({err})")
        switch = None
        if coexistence and coexistence["low"] < coexistence["high"]:
            try:
                switch = coulomb.switch_height(p, R_o, coexistence_range=(coexistence["low"], coexistence["high"]))
            except ValueError as err:
                notes.append(str(err))
        elif coexistence:
            notes.append(f"H_low = {coexistence['low']:.6f} >= H_high = {coexistence['high']:.6f}")
        rows = []
        t0 = time.perf_counter()
        for i, H in enumerate(heights):
            rows.append(_coulomb_row(coulomb, H, p, R_o))
            if log:
                r = rows[-1]
                ends = ", ".join(f"{name} {r[k]:.5f}" for name, k in (("open r_c/R_s", "open_surface_radius"),
                                                                       ("closed z_c/R_s", "closed_axis_height"))
                                 if r[k] is not None)
                eta = (time.perf_counter() - t0) / (i + 1) * (len(heights) - i - 1)
                log(f"{i + 1:>{len(str(len(heights)))}}/{len(heights)} H/R_s {H:.4f}: {ends or 'no minimum'}; "
                    f"selected {r['selected']} | ETA {duration(eta)}")
        study = {"scene": scene.name, "height_ratio": H_scene, "surface_pressure": p, "outer_radius": R_o,
                 "selected": _coulomb_row(coulomb, H_scene, p, R_o)["selected"], "coexistence": coexistence,
                 "switch_height": switch, "note": "; ".join(notes), "units": UNITS_COULOMB,
                 "rows": rows}
    study = comm.bcast(study, root=0)
    with folders.result_folder(out, comm, force=force, names=COULOMB_FILES) as folder:
        stage = folder.stage()
        if comm.rank == 0:
            buffer = _io.StringIO()
            writer = csv.DictWriter(buffer, fieldnames=list(study["rows"][0]), lineterminator="\n")
            writer.writeheader()
            writer.writerows(study["rows"])
            (stage / "coulomb.csv").write_text(buffer.getvalue())
            _coulomb_figure(study, stage / "coulomb.png")
            folders.write_json(stage / "coulomb.json",
                               {**study, "files": folders.describe(stage, ("coulomb.csv", "coulomb.png"))})
        folder.commit(stage, "coulomb.json")
    return study


def _coulomb_figure(study: dict, path: Path) -> None:
    """Band end points (open: r_c on the surface, closed: z_c on the axis) against H/R_s; thick where the
    branch is selected, dashed where it is only metastable; the coexistence range shaded, the switch marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = study["rows"]
    H = np.array([r["height_ratio"] for r in rows])
    selected = np.array([r["selected"] or "" for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for branch, key, colour, label in (("open", "open_surface_radius", "C0", "open: $r_c/R_s$ on the surface"),
                                       ("closed", "closed_axis_height", "C1", "closed: $z_c/R_s$ on the axis")):
        end = np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)
        ax.plot(H, end, color=colour, lw=1, ls="--", label=f"{label}, metastable")
        ax.plot(H, np.where(selected == branch, end, np.nan), color=colour, lw=2.5, label=f"{branch}, selected")
    c = study["coexistence"]
    if c and c["low"] < c["high"]:
        ax.axvspan(c["low"], c["high"], color="0.88", zorder=0,
                   label=f"coexistence {c['low']:.4f}-{c['high']:.4f}")
    if study["switch_height"] is not None:
        ax.axvline(study["switch_height"], color="k", lw=1, label=f"switch $H/R_s$ = {study['switch_height']:.4f}")
    ax.axvline(study["height_ratio"], color="C2", lw=1, ls=":", label=f"scene $H/R_s$ = {study['height_ratio']:.4f}")
    ax.set_xlabel("$H / R_s$")
    ax.set_ylabel("band end point / $R_s$")
    ax.set_title(f"{study['scene']}: Coulomb narrow band, $p$ = {study['surface_pressure']:.3g}, "
                 f"$R_o/R_s$ = {study['outer_radius']:.3g}", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
