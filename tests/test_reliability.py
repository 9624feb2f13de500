"""Never lose a user's file, and stop cleanly: every way a run ends, tried as a user would.

Each test runs ``fem-couette`` in a subprocess (real signals at random times, pipes closed early, concurrent
runs, folders holding a user's files) and checks: the exit code, exactly one line on stderr and no traceback,
every file that fem-couette did not write byte for byte as it was, and a result folder that is either
complete (its results.json describes the files beside it, fem_couette.output.folders.consistent) or as it was.

The numbered comments refer to the items of the issue "Never lose a user's file, and stop cleanly".
"""

from __future__ import annotations

import ast
import json
import os
import random
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import toml_document
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fem_couette import cli
from fem_couette.discretisation import sizing
from fem_couette.model.scene import load_scene
from fem_couette.output import folders
from fem_couette.studies import convergence

ROOT = Path(__file__).resolve().parents[1]
MPIEXEC = Path(sys.executable).parent / "mpiexec"
# Python's own SIGINT handler: a test run started in the background (cmd &) ignores SIGINT, and its children
# inherit that; a user's terminal delivers Ctrl-C to a process that handles it. Then the console script's own
# entry (fem_couette.entry.run, as pyproject's fem-couette): fem_couette.cli directly left a Ctrl-C during its
# imports (numpy, 0.5 s into a run on a loaded machine) to Python's traceback, which the console script turns
# into one line.
ENTRY = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
         "sys.argv[0] = 'fem-couette'; from fem_couette.entry import run; run()")

TINY = {"mesh": {"kind": "uniform", "cells": [8, 4]}, "solver": {"degree": 1},
        "physics": {"regularisation_size": 1e-2}}
# about a second of Newton (P2, 2 x 1600 cells, small regularisation): long enough to be hit by a signal
SLOW = {"mesh": {"kind": "uniform", "cells": [40, 20]}, "solver": {"degree": 2},
        "physics": {"regularisation_size": 1e-6}}
FAILING = {"mesh": {"kind": "uniform", "cells": [8, 4]}, "solver": {"degree": 1, "max_iterations": 1, "max_cuts": 0},
           "physics": {"regularisation_size": 1e-3}}
# cli.main's line for a signal that came after the result was complete in its folder (exit 130/143 all the same)
WRITTEN = "after its result was written, complete, to"
USER_FILES = {"scene_notes.txt": b"my notes\n", "state.pvsm": b"<ParaView state/>\n",
              "sub/data.csv": b"1,2,3\n"}


def _command(*args, mpi: int = 0) -> list[str]:
    command = [sys.executable, "-c", ENTRY, *map(str, args)]
    return [str(MPIEXEC), "-n", str(mpi), *command] if mpi else command


