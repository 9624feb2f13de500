"""The demos double as regression tests: run each one serial and with mpiexec -n 2 (coarse)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MPIEXEC = Path(sys.executable).parent / "mpiexec"


@pytest.mark.parametrize("processes", [1, 2])
def test_open_band_demo(processes, tmp_path):
    command = [sys.executable, str(ROOT / "demos" / "demo_open_band.py"), "--coarse"]
    if processes > 1:
        command = [str(MPIEXEC), "-n", str(processes), *command]
    (tmp_path / "demos").symlink_to(ROOT / "demos")
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=True)
    lines = done.stdout.splitlines()
    assert lines[0].startswith("H/R_s = 0.500: open")
    centre = float(lines[1].split("r_c/R_s = ")[1].split()[0])
    fenistein = float(lines[1].split("Fenistein: ")[1].split(")")[0])
    assert fenistein == pytest.approx(1 - 0.5**2.5, abs=5e-5)  # printed to 4 decimals
    # the local mu(I) band sits near the experimental scaling, not on it (coarse P1: 0.87 against 0.82)
    assert abs(centre - fenistein) < 0.1
    assert (tmp_path / "runs" / "demo_open_band" / "results.json").exists()


NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _numbers_and_text(output: str) -> tuple[list[float], str]:
    """The numbers of a demo's output, and its text with each number replaced by '#'."""
    return [float(x) for x in NUMBER.findall(output)], NUMBER.sub("#", output)


def test_numbers_and_text_split_round_off():
    assert _numbers_and_text("(r/R_s = 1.8e-18)") == ([1.8e-18], "(r/R_s = #)")
    assert _numbers_and_text("z/R_s = -1.6e-18, 0.7216 and 12 dofs")[0] == [-1.6e-18, 0.7216, 12.0]


def test_two_bands_demo_serial_and_parallel(tmp_path):
    """Between the regimes both bands are found with either guide (the lower one ends on the axis, the upper
    one on the free surface), and mpiexec -n 2 prints the serial numbers: the same text, each number to 1e-6
    (absolute, as printed: a coordinate on the axis is round-off, 1.8e-18 in one run and -1.6e-18 in
    another; an exact comparison of the text failed on another machine)."""
    command = [sys.executable, str(ROOT / "demos" / "demo_two_bands.py"), "--coarse"]
    (tmp_path / "demos").symlink_to(ROOT / "demos")
    runs = [subprocess.run(c, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=True).stdout
            for c in (command, [str(MPIEXEC), "-n", "2", *command])]
    (serial, serial_text), (parallel, parallel_text) = map(_numbers_and_text, runs)
    assert serial_text == parallel_text
    assert parallel == pytest.approx(serial, rel=1e-6, abs=1e-6)
    lines = runs[0].splitlines()
    assert [line.split(":")[0] for line in lines[::3]] == ["expected guide", "computed guide"]
    for head, lower, upper in zip(lines[::3], lines[1::3], lines[2::3]):
        omega_p = float(head.split("omega_p = ")[1].split(",")[0])
        assert "intermediate" in head and 0.03 < omega_p < 0.97
        on_axis = float(lower.split("(r/R_s = ")[1].rstrip(")"))
        assert abs(on_axis) < 1e-9 and 0 < float(lower.split("z/R_s = ")[1].split()[0]) < 0.7
        on_surface = float(upper.split("(z/H = ")[1].rstrip(")"))
        assert on_surface == pytest.approx(1.0, abs=1e-6) and 0 < float(upper.split("r/R_s = ")[1].split()[0]) < 1
    assert (tmp_path / "runs" / "demo_two_bands" / "results.json").exists()
