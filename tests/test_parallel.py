"""mpiexec -n 2 gives the serial quantities of interest, and their error bars, to 1e-8 relative."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import COARSE

MPIEXEC = Path(sys.executable).parent / "mpiexec"


def _cli(out: Path, processes: int, scene: str, extra: list[str]) -> dict:
    sets = [f"--set={k}={v}" for k, v in COARSE.items()] + [f"--set={e}" for e in extra]
    command = [sys.executable, "-m", "fem_couette", "solve", scene, "--out", str(out), "--quiet", *sets]
    if processes > 1:
        command = [str(MPIEXEC), "-n", str(processes), *command]
    subprocess.run(command, check=True, timeout=600)
    return json.loads((out / "results.json").read_text())


def _leaves(tree, prefix=""):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _leaves(v, f"{prefix}{k}.")
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _leaves(v, f"{prefix}{i}.")
    else:
        yield prefix.rstrip("."), tree


@pytest.mark.skipif(not MPIEXEC.exists(), reason="the venv has no mpiexec (the mpich wheel provides it)")
@pytest.mark.parametrize("scene, extra", [
    ("demos/scenes/paper_open.toml", []),
    ("demos/scenes/paper_transition.toml", ["solver.degree=2", "geometry.fill_height=0.0756"]),
    ("demos/scenes/paper_open.toml", ["mesh.band_guide=computed", "mesh.guide_coarsening=1.5"]),
    ("demos/scenes/paper_open.toml", ["solver.error_estimate=enriched"]),
])
def test_two_processes_match_serial(tmp_path, scene, extra):
    serial = _cli(tmp_path / "serial", 1, scene, extra)
    parallel = _cli(tmp_path / "parallel", 2, scene, extra)
    assert parallel["mpi_processes"] == 2
    assert parallel["dofs"] == serial["dofs"]
    assert parallel["newton_iterations"]["per_stage"] == serial["newton_iterations"]["per_stage"]
    guides = [{k: v for k, v in (run["band_guide"] or {}).items() if k != "wall_s"} for run in (serial, parallel)]
    assert guides[0] == guides[1] and (guides[0] != {}) == (serial["scene"]["mesh"]["band_guide"] == "computed")
    s, p = dict(_leaves(serial["qoi"])), dict(_leaves(parallel["qoi"]))
    assert s.keys() == p.keys()
    compared = 0
    for key, value in s.items():
        if isinstance(value, float):
            scale = max(abs(value), 1e-12 if "contours" not in key else 1.0)
            assert abs(p[key] - value) <= 1e-8 * scale, (key, value, p[key])
            compared += 1
        else:
            assert p[key] == value, key
    assert compared > 10
    # the error bars: differences of quantities that agree to 1e-8 relative, so to 1e-8 of the quantity (the
    # algebraic part is at round-off on both)
    bars = [run["error_bars"] for run in (serial, parallel)]
    assert bars[0]["coarse_dofs"] == bars[1]["coarse_dofs"]
    for name in ("precession", "surface_centre", "surface_width", "axis_centre", "torque"):
        a, b = bars[0][name], bars[1][name]
        assert (a["error"] is None) == (b["error"] is None) and a["method"] == b["method"], name
        if a["error"] is not None:
            scale = max(abs(a["value"]), 1e-12)
            for part in ("discretisation", "regularisation", "algebraic", "error"):
                assert abs(a[part] - b[part]) <= 2e-8 * scale, (name, part, a[part], b[part])
    assert (tmp_path / "parallel" / "solution.xdmf").exists() and (tmp_path / "parallel" / "omega.png").exists()