def _run(*args, cwd: Path, mpi: int = 0, timeout: float = 300, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(_command(*args, mpi=mpi), cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def _scene(folder: Path, data: dict = TINY, name: str = "scene.toml") -> Path:
    path = folder / name
    path.write_text(toml_document(data))
    return path


def _user_files(folder: Path, files: dict = USER_FILES) -> dict[Path, bytes]:
    written = {}
    for name, data in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        written[path] = data
    return written


def _unchanged(files: dict[Path, bytes]) -> None:
    for path, data in files.items():
        assert path.exists(), f"{path} was removed"
        assert path.read_bytes() == data, f"{path} was changed"


def _one_line(stderr: str, *needles: str) -> str:
    assert "Traceback" not in stderr and "PETSC ERROR" not in stderr and "MPI_Abort" not in stderr, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{stderr}"
    for needle in needles:
        assert needle.lower() in lines[0].lower(), (needle, lines[0])
    return lines[0]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _records_consistent(root: Path, users: dict | tuple = ()) -> int:
    """Every record (results.json, case.json, sweep.json, convergence.json, coulomb.json) under ``root``
    describes, byte for byte, the files beside it (``users``: files of the user's that merely share a name);
    returns how many there are."""
    count = 0
    for name in ("results.json", "case.json", "sweep.json", "convergence.json", "coulomb.json"):
        for record in root.rglob(name):
            if record in users:
                continue
            data = json.loads(record.read_text())
            assert folders.consistent(record.parent, data), f"{record} does not describe the files beside it"
            count += 1
    return count


def _complete(out: Path) -> None:
    assert {"results.json", "solution.xdmf", "solution.h5", "omega.png"} <= {p.name for p in out.iterdir()}
    assert _records_consistent(out) >= 1
    assert not [p for p in out.iterdir() if p.name.startswith(folders.STAGE_PREFIX)]


# ------------------------------------------------------------------------------ 1. data loss: dangerous folders

@pytest.mark.parametrize("command, out", [("solve", "."), ("solve", ""), ("solve", ".."), ("solve", "/"),
                                          *((c, o) for c in ("spinup", "coulomb", "converge", "sweep")
                                            for o in (".", ".."))])
def test_dangerous_out_is_refused(tmp_path, command, out):
    """--out . (also "", a parent of the current folder, /) is refused before any work, whatever the command:
    exit 2, one line, the user's files as they were."""
    work = tmp_path / "work"
    work.mkdir()
    scene = _scene(work)
    user = _user_files(work)
    user[scene] = scene.read_bytes()
    extra = ["--vary", "geometry.fill_height=0.05,0.06"] if command == "sweep" else []
    done = _run(command, scene.name, "--out", out, "--quiet", *extra, cwd=work)
    assert done.returncode == cli.EXIT_INPUT == 2, done.stderr
    _one_line(done.stderr, "--out")
    _unchanged(user)
    assert sorted(p.name for p in work.iterdir()) == ["scene.toml", "scene_notes.txt", "state.pvsm", "sub"]


def test_home_is_refused(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    user = _user_files(home)
    scene = _scene(tmp_path)
    done = _run("solve", scene, "--out", home, cwd=tmp_path,
                env={"HOME": str(home), "FEM_COUETTE_JIT_CACHE": folders_jit_cache()})
    assert done.returncode == 2
    _one_line(done.stderr, "home folder")
    _unchanged(user)


def folders_jit_cache() -> str:
    from fem_couette._backend import JIT_OPTIONS

    return JIT_OPTIONS["cache_dir"]


def test_out_dot_with_force_writes_beside_the_users_files(tmp_path):
    """--force into the current folder: fem-couette's files are added, nothing of the user's is touched."""
    scene = _scene(tmp_path)
    user = _user_files(tmp_path)
    user[scene] = scene.read_bytes()
    done = _run("solve", scene.name, "--out", ".", "--force", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    _unchanged(user)
    _complete(tmp_path)


def test_existing_result_folder_keeps_the_users_files(tmp_path):
    """A run into its own earlier folder replaces its own files only: a ParaView state file, notes and a
    sub-folder put there by the user stay byte for byte."""
    scene = _scene(tmp_path)
    out = tmp_path / "out"
    assert _run("solve", scene, "--out", out, "--quiet", cwd=tmp_path).returncode == 0
    user = _user_files(out)
    first = json.loads((out / "results.json").read_text())
    done = _run("solve", scene, "--out", out, "--quiet", "--set", "geometry.fill_height=0.05", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    _unchanged(user)
    _complete(out)
    second = json.loads((out / "results.json").read_text())
    assert second["scene"]["geometry"]["fill_height"] == 0.05 != first["scene"]["geometry"]["fill_height"]


def test_folder_of_foreign_files_is_refused_and_never_overwritten(tmp_path):
    """A folder without fem-couette's marker that holds files is refused (exit 2) unless --force; with --force
    the results go beside the user's files, and a user's file of one of fem-couette's names (results.json)
    is refused before the solve, with or without --force."""
    scene = _scene(tmp_path)
    out = tmp_path / "theirs"
    out.mkdir()
    user = _user_files(out)
    done = _run("solve", scene, "--out", out, cwd=tmp_path)
    assert done.returncode == 2
    _one_line(done.stderr, "did not write", "--force")
    _unchanged(user)
    assert not (out / folders.MARKER).exists()
    done = _run("solve", scene, "--out", out, "--force", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    _unchanged(user)
    _complete(out)

    clash = tmp_path / "clash"
    clash.mkdir()
    user = _user_files(clash, {"results.json": b'{"mine": true}\n', "notes.txt": b"keep\n"})
    for extra in ([], ["--force"]):
        t0 = time.monotonic()
        done = _run("solve", _scene(tmp_path, SLOW, "slow.toml"), "--out", clash, *extra, cwd=tmp_path)
        assert done.returncode == 2
        _one_line(done.stderr, "results.json")
        _unchanged(user)
        assert sorted(p.name for p in clash.iterdir()) == ["notes.txt", "results.json"]
        assert time.monotonic() - t0 < 60  # refused before the solve


# ------------------------------------------------------------------------------ 2. reproduce never writes paper/

def test_reproduce_defaults_to_a_folder_under_runs(tmp_path, monkeypatch, capsys):
    """reproduce --quick without --out writes runs/reproduce_quick (never the committed paper/)."""
    from fem_couette.studies import reproduce

    seen = {}

    def fake_run(folder, quick, processes, log):
        seen["path"], seen["quick"] = folder.path, quick
        return {"transition": {"0.16": {"L0": {"centre": 0.7, "width": 0.01}}}}

    monkeypatch.setattr(reproduce, "run", fake_run)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").mkdir()
    (tmp_path / "paper" / "REPORT.md").write_text("committed\n")
    assert cli.main(["reproduce", "--quick", "--quiet"]) == 0
    assert seen == {"path": tmp_path / "runs" / "reproduce_quick", "quick": True}
    assert (tmp_path / "paper" / "REPORT.md").read_text() == "committed\n"
    assert cli.main(["reproduce", "--quiet"]) == 0
    assert seen["path"] == tmp_path / "runs" / "reproduce"


def test_committed_paper_folder_is_fem_couettes():
    """paper/ carries fem-couette's marker (listing what reproduce wrote), so that `reproduce --out paper`
    regenerates it on purpose, and every file it lists exists."""
    marker = folders.read_marker(ROOT / "paper")
    assert marker is not None
    listed = [f for f in marker["files"] if not f.endswith("/")]
    assert "REPORT.md" in listed and "reproduction.json" in listed and "sweeps/" in marker["files"]
    assert all((ROOT / "paper" / f).is_file() for f in listed)


# ------------------------------------------------------------------------------ 3, 4. signals and pipes

def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _signal_at(command: list[str], cwd: Path, signum: int, delay: float) -> tuple[int, str, str]:
    process = subprocess.Popen(command, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)
    process.send_signal(signum)
    try:
        stdout, stderr = process.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail(f"{command[:6]} hung after signal {signum} at {delay:.2f} s")
    return process.returncode, stdout, stderr


@pytest.mark.parametrize("command", ["solve", "spinup", "converge"])
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_ends_with_one_line(tmp_path, command, signum):
    """Ctrl-C or SIGTERM at a random time (start-up, mesh, Newton or output): exit 130/143 and one line, or
    (when it came too late) a complete result; the earlier result in DIR is untouched or replaced whole."""
    scene = _scene(tmp_path, SLOW)
    out = tmp_path / "out"
    assert _run("solve", _scene(tmp_path, TINY, "tiny.toml"), "--out", out, "--quiet", cwd=tmp_path,
                ).returncode == 0
    if command != "solve":
        out = tmp_path / f"out_{command}"
    before = _snapshot(out) if out.exists() else None
    extra = {"converge": ["--degrees", "1", "--levels", "2"],
             "spinup": ["--set", "spinup.end_time=1e9", "--set", "spinup.steady_tolerance=1e-12"]}.get(command, [])
    delay = random.Random(f"{command}{signum}").uniform(1.0, 4.0)
    code, _, stderr = _signal_at(_command(command, scene, "--out", out, "--quiet", *extra), tmp_path, signum, delay)
    if code == 0:  # the run finished first
        assert stderr == ""
        return
    assert code == 128 + signum, stderr
    _one_line(stderr, "interrupted" if signum == signal.SIGINT else "terminated", signal.Signals(signum).name)
    if WRITTEN in stderr:  # the signal came after the result was committed, before the last checkpoint
        _complete(out)
    elif before is not None:
        assert _snapshot(out) == before, stderr
    else:
        assert not out.exists(), stderr
    assert not list(tmp_path.rglob(f"{folders.STAGE_PREFIX}*"))


def test_a_signal_as_the_result_is_moved_in_reports_it_written(tmp_path, monkeypatch, capsys, ctrl_c):
    """A Ctrl-C that comes while the result's files are moved into --out (here: as the last one has moved) is
    delivered once the folder records the result as its own: exit 130, the one line says the result was
    written, complete, and it is. It used to be raised between the moves and that record, and the line said
    the folder held what it held before, beside a complete result."""
    out = tmp_path / "out"
    moved = folders.commit

    def commit_then_signal(*args, **kwargs):
        names = moved(*args, **kwargs)
        signal.raise_signal(signal.SIGINT)
        return names

    monkeypatch.setattr(folders, "commit", commit_then_signal)
    code = cli.main(["solve", str(_scene(tmp_path)), "--out", str(out), "--quiet"])
    stderr = capsys.readouterr().err
    assert code == 130, stderr
    _one_line(stderr, "interrupted", WRITTEN, "SIGINT")
    _complete(out)


def test_signal_during_reproduce_is_one_line(tmp_path):
    done_at = random.Random(7).uniform(3.0, 6.0)
    code, _, stderr = _signal_at(_command("reproduce", "--quick", "--out", tmp_path / "rep", "--quiet"), tmp_path,
                                 signal.SIGINT, done_at)
    assert code == 130, stderr
    _one_line(stderr, "interrupted", "SIGINT")
    assert not (tmp_path / "rep" / "reproduction.json").exists()


def test_closed_pipe_is_quiet(tmp_path):
    """`fem-couette show SCENE | head -2` and a solve whose reader went away: no banner, no traceback; the
    solve still writes its result and exits 0. Also on a Gmsh mesh, whose initialisation had reset SIGPIPE:
    that solve was killed (exit 141) at its first progress line."""
    scene = _scene(tmp_path)
    graded = [ROOT / "demos" / "scenes" / "paper_open.toml", "--set", "solver.tolerances={}", "--out",
              tmp_path / "piped_graded"]
    for args in (["show", scene], ["solve", scene, "--out", tmp_path / "piped"], ["solve", *graded]):
        process = subprocess.Popen(_command(*args), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        process.stdout.close()  # the reader is gone before the first line
        stderr = process.stderr.read().decode()
        assert process.wait(timeout=300) == 0, stderr
        assert stderr == ""
    _complete(tmp_path / "piped")
    _complete(tmp_path / "piped_graded")
    shell = subprocess.run(f"{shlex.join(map(str, _command('show', scene)))} | head -2", shell=True, cwd=tmp_path,
                           capture_output=True, text=True, timeout=300, executable="/bin/bash")
    assert shell.stderr == "" and len(shell.stdout.splitlines()) == 2


def test_sigterm_to_a_parallel_sweep(tmp_path):
    """SIGTERM to `sweep --processes 2`: exit 143, one line (no PETSc crash banner, no leaked semaphores),
    both workers gone, every stored case complete and the tables listing exactly those."""
    scene = _scene(tmp_path, {**SLOW, "mesh": {"kind": "uniform", "cells": [24, 12]}})
    out = tmp_path / "sweep"
    process = subprocess.Popen(_command("sweep", scene, "--vary", "geometry.fill_height=0.03:0.09:0.005",
                                        "--processes", "2", "--out", out), cwd=tmp_path, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while len(_children(process.pid)) < 2 or not list((out / "cases").glob("[0-9a-f]*")):
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.05)
    workers = _children(process.pid)
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == cli.EXIT_TERMINATED == 143, (stdout[-2000:], stderr)
    line = _one_line(stderr, "terminated", "SIGTERM", "resume")
    assert "semaphore" not in stderr
    deadline = time.monotonic() + 10  # multiprocessing's resource tracker ends once its pipe from us closes
    while [pid for pid in workers if _alive(pid)] and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = {pid: Path(f"/proc/{pid}/cmdline").read_bytes() for pid in workers if _alive(pid)}
    assert not alive, alive
    stored = sorted(p.name for p in (out / "cases").iterdir())
    assert all(not name.startswith(".") for name in stored)
    assert f"{len(stored)} of 13 cases" in line
    table = json.loads((out / "sweep.json").read_text())
    assert sorted(row["key"] for row in table["rows"]) == stored
    _records_consistent(out)


# ------------------------------------------------------------------------------ 5. PETSc options

@pytest.mark.parametrize("options, needles", [
    (["-snes_monitr"], ["-snes_monitr", "unknown"]),
    (["-snes_frobnicate", "3"], ["-snes_frobnicate", "unknown"]),
    (["--petsc=-ksp_monitr"], ["-ksp_monitr"]),
    (["-snes_linesearch_type", "bogus"], ["-snes_linesearch_type bogus", "value"]),
    (["-snes_max_it", "abc"], ["-snes_max_it abc"]),
])
def test_bad_petsc_option_is_named(tmp_path, options, needles):
    scene = _scene(tmp_path)
    out = tmp_path / "out"
    done = _run("solve", scene, "--out", out, "--quiet", *options, cwd=tmp_path)
    assert done.returncode == 2
    line = _one_line(done.stderr, *needles)
    assert "pc_factor_mat_solver_type" not in line  # not the list of fem-couette's own options
    assert not out.exists()


def test_good_petsc_options_are_used(tmp_path):
    done = _run("solve", _scene(tmp_path), "--out", tmp_path / "out", "--quiet", "-snes_monitor",
                "-snes_linesearch_type", "l2", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "SNES Function norm" in done.stdout and done.stderr == ""


# ------------------------------------------------------------------------------ 6. leftovers of killed runs

def test_leftovers_of_killed_runs_are_removed(tmp_path):
    """A SIGKILL leaves a staging folder inside DIR (and fem-couette 0.1.0 left .DIR.partial-* beside it):
    the next run into DIR removes both, and nothing else."""
    scene = _scene(tmp_path)
    out = tmp_path / "out"
    # killed once it holds DIR: a fixed delay raced the run's end as the process got faster
    process = subprocess.Popen(_command("solve", _scene(tmp_path, SLOW, "slow.toml"), "--out", out, "--quiet"),
                               cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_locked(out, process)
    process.kill()
    assert process.wait(timeout=120) == -signal.SIGKILL
    out.mkdir(exist_ok=True)
    (out / folders.MARKER).write_text(json.dumps({"files": []}))
    (out / f"{folders.STAGE_PREFIX}999999-0123abcd").mkdir()
    (out / f"{folders.STAGE_PREFIX}999999-0123abcd" / "results.json").write_text("{ half")
    (out / f".results.json{folders.TMP_TAG}999999-0123abcd").write_text("{ half")
    legacy = tmp_path / ".out.partial-deadbeef"
    legacy.mkdir()
    (legacy / "results.json").write_text("{ half")
    user = _user_files(out, {"notes.txt": b"mine\n", ".hidden.partial-notours": b"mine too\n"})
    assert _run("solve", scene, "--out", out, "--quiet", cwd=tmp_path).returncode == 0
    _unchanged(user)
    assert not legacy.exists()
    assert sorted(p.name for p in out.iterdir()) == sorted([".fem-couette.json", ".hidden.partial-notours",
                                                            "notes.txt", "omega.npz", "omega.png", "results.json",
                                                            "solution.h5", "solution.xdmf"])
    _complete(out)
    # a run killed before its first commit in a folder it created leaves a staging folder and no marker yet
    fresh = tmp_path / "fresh"
    (fresh / f"{folders.STAGE_PREFIX}999999-0123abcd").mkdir(parents=True)
    done = _run("solve", scene, "--out", fresh, "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    _complete(fresh)


# ------------------------------------------------------------------------------ 7. one run per folder

def _wait_locked(folder: Path, process: subprocess.Popen, timeout: float = 240) -> None:
    """Until the run holds its lock on ``folder`` (read from /proc/locks: taking a lock here, even a shared
    one for a moment, could make the run itself find its folder busy)."""
    deadline = time.monotonic() + timeout
    while not (folder.is_dir() and folders._lock_holder(folder) == process.pid):
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.02)


def test_second_run_into_a_busy_folder_is_refused(tmp_path):
    """While a sweep works in DIR, a solve and the same sweep into DIR are refused: exit 2, one line naming
    DIR and the first run's pid; the first run finishes undisturbed.

    The first run is held with SIGSTOP once it has its lock (a stopped process keeps its locks), so the test
    does not race it: CI once saw the first sweep finish while the second run was still starting."""
    scene = _scene(tmp_path, {**SLOW, "mesh": {"kind": "uniform", "cells": [24, 12]}})
    out = tmp_path / "busy"
    sweep_args = ["sweep", scene, "--vary", "geometry.fill_height=0.03:0.09:0.02", "--out", out, "--quiet"]
    first = subprocess.Popen(_command(*sweep_args), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    _wait_locked(out, first)
    os.kill(first.pid, signal.SIGSTOP)
    try:
        for args in (sweep_args, ["solve", scene, "--out", out, "--quiet"]):
            done = _run(*args, cwd=tmp_path)
            assert first.poll() is None
            assert done.returncode == 2, done.stderr
            _one_line(done.stderr, str(out), f"pid {first.pid}")
    finally:
        os.kill(first.pid, signal.SIGCONT)
    stdout, stderr = first.communicate(timeout=300)
    assert first.returncode == 0, stderr
    assert len(json.loads((out / "sweep.json").read_text())["rows"]) == 4
    _records_consistent(out)


# ------------------------------------------------------------------------------ 8. default folder names

def test_default_folder_names_the_resolved_scene(tmp_path):
    """Without --out, a --set lands in a folder of its own: runs/<name>-<hash of the resolved scene>."""
    scene = _scene(tmp_path, name="tiny.toml")
    first = _run("solve", scene, "--quiet", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    (folder,) = (tmp_path / "runs").iterdir()
    assert re.fullmatch(r"tiny-[0-9a-f]{8}", folder.name)
    before = _snapshot(folder)
    second = _run("solve", scene, "--quiet", "--set", "geometry.fill_height=0.05", cwd=tmp_path)
    assert second.returncode == 0, second.stderr
    assert len(list((tmp_path / "runs").iterdir())) == 2
    assert _snapshot(folder) == before
    again = _run("solve", scene, "--quiet", cwd=tmp_path)  # the same scene: the same folder, replaced
    assert again.returncode == 0 and len(list((tmp_path / "runs").iterdir())) == 2
    assert str(folder) in again.stdout  # --quiet still prints the one-line result


# ------------------------------------------------------------------------------ 9. errors once under MPI

@pytest.mark.skipif(not MPIEXEC.exists(), reason="the venv has no mpiexec (the mpich wheel provides it)")
@pytest.mark.parametrize("case", ["bad-scene", "bad-out", "no-convergence", "bad-option"])
def test_errors_print_once_under_mpiexec(tmp_path, case):
    scene = _scene(tmp_path, FAILING if case == "no-convergence" else TINY)
    args = {"bad-scene": ["--set", "geometry.fill_height=-1"], "bad-out": ["--out", "."],
            "bad-option": ["-snes_monitr"]}.get(case, [])
    if "--out" not in args:
        args += ["--out", tmp_path / "out"]
    done = _run("solve", scene, "--quiet", *args, cwd=tmp_path, mpi=2)
    assert done.returncode == (3 if case == "no-convergence" else 2), done.stderr
    _one_line(done.stderr)


@pytest.mark.skipif(not MPIEXEC.exists(), reason="the venv has no mpiexec (the mpich wheel provides it)")
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_under_mpiexec_stops_every_rank_together(tmp_path, signum):
    """mpiexec passes a signal on to every rank, each at its own point of the run; raised there, one rank
    unwound while the other waited in a collective for ever (a hang at 100 % CPU). Now it is raised at the
    next point that all ranks pass together: one line (mpiexec's own notice goes to stdout), exit 130/143,
    within the timeout, and nothing written."""
    scene = _scene(tmp_path, SLOW)
    out = tmp_path / "out"
    delay = random.Random(f"mpi{signum}").uniform(2.0, 5.0)
    code, _, stderr = _signal_at(_command("solve", scene, "--out", out, "--quiet", mpi=2), tmp_path, signum, delay)
    if code == 0:
        assert stderr == ""
        _complete(out)
        return
    assert code == 128 + signum, stderr
    _one_line(stderr, signal.Signals(signum).name)
    if WRITTEN in stderr:  # the signal came after the result was committed, before the last checkpoint
        _complete(out)
    else:
        assert not out.exists(), stderr


# ------------------------------------------------------------------------------ 10. size of a run

@pytest.mark.parametrize("scene_file", ["paper_open", "paper_transition", "paper_closed"])
@pytest.mark.parametrize("finer", [0.5, 1, 4])
def test_size_estimate_is_close_to_the_mesh(scene_file, finer):
    """sizing.estimate against Gmsh's graded mesh of each paper scene, sizes x 2 to / 4: within 25 %."""
    from fem_couette._backend import MPI
    from fem_couette.discretisation.mesh import build_mesh
    from fem_couette.model.scene import scale_mesh_sizes

    scene = scale_mesh_sizes(load_scene(ROOT / "demos" / "scenes" / f"{scene_file}.toml"), 1 / finer)
    cells = build_mesh(scene, MPI.COMM_SELF).mesh.topology.index_map(2).size_global
    estimate = sizing.estimate(scene)
    assert 0.75 < estimate.cells / cells < 1.25, (cells, estimate)
    assert estimate.dofs == pytest.approx(2 * estimate.cells, rel=1e-3)  # P2: vertices + edges


def test_far_outside_the_physics_is_refused(tmp_path):
    """fill_height = 100 R_s: refused at once with the numbers and the key; --force would run it."""
    scene = _scene(tmp_path)
    t0 = time.monotonic()
    done = _run("solve", scene, "--set", "geometry.fill_height=9.0", "--out", tmp_path / "out", cwd=tmp_path)
    assert done.returncode == 2 and time.monotonic() - t0 < 30
    _one_line(done.stderr, "geometry.fill_height", "H/R_s = 100", "--force")
    assert not (tmp_path / "out").exists()
    big = load_scene(None, {"mesh.size": 0.2, "mesh.band_size": 0.2, "mesh.surface_size": 0.2})
    assert sizing.estimate(big).dofs > 3e6 and "mesh.size" in sizing.refusal(big)  # beyond the machine
    assert sizing.refusal(load_scene(ROOT / "demos" / "scenes" / "paper_closed.toml")) is None


def test_picture_of_a_tall_section_is_bounded(tmp_path):
    """--force on a tall scene: the picture stays within 1200 x 3800 pixels."""
    from fem_couette.analysis.qoi import PICTURE_SAMPLES
    from fem_couette.output import plots

    scene = load_scene(None, {"geometry.fill_height": 9.0})
    import numpy as np

    r = np.linspace(0, scene.geometry.outer_radius, 20)
    z = np.linspace(0, scene.geometry.fill_height, PICTURE_SAMPLES + 1)
    field = np.zeros((len(z), len(r)))
    path = plots.omega_map(r, z, field, scene, tmp_path / "omega.png")
    from matplotlib.image import imread

    height, width = imread(path).shape[:2]
    assert width <= 1200 and height <= 1200 * plots.MAX_ASPECT + 200


# ------------------------------------------------------------------------------ 11. spin-up not steady

def test_spinup_not_steady_exits_3(tmp_path):
    scene = _scene(tmp_path)
    out = tmp_path / "out"
    done = _run("spinup", scene, "--out", out, "--quiet", "--set", "spinup.end_time=0.01", cwd=tmp_path)
    assert done.returncode == cli.EXIT_CONVERGENCE == 3, done.stderr
    _one_line(done.stderr, "not steady", "spinup.end_time")
    record = json.loads((out / "results.json").read_text())
    assert record["converged"] is False and record["spinup"]["steady"] is False
    _records_consistent(out)


# ------------------------------------------------------------------------------ 12. converge reports

def test_richardson_ignores_a_quantity_the_finest_solve_lacks():
    assert convergence.richardson([1.70278, None])["extrapolated"] is None
    assert convergence.richardson([None, 1.0, 1.1])["error_finest"] == pytest.approx(0.1)
    rich = convergence.richardson([1.0, None, 1.2, 1.1, 1.05])
    assert rich["asymptotic"] and rich["order"] == pytest.approx(1.0)


def test_converge_reports_only_what_the_finest_solve_has(tmp_path):
    """converge --degrees 1 --levels 2 on paper_transition: the coarse P1 level has an axis band above the
    fill height, the finest none; no quantity is printed with '+- nan'."""
    done = _run("converge", ROOT / "demos" / "scenes" / "paper_transition.toml", "--degrees", "1", "--levels", "2",
                "--out", tmp_path / "conv", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "nan" not in done.stdout
    study = json.loads((tmp_path / "conv" / "convergence.json").read_text())
    rows = [r for r in study["rows"] if r["method"] == "h"]
    for name, ref in study["reference"].items():
        if rows[-1][name] is None:
            assert ref["value"] is None, name
            assert f"{name}: not found on the finest mesh" in done.stdout
        else:
            assert ref["value"] is not None
    _records_consistent(tmp_path / "conv")


# ------------------------------------------------------------------------------ 14. one writer

def test_only_the_folders_module_replaces_or_removes_files():
    """Every os.replace, os.rename, unlink, rmdir and rmtree of the package is in fem_couette/folders.py (one
    tested rule), except the removal of the empty folders that a commit leaves in a staging folder."""
    offenders = []
    for path in sorted((ROOT / "fem_couette").glob("*.py")):
        if path.name == "folders.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("replace", "rename", "unlink", "rmtree", "rmdir",
                                                                  "remove", "removedirs"):
                base = node.value
                if isinstance(base, ast.Name) and base.id in ("os", "shutil") or node.attr in (
                        "unlink", "rmtree", "rmdir", "rename", "removedirs"):
                    offenders.append(f"{path.name}:{node.lineno} {node.attr}")
    assert not offenders, offenders


# ------------------------------------------------------------------------------ the invariant, by hypothesis

OUT_CHOICES = ("own", "new", "nested-new", "foreign", "cwd")
ENDINGS = ("done", "SIGINT", "SIGTERM", "SIGKILL")


def _run_step(tmp: Path, scene: str, out: str, force: bool, ending: str, delay: float) -> tuple[int, str]:
    target = {"own": "own", "new": f"new_{random.random():.9f}", "nested-new": "a/b/c", "foreign": "foreign",
              "cwd": "."}[out]
    command = _command("solve", scene, "--out", target, "--quiet", *(["--force"] if force else []))
    if ending == "done":
        done = subprocess.run(command, cwd=tmp, capture_output=True, text=True, timeout=300)
        return done.returncode, done.stderr
    code, _, stderr = _signal_at(command, tmp, getattr(signal, ending), delay)
    return code, stderr


@settings(max_examples=int(os.environ.get("FEM_COUETTE_RELIABILITY_EXAMPLES", "6")), deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(steps=st.lists(st.tuples(st.sampled_from(["tiny.toml", "slow.toml", "failing.toml"]),
                                st.sampled_from(OUT_CHOICES), st.booleans(), st.sampled_from(ENDINGS),
                                st.floats(0.5, 4.0)), min_size=1, max_size=3))
def test_no_foreign_file_is_ever_touched(tmp_path_factory, steps):
    """Random sequences of runs (good, slow, failing scenes), --out choices (its own earlier folder, a new one,
    a nested new one, a folder of someone else's, the current folder; with or without --force) and endings
    (done, SIGINT, SIGTERM, SIGKILL at a random time). After every run: no file that fem-couette did not write
    is changed or removed; every results.json on disk describes, byte for byte, the files beside it; each
    ending has its exit code and, but for SIGKILL, one line at most on stderr."""
    tmp = tmp_path_factory.mktemp("invariant")
    for name, data in (("tiny.toml", TINY), ("slow.toml", SLOW), ("failing.toml", FAILING)):
        _scene(tmp, data, name)
    user = _user_files(tmp)
    user.update(_user_files(tmp / "foreign", {"notes.txt": b"theirs\n", "results.json": b'{"theirs": 1}\n'}))
    user.update({p: p.read_bytes() for p in tmp.glob("*.toml")})
    assert _run("solve", "tiny.toml", "--out", "own", "--quiet", cwd=tmp).returncode == 0
    user.update(_user_files(tmp / "own", {"state.pvsm": b"<state/>\n"}))
    for scene, out, force, ending, delay in steps:
        code, stderr = _run_step(tmp, scene, out, force, ending, delay)
        _unchanged(user)
        _records_consistent(tmp, user)
        if ending == "SIGKILL":
            assert code in (0, 2, 3, -signal.SIGKILL), (code, stderr)
            continue
        assert len(stderr.splitlines()) <= 1 and "Traceback" not in stderr, stderr
        if code != 0:
            assert stderr.startswith("fem-couette: "), stderr
        allowed = {0, 2, 3} | ({128 + getattr(signal, ending)} if ending != "done" else set())
        assert code in allowed, (scene, out, force, ending, code, stderr)
        if out in ("cwd", "foreign") and not force:
            assert code == 2 or code == 128 + getattr(signal, ending, 0), stderr


COMPILE_ONE_KERNEL = """
from fem_couette._backend import JIT_OPTIONS, MPI, dolfinx, ufl
mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, 2, 2)
V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
dolfinx.fem.form(ufl.exp(ufl.SpatialCoordinate(mesh)[0]) * u * v * ufl.dx, jit_options=JIT_OPTIONS)
print("compiled")
"""


def test_a_run_killed_while_compiling_does_not_break_the_next(tmp_path):
    """A compile killed before it finished leaves its C file without FFCx's .c.cached sign (simulated here:
    both removed after a compile, the C file kept). The next run compiling that kernel must not wait for it and
    fail ("JIT compilation timed out"): under fem_couette._jit_cache's lock the file is known to be a killed
    run's, and is set aside as .c.failed, never deleted."""
    env = {**os.environ, "FEM_COUETTE_JIT_CACHE": str(tmp_path / "jit")}
    first = subprocess.run([sys.executable, "-c", COMPILE_ONE_KERNEL], env=env, capture_output=True, text=True,
                           timeout=300)
    assert first.returncode == 0 and "compiled" in first.stdout, first.stderr
    sources = sorted((tmp_path / "jit").glob("libffcx_forms_*.c"))
    assert len(sources) == 1
    source = sources[0]
    for done in (source.with_suffix(".c.cached"), *source.parent.glob(source.stem + "*.so")):
        done.unlink()
    again = subprocess.run([sys.executable, "-c", COMPILE_ONE_KERNEL], env=env, capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0 and "compiled" in again.stdout, again.stderr
    assert source.with_suffix(".c.cached").exists() and source.with_suffix(".c.failed").exists()
