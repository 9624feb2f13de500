"""The non-local fluidity model against the local mu(I) law and the experiments' laws: the cases behind
paper/NONLOCAL.md.

    python benchmarks/nonlocal_study.py [--processes N]   # solve what is missing -> benchmarks/nonlocal_study/
    python benchmarks/nonlocal_study.py --report          # paper/NONLOCAL.md and its figures from the cases

Resumable: every case is written on its own (benchmarks/nonlocal_study/CASE.json, atomically) as soon as it is
solved, converged or not; a rerun solves only the cases that are missing. A case is a scene (Jop's cell from
demos/scenes/paper_open.toml, or Fenistein's from demos/scenes/fenistein2004.toml), one rheology and one mesh.

Meshes: P1 on graded meshes with cells of about a grain where the band runs ("h = 1": mesh.band_size 1,
size 4, surface 1.5, disc edge 0.5 grain diameters; "h = x" scales all four by x). Centripetal pressure off
(not yet available with the non-local model). Regularisation and smoothing at the scene's defaults.
"""

from __future__ import annotations

import json
import platform
import signal
import sys
import time
from pathlib import Path

import resumable  # benchmarks/resumable.py

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CASES_DIR = HERE / "nonlocal_study"
JOP, FENISTEIN = ROOT / "demos/scenes/paper_open.toml", ROOT / "demos/scenes/fenistein2004.toml"
# paper_open.toml's mesh when these cases were solved (before benchmarks/default_answer), so that a rerun of a
# missing case solves what the stored ones solved (the built-in defaults: fenistein2004.toml unchanged by it)
FORMER_MESH = {"mesh.disc_edge_size": 0.5, "mesh.band_guide": "expected", "solver.tolerances": {}}


def _load(path, changes: dict):
    """The case's scene, as its stored result was solved: FORMER_MESH, and the fluidity of Omega's own degree
    (every stored case predates the default of one degree below under P2 Omega, solvers.fluidity)."""
    import fem_couette
    from fem_couette.model.scene import replace

    scene = fem_couette.load_scene(ROOT / path, {**FORMER_MESH, **changes})
    if "solver.fluidity_degree" in changes:
        return scene
    return replace(scene, **{"solver.fluidity_degree": scene.solver.degree})


R_S_JOP = 0.09
SIZES = {"size": 4.0, "band_size": 1.0, "surface_size": 1.5, "disc_edge_size": 0.5}
# cells of h everywhere (h / 2 at the disc edge): the wide non-local zone lies in cells of h, not 4 h
UNIFORM_SIZES = {"size": 1.0, "band_size": 1.0, "surface_size": 1.0, "disc_edge_size": 0.5}
RATES = (0.0016, 0.005, 0.016, 0.05, 0.16)  # rad/s: two decades below 0.16
MESHES = (2.0, 1.4, 1.0, 0.7, 0.5)  # h, for the mesh-objectivity group
OBJECTIVITY_P1, OBJECTIVITY_P2 = (2.0, 1.4, 1.0, 0.7, 0.5), (2.0, 1.4, 1.0, 0.7)  # h, uniform cells, d = 1 mm
HEIGHTS_JOP = (0.3, 0.4, 0.5, 0.6)  # H/R_s, open below the transition
HEIGHTS_FENISTEIN_MM = (10, 20, 30, 40)
GRAINS_MM = (0.35, 0.5, 0.7, 1.0)
TRANSITION = (0.6, 0.7, 0.8, 0.9)  # H/R_s at 0.16 and 3.2 rad/s
TRANSITION_FINE = (0.65, 0.75)  # H/R_s at 0.16 rad/s, halving the spacing where omega_p rises
CENTRIPETAL_HEIGHTS = (0.6, 0.7)  # H/R_s at 3.2 rad/s, with and without the centripetal pressure


DEFAULT_LIMIT_S = 240  # wall-clock limit of a solve on a default mesh
# paper_open.toml's mesh and fluidity degree as shipped today (FORMER_MESH undone), its centripetal pressure on
SHIPPED = {"mesh.disc_edge_size": 0.05, "mesh.band_guide": "computed", "solver.fluidity_degree": 0,
           "physics.centripetal_pressure": True, "solver.error_bars": False}
SHIPPED_RATES = (0.005, 0.5, 1.0, 3.2)  # rad/s
SHIPPED_HEIGHTS = (0.4, 0.6, 0.8)  # H/R_s: open, two-band, closed at 0.16 rad/s
PAPER_SCENES = ("paper_open", "paper_transition", "paper_closed")


