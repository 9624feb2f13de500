"""The demos double as tests: each is imported and run (coarse), and ends in its own asserts against an
independent reference (its ``check``); two of them also run under mpiexec -n 2, which must give the serial
numbers (compared with tolerances in their results.json, never as printed text: a coordinate on the axis is
round-off, 1.8e-18 in one run and -1.6e-18 in another)."""

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEMOS = ROOT / "demos"
MPIEXEC = Path(sys.executable).parent / "mpiexec"


def _demo(name: str):
    spec = importlib.util.spec_from_file_location(name, DEMOS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # defines main() and check(); nothing runs on import
    return module


@pytest.mark.parametrize("name", ["demo_open_band", "demo_two_bands", "demo_sweep", "demo_spinup", "demo_coulomb",
                                  "demo_convergence", "demo_error_bars"])
def test_demo(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a demo runs from any folder
    demo = _demo(name)
    result = demo.main(coarse=True)
    demo.check(result)


def test_demos_use_only_the_public_api():
    for path in DEMOS.glob("demo_*.py"):
        text = path.read_text()
        assert "_backend" not in text and "import dolfinx" not in text, path.name
        assert text.startswith("# %% [markdown]"), f"{path.name} is not a literate (jupytext percent) script"


def _leaves(tree, prefix=""):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _leaves(v, f"{prefix}{k}.")
    else:
        yield prefix.rstrip("."), tree


@pytest.mark.skipif(not MPIEXEC.exists(), reason="the venv has no mpiexec (the mpich wheel provides it)")
@pytest.mark.parametrize("name", ["demo_open_band", "demo_two_bands"])
def test_demo_in_parallel_equals_serial(name, tmp_path):
    """python demos/NAME.py --coarse, serial and with mpiexec -n 2, from another folder: both pass their own
    checks, and their quantities agree to 1e-6 (relative; 1e-9 absolute for values at zero)."""
    records = []
    for processes in (1, 2):
        work = tmp_path / f"n{processes}"
        work.mkdir()
        command = [sys.executable, str(DEMOS / f"{name}.py"), "--coarse"]
        if processes > 1:
            command = [str(MPIEXEC), "-n", str(processes), *command]
        done = subprocess.run(command, cwd=work, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
        records.append(json.loads(next((work / "runs").glob("*/results.json")).read_text()))
    serial, parallel = records
    assert parallel["mpi_processes"] == 2
    for (key, a), (_, b) in zip(_leaves(serial["quantities"]), _leaves(parallel["quantities"])):
        if isinstance(a, float):
            assert math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9), (key, a, b)
        else:
            assert a == b, key
