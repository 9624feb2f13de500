"""The paper scenes' default answer (issue 19): `fem-couette solve` on a shipped scene, nothing set, lands within
the accuracy its tolerances ask for, against the committed converged references of benchmarks/default_answer
(graded P2 down to every mesh size / 8, on the former default's mesh family, so that reference and default do
not share their mesh noise); and the open regime pays nothing for it: its first mesh meets the tolerances."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCES = ROOT / "benchmarks" / "default_answer"
sys.path.insert(0, str(ROOT / "benchmarks"))
from default_answer import best_reference  # noqa: E402  (the benchmark's own choice of reference value)


def _default_solve(name: str, out: Path) -> dict:
    done = subprocess.run([sys.executable, "-m", "fem_couette", "solve", str(ROOT / "demos" / "scenes" / f"{name}.toml"),
                           "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    return json.loads((out / "results.json").read_text())


def _check(record: dict, name: str) -> None:
    levels = json.loads((REFERENCES / f"reference_{name}.json").read_text())["levels"]
    tolerances = record["scene"]["solver"]["tolerances"]
    assert set(tolerances) == {"precession", "surface_centre", "axis_centre"}
    for quantity, tolerance in tolerances.items():
        bar = record["error_bars"][quantity]
        reference, reference_error = best_reference(levels, quantity)
        if bar["value"] is None or reference is None or reference < 0:  # no such band here
            continue
        assert bar["error"] <= tolerance, quantity  # what --tolerance promises
        assert abs(bar["value"] - reference) <= tolerance + reference_error, (quantity, bar["value"], reference)


def test_the_open_paper_scene_meets_its_tolerances_on_its_first_mesh(tmp_path):
    record = _default_solve("paper_open", tmp_path / "out")
    assert record["quantities"]["regime"] == "open"
    assert record["tolerance_steps"] == 1  # the open regime pays nothing for the tolerances
    _check(record, "paper_open")


def test_the_transition_paper_scene_is_within_its_tolerances_of_the_converged_answer(tmp_path):
    """H/R_s = 0.703: open in the converged answer, omega_p ~ 3e-4, with a bar over 1e-2 on the first mesh."""
    record = _default_solve("paper_transition", tmp_path / "out")
    _check(record, "paper_transition")


def test_paper_closed_is_within_its_tolerances_of_the_converged_answer(tmp_path):
    """The two-band regime: the first mesh's bars exceed the tolerances, so it is refined (once, about 15 s since
    a step is at most 2 times finer; it took 74 s, and was marked slow, with steps of 4)."""
    record = _default_solve("paper_closed", tmp_path / "out")
    assert record["quantities"]["regime"] == "intermediate" and record["tolerance_steps"] > 1
    _check(record, "paper_closed")