def case(group: str, cell: str, rheology: str, h: float | None = 1.0, degree: int = 1, uniform: bool = False,
         **changes) -> dict:
    """A case: its name (the cache file's), the scene file and the changes to it; h = None: the scene's own
    mesh and degree (a default solve); ``uniform``: cells of h everywhere (UNIFORM_SIZES), else SIZES."""
    scene = {"jop": JOP, "fenistein": FENISTEIN}.get(cell) or ROOT / f"demos/scenes/{cell}.toml"
    over = {"physics.centripetal_pressure": False, "material.rheology": rheology, **changes}
    if h is not None:
        sizes = UNIFORM_SIZES if uniform else SIZES
        over.update({"solver.degree": degree, **{f"mesh.{k}": v * h for k, v in sizes.items()}})
    if cell == "jop":  # explicit, so that the same case has one name in every group
        changes = {"geometry.fill_height": 0.5 * R_S_JOP, "drive.disc_angular_velocity": 0.16, **changes}
        over.update(changes)
    parts = [cell, rheology, "default" if h is None else ("u" if uniform else "h") + f"{h:g}"
             + ("" if degree == 1 else f"_P{degree}")] + [
        f"{k.split('.')[-1]}{v}" if isinstance(v, str) else f"{k.split('.')[-1]}{v:g}"
        for k, v in sorted(changes.items())]
    return {"name": "_".join(parts), "group": group, "cell": cell, "rheology": rheology, "h": h,
            "scene": str(scene.relative_to(ROOT)), "changes": over}


