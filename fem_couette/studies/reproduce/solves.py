"""The single solves of the report (the paper's three scenes, the R_s scaling, the causes at the transition
centre) and the rate-independent Coulomb companion."""

from __future__ import annotations

import math

import numpy as np

from fem_couette.analysis import coulomb
from fem_couette.analysis.qoi import picture_grid
from fem_couette.discretisation.sampling import grid
from fem_couette.model.scene import Scene, replace
from fem_couette.solvers.steady import solve
from fem_couette.studies.convergence import refined
from fem_couette.studies.reproduce.plan import FIG2D_HEIGHTS, PAPER, Plan, height_of, scaled


def single_solves(base: Scene, plan: Plan, results: dict, log=None) -> dict:
    """Fig. 2a-c maps, the scaling claim, and the causes tested at the transition centre."""

    out = {"maps": [], "scaling": {}, "causes": {}}
    rate_unit = math.sqrt(base.drive.gravity / base.material.grain_diameter)
    map_scene = refined(base, plan.map_level)
    for _label, ratio in (("open", PAPER["open_case"]), ("transition", PAPER["transition_case"]),
                         ("closed", PAPER["closed_case"])):
        sol = solve(replace(map_scene, **{"geometry.fill_height": height_of(base, ratio)}))
        r, z, f = picture_grid(sol.omega, sol.scene)
        out["maps"].append({"label": f"H = {ratio * 180:g} d (H/R_s = {ratio:.3f}): {sol.qoi['regime']}, "
                                     f"omega_p = {sol.qoi['precession']:.3f}",
                            "r": (r / base.geometry.disc_radius).tolist(), "z": (z / base.geometry.disc_radius).tolist(),
                            "field": f.tolist(), "contours": list(sol.qoi["band_contours"].values()),
                            "rate_unit": rate_unit, "precession": sol.qoi["precession"], "regime": sol.qoi["regime"],
                            "height_ratio": ratio})
    # Scaling: lengths / R_s and Omega_0 / R_s^(1/2) leave the model without the centripetal term invariant
    rr, zz = np.linspace(0, 1.5, 61), np.linspace(0, 0.5, 21)
    for rate, centripetal in ((0.16, False), (3.2, True)):
        sols = [solve(scaled(base, factor, rate, centripetal)) for factor in (1.0, 2.0)]
        fields = [grid(s.omega, rr * s.scene.geometry.disc_radius, zz * s.scene.geometry.disc_radius)
                  / s.scene.drive.disc_angular_velocity for s in sols]
        q = [s.qoi for s in sols]
        out["scaling"][f"Omega_0 = {rate:g} rad/s, centripetal {'on' if centripetal else 'off'}"] = {
            "max |Omega/Omega_0 difference|": float(np.nanmax(np.abs(fields[0] - fields[1]))),
            "surface centre R_s=180d, 360d": [x["surface_band"]["centre/R_s"] for x in q],
            "surface width R_s=180d, 360d": [x["surface_band"]["width/R_s"] for x in q],
            "torque ratio R_s=180d, 360d": [x["torque"]["normalised"] for x in q],
            "rate": f"{rate:g}"}
    # Causes, at our transition centre (0.16 rad/s)
    centre = results["transition"]["0.16"][f"L{max(plan.levels)}"]["centre"]
    if centre is not None:
        at = replace(base, **{"geometry.fill_height": height_of(base, centre)})
        cases = {"as in the sweeps (eps 1e-4 Omega_0, R_o 1.5 R_s, phi 0.6)": {},
                 "regularisation eps = 1e-5 Omega_0": {"physics.regularisation_size": 1e-5},
                 "outer radius R_o = 1.25 R_s": {"geometry.outer_radius": 1.25 * base.geometry.disc_radius},
                 "volume fraction phi = 0.62": {"material.volume_fraction": 0.62},
                 "mesh h/2": None,
                 "paper grid (uniform P1 72 x 72)": {"mesh.kind": "uniform", "mesh.cells": [72, 72], "solver.degree": 1}}
        for label, changes in cases.items():
            scene = refined(at, 1) if changes is None else replace(at, **changes)
            out["causes"][label] = solve(scene).qoi["precession"]
        out["causes_height"] = centre
    return out


def coulomb_companion(base: Scene, plan: Plan) -> dict:
    """The Coulomb model's switch, coexistence, bands and the limits the report compares with."""
    g = base.geometry
    p = base.physics.surface_pressure / (base.material.volume_fraction * base.material.grain_density
                                         * base.drive.gravity * g.disc_radius)
    ro = g.outer_radius / g.disc_radius
    low, high = coulomb.coexistence(p, ro)
    switch = coulomb.switch_height(p, ro, coexistence_range=(low, high))
    bands = []
    for h in FIG2D_HEIGHTS:
        band = coulomb.selected(h, p, ro)
        bands.append({"height_ratio": h, "branch": band.branch, "r": band.r.tolist(), "z": band.z.tolist(),
                      "end": band.end})
    half = coulomb.open_band(0.5, p, ro)
    return {"coexistence": [low, high], "switch_height": switch, "bands": bands,
            "open_0.5": {"surface_centre": half.end, "torque_ratio": half.torque_ratio,
                         "surface_centre_error": half.end_error,
                         "torque_ratio_error": half.torque_error / (0.5 + p)}}