def cases() -> list[dict]:
    out = []
    for rheology in ("nonlocal", "local"):
        for rate in RATES:  # rate independence, on two meshes for the error bars
            for h in (1.0, 0.7):
                out.append(case("rate", "jop", rheology, h, **{"drive.disc_angular_velocity": rate}))
        for h in MESHES:  # mesh objectivity at a slow drive
            out.append(case("mesh", "jop", rheology, h, **{"drive.disc_angular_velocity": 0.016}))
        for ratio in HEIGHTS_JOP:
            out.append(case("height_jop", "jop", rheology, 1.0, **{"geometry.fill_height": ratio * R_S_JOP}))
        for mm in HEIGHTS_FENISTEIN_MM:
            out.append(case("height_fenistein", "fenistein", rheology, 1.0, **{"geometry.fill_height": mm * 1e-3}))
        for mm in GRAINS_MM:  # fixed H/R_s = 0.5; sizes in grain diameters, so the mesh follows d
            out.append(case("grain", "jop", rheology, 1.0, **{"material.grain_diameter": mm * 1e-3}))
        for rate in (0.16, 3.2):
            for ratio in TRANSITION:
                out.append(case("transition", "jop", rheology, 1.0, **{"geometry.fill_height": ratio * R_S_JOP,
                                                                       "drive.disc_angular_velocity": rate}))
    for rheology in ("nonlocal", "local"):
        for ratio in TRANSITION_FINE:
            out.append(case("transition", "jop", rheology, 1.0, **{"geometry.fill_height": ratio * R_S_JOP,
                                                                   "drive.disc_angular_velocity": 0.16}))
    # hard cases of the non-local model (the local law's are benchmarks/hard_cases); 0.5 rad/s lies between the
    # drives that start from their own local flow and 3.2 (solvers.fluidity.FAST_FACTOR)
    for rate in (1e-3, 0.5, 3.2):
        out.append(case("hard", "jop", "nonlocal", 1.0, **{"drive.disc_angular_velocity": rate}))
    for ratio in (0.39, 0.84):
        out.append(case("hard", "jop", "nonlocal", 1.0, **{"geometry.fill_height": ratio * R_S_JOP}))
    for amplitude in (0.1, 1.0):
        out.append(case("hard", "jop", "nonlocal", 1.0, **{"material.nonlocal_amplitude": amplitude}))
    # d = 0.1 mm: cells of a grain would be 25 x those of d = 0.5 mm; here 5 d (what a user might try)
    out.append(case("hard", "jop", "nonlocal", 5.0, **{"material.grain_diameter": 0.1e-3}))
    out.append(case("hard", "jop", "nonlocal", 1.0, **{"material.grain_diameter": 2e-3}))
    # hard cases as a user meets them: paper_open as shipped (P2 graded, 0.05 d at the disc's edge, the computed band
    # guide, g one degree below Omega, the centripetal pressure on), non-local, at other drives and heights
    for rate in SHIPPED_RATES:
        for ratio in SHIPPED_HEIGHTS:
            out.append(case("hard_shipped", "paper_open", "nonlocal", None, **SHIPPED, **{
                "drive.disc_angular_velocity": rate, "geometry.fill_height": ratio * R_S_JOP}))
    for name in PAPER_SCENES:  # cost on the default meshes (P2, graded), from rest
        for rheology in ("nonlocal", "local"):
            out.append(case("default", name, rheology, None))
    for rate in (0.0016, 0.16):  # what the regularisation and the smoothing change (section 1)
        for eps in (1e-2, 1e-3):
            out.append(case("regularisation", "jop", "nonlocal", 1.0, **{"drive.disc_angular_velocity": rate,
                                                                         "physics.regularisation_size": eps}))
        for delta in (2.0,):
            out.append(case("regularisation", "jop", "nonlocal", 1.0, **{"drive.disc_angular_velocity": rate,
                                                                         "physics.fluidity_smoothing": delta}))
    # Henann & Kamrin's surcharge at the free surface, 0.1 phi rho_s g d, where P -> 0 would make g_loc and
    # eta vanish: mesh objectivity and rate with it
    surcharge = 0.1 * 0.6 * 2450.0 * 9.81 * 0.5e-3
    for rheology in ("nonlocal", "local"):
        for h in MESHES:
            out.append(case("surcharge_mesh", "jop", rheology, h, **{"drive.disc_angular_velocity": 0.016,
                                                                    "physics.surface_pressure": surcharge}))
        for rate in (0.0016, 0.16):
            out.append(case("surcharge_rate", "jop", rheology, 1.0, **{"drive.disc_angular_velocity": rate,
                                                                       "physics.surface_pressure": surcharge}))
    for h in (2.0, 1.4, 1.0):  # P2: the fluidity's tails (xi ~ d where mu << mu_s) resolved better per cell
        out.append(case("mesh_p2", "jop", "nonlocal", h, degree=2, **{"drive.disc_angular_velocity": 0.016}))
    # mesh objectivity with the whole zone resolved: d = 1 mm (R_s = 90 d, Henann & Kamrin's grain), cells of h
    # everywhere; P1 and P2 (each field's degree), both models
    for degree, meshes in ((1, OBJECTIVITY_P1), (2, OBJECTIVITY_P2)):
        for rheology in ("nonlocal", "local"):
            for h in meshes:
                out.append(case(f"objectivity_p{degree}", "jop", rheology, h, degree=degree, uniform=True,
                                **{"drive.disc_angular_velocity": 0.016, "material.grain_diameter": 1e-3}))
    # rate independence on those converged meshes (P2, h = 2 and 1.4 d: W changes by 0.4 % between them)
    for rheology in ("nonlocal", "local"):
        for rate in RATES:
            for h in (2.0, 1.4):
                out.append(case("rate_converged", "jop", rheology, h, degree=2, uniform=True,
                                **{"drive.disc_angular_velocity": rate, "material.grain_diameter": 1e-3}))
    # the paper's centripetal pressure at the fast drive, where it matters (Froude Omega_0^2 R_s / g = 0.094):
    # each case with it and without it (the latter the transition group's)
    for rheology in ("nonlocal", "local"):
        for ratio in CENTRIPETAL_HEIGHTS:
            for centripetal in (True, False):
                extra = {"physics.centripetal_pressure": True} if centripetal else {}
                out.append(case("centripetal", "jop", rheology, 1.0, **{"geometry.fill_height": ratio * R_S_JOP,
                                                                        "drive.disc_angular_velocity": 3.2, **extra}))
    unique = {}  # a case of several groups is solved once; "groups" lists them all
    for c in out:
        unique.setdefault(c["name"], {**c, "groups": []})["groups"].append(c["group"])
    return list(unique.values())


def solve_case(spec: dict) -> dict:
    """One case as a record: the quantities, the cost (and, non-local, its local start's), or the diagnosis."""
    import fem_couette
    from fem_couette.errors import ConvergenceError
    from fem_couette.solvers import fluidity

    row = {**spec, "converged": False}
    if spec["rheology"] == "nonlocal":  # how the non-local cases are solved (rows without it: the continuations)
        row["path"] = "pseudo-transient" if fluidity.PSEUDO_TRANSIENT else "continuations"
    if spec["group"] == "default":  # the non-local model on 3 d cells may crawl: a wall-clock limit
        def stop(signum, frame):
            # as a Ctrl-C: fem-couette holds it during a Newton solve and raises it when SNES returns (an
            # exception raised inside PETSc's callbacks would be taken for a failed solve and recovered from)
            signal.raise_signal(signal.SIGINT)

        signal.signal(signal.SIGALRM, stop)
        signal.alarm(DEFAULT_LIMIT_S)
    t0 = time.perf_counter()
    try:
        scene = _load(spec["scene"], spec["changes"])
        initial = None
        # mesh sequencing (its time included): h < 0.7 from the h = 0.7 solve of the same case; non-local P2 at
        # h = 1 and 0.7 from the next coarser uniform mesh, in a chain from h = 1.4 (from rest the smoothing's
        # continuation stalled on both, at delta = 5e-4, after 1350 and 2200 s)
        h = spec["h"]
        chain = [0.7] if h is not None and h < 0.7 else []
        if spec["group"] == "objectivity_p2" and spec["rheology"] == "nonlocal" and h in (1.0, 0.7):
            chain = [1.4, 1.0][: 1 if h == 1.0 else 2]
        for start in chain:
            coarse = {k: (v * start / h if k.startswith("mesh.") else v) for k, v in spec["changes"].items()}
            initial = fem_couette.solve(_load(spec["scene"], coarse), initial=initial)
        if spec["group"] == "rate_converged" and spec["rheology"] == "nonlocal" and \
                spec["changes"]["drive.disc_angular_velocity"] == 0.16:
            # from the 0.05 rad/s solution (a drive continuation, solvers.fluidity.warm_start): from rest the
            # smoothing's continuation failed on these P2 meshes at 0.16 rad/s (delta = 2.4e-2 on h = 2)
            slower = {**spec["changes"], "drive.disc_angular_velocity": 0.05}
            initial = fem_couette.solve(_load(spec["scene"], slower))
        sol = fem_couette.solve(scene, initial=initial)
    except ConvergenceError as err:
        row.update(wall_s=time.perf_counter() - t0, diagnosis=str(err))
        return row
    except KeyboardInterrupt:
        if spec["group"] != "default":
            raise
        row.update(wall_s=time.perf_counter() - t0, diagnosis=f"not converged after {DEFAULT_LIMIT_S} s (stopped)")
        return row
    except Exception as err:  # noqa: BLE001 - a study records every failure as a row, whatever it is
        row.update(wall_s=time.perf_counter() - t0, diagnosis=f"{type(err).__name__}: {err}")
        return row
    finally:
        signal.alarm(0)
    q = sol.quantities
    row.update(converged=True, wall_s=time.perf_counter() - t0, dofs=sol.dofs,
               newton_iterations=sol.continuation.iterations, stages=len(sol.continuation.stages),
               # of those, pseudo-time steps (solvers.pseudo_transient; rows without the key predate it)
               pseudo_transient_steps=sum(s.iterations for s in sol.continuation.stages
                                          if s.method == "pseudo-transient"),
               regime=q.regime, precession=q.precession, surface_centre=q.surface_centre,
               surface_width=q.surface_width, axis_centre=q.axis_centre, torque=q.torque,
               height_ratio=q.height_ratio, grain_diameter=scene.material.grain_diameter,
               disc_radius=scene.geometry.disc_radius, rate=max(abs(scene.drive.disc_angular_velocity),
                                                                abs(scene.drive.ring_angular_velocity)),
               local=sol.qoi.get("local"), fluidity=sol.qoi.get("fluidity"),
               centripetal_solves=sol.fixed_point_iterations)
    return row


def run_and_store(spec: dict) -> str:
    row, _ = resumable.store(CASES_DIR, spec["name"], lambda: solve_case(spec))
    return f"{spec['name']}: {'converged' if row['converged'] else 'FAILED'} in {row['wall_s']:.0f} s"


def missing() -> list[dict]:
    return resumable.missing(cases(), CASES_DIR)


def load() -> list[dict]:
    """The stored cases of today's list, each with the groups that today's list gives it."""
    out = []
    for spec in cases():
        path = CASES_DIR / f"{spec['name']}.json"
        if path.exists():
            out.append({**json.loads(path.read_text()), "groups": spec["groups"]})
    return out


def main() -> None:
    if "--report" in sys.argv:
        from nonlocal_report import write_report  # benchmarks/nonlocal_report.py

        write_report(load(), {"python": sys.version.split()[0], "platform": platform.platform()})
        return
    processes = int(sys.argv[sys.argv.index("--processes") + 1]) if "--processes" in sys.argv else 1
    todo = missing()
    # the costliest (finest mesh, smallest grains) first, so that two processes end together
    # (cells ~ H / (h d)^2, times 4 for P2; the key was inverted before, cheapest first)
    todo.sort(reverse=True, key=lambda c: c["changes"].get("geometry.fill_height", 0.045) * (
        1 + 3 * (c["changes"].get("solver.degree", 2) == 2)) / (
        (c["h"] or 3.0) * c["changes"].get("material.grain_diameter", 5e-4) * 2e3) ** 2)
    CASES_DIR.mkdir(exist_ok=True)
    resumable.run(todo, run_and_store, processes)


if __name__ == "__main__":
    main()
