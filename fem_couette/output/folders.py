"""Output folders: the one rule by which fem-couette writes results, and the only code that replaces or
removes files.

The rule
--------
1. fem-couette writes into an output folder only files of its own names, each one through a temporary in the
   same folder and an atomic ``os.replace``. It never replaces or removes a file that it did not write.
2. A folder is fem-couette's when it holds the marker ``.fem-couette.json``, which lists the files that
   fem-couette wrote there. fem-couette writes the marker when it creates the folder or first writes into it.
3. Refused with one line (:class:`OutputFolderError`; the command line's exit code 2), unless ``force``:
   the current folder, a parent of it, the home folder, ``/``, and an existing folder that is not empty and
   has no marker (it holds somebody else's files). Refused always: an empty path, a file where the folder
   should be, and a file of one of the run's own names that fem-couette did not write (``force`` never
   replaces anybody's file).
4. A result is committed as a whole. Its files are first written into a staging folder inside the output
   folder (``.fem-couette-stage-PID-HEX``). Then the previous record (e.g. results.json) is removed, each
   file is moved into place, and the new record is moved in last. The record lists every file of its result
   with its size and SHA-256 (:func:`describe`), so a record on disk always describes the files beside it.
   Ctrl-C and SIGTERM wait for a commit to finish (milliseconds). A SIGKILL during one leaves no record: the
   folder then reads as incomplete, never as a mix.
5. One run per folder: a run holds an exclusive lock (``flock``) on the folder while it works. A second run
   is refused with the pid of the first.
6. Leftovers of a killed run (staging folders, ``.NAME.fem-couette-tmp-*`` files) are removed by the next run
   into the folder. That run holds the lock, so no live run can own them. The same goes for the
   ``.NAME.partial-*`` / ``.NAME.old-*`` folders of fem-couette 0.1.0, which wrote whole folders.

Every ``os.replace``, ``unlink`` and ``rmtree`` of the package is in this module, but one: fem_couette._jit_cache
renames (never deletes) the C file a killed compile left in fem-couette's own kernel cache, while it holds
that cache's lock.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import math
import os
import re
import shutil
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np  # only here: the command line imports this module before anything heavy

from fem_couette._version import __version__
from fem_couette.interrupts import checkpoint, interrupt_deferred

MARKER = ".fem-couette.json"
STAGE_PREFIX = ".fem-couette-stage-"
TMP_TAG = ".fem-couette-tmp-"
# fem-couette 0.1.0 wrote whole folders through hidden siblings .NAME.partial-XXXXXXXX and .NAME.old-XXXXXXXX.
LEGACY = re.compile(r"^\.(?P<name>.+)\.(partial|old)-[0-9a-f]{8}$")


# The files (and folders) each command writes at the top of its output folder, its record last.
OUTPUTS = {
    "solve": ("solution.xdmf", "solution.h5", "omega.png", "omega.npz", "results.json"),
    "spinup": ("spinup.xdmf", "spinup.h5", "history.csv", "solution.xdmf", "solution.h5", "omega.png",
               "results.json"),
    "converge": ("convergence.csv", "convergence.png", "adapted_meshes.png", "convergence.json"),
    "coulomb": ("coulomb.csv", "coulomb.png", "coulomb.json"),
    "sweep": ("sweep.csv", "sweep.xdmf", "cases", "sweep.json"),
    "reproduce": ("REPORT.md", "figures", "sweeps", "reproduction.json"),
}


class OutputFolderError(ValueError):
    """An output folder that fem-couette refuses to write into (bad input: exit code 2)."""


class FolderBusy(OutputFolderError):
    """Another run holds the folder."""


# ------------------------------------------------------------------------------------------- files


def _json_default(value):

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {value!r}")


def json_text(data) -> str:
    """JSON with NaN and infinities as null (JSON has neither), NumPy scalars as numbers."""
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v
    return json.dumps(clean(data), indent=2, default=_json_default) + "\n"


def write_json(path: Path, data) -> None:
    """``data`` as JSON at ``path`` (a file in a staging folder, or through :func:`write_atomic`)."""
    Path(path).write_text(json_text(data))


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write one file through a temporary beside it and ``os.replace``: a reader sees the old file or the new
    one, whole. The temporary is removed on any error, interrupts included."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}{TMP_TAG}{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
        with interrupt_deferred():
            os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def digest(path: Path) -> str:
    """The SHA-256 of a file, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def describe(folder: Path, names: Iterable[str]) -> dict:
    """{name: {"bytes", "sha256"}} of the files of a result: the record's proof that it belongs to them."""
    folder = Path(folder)
    return {name: {"bytes": (folder / name).stat().st_size, "sha256": digest(folder / name)}
            for name in sorted(names) if (folder / name).is_file()}


def consistent(folder: Path, record: dict) -> bool:
    """Whether the files a record lists are beside it, byte for byte."""
    files = record.get("files")
    if not isinstance(files, dict):
        return False
    try:
        return all((Path(folder) / name).stat().st_size == meta["bytes"] and digest(Path(folder) / name)
                   == meta["sha256"] for name, meta in files.items())
    except (OSError, KeyError, TypeError):
        return False


def _files(folder: Path) -> list[str]:
    """Relative paths of the files under ``folder``."""
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*") if p.is_file())


def commit(stage: Path, target: Path, record: str, owned: Callable[[str], bool]) -> list[str]:
    """Move every file of ``stage`` into ``target`` (same file system), the ``record`` file last; returns the
    relative paths moved.

    The previous record goes first, so that ``target`` never holds a record beside files of another result;
    after the moves, the files that the previous record listed and the new result lacks are removed (they
    were fem-couette's: an earlier converge's adapted_meshes.png must not pass for this one's). A file in
    ``target`` is replaced or removed only where ``owned(relative path)`` says fem-couette wrote it; a staged
    file that would replace another is refused with OutputFolderError before anything moves. Ctrl-C and
    SIGTERM wait until the moves are done. ``stage`` is removed (it is empty by then)."""
    stage, target = Path(stage), Path(target)
    names = _files(stage)
    if record not in names:
        raise ValueError(f"commit: the staged result has no {record}")
    foreign = [n for n in names if (target / n).exists() and not owned(n)]
    if foreign:
        raise OutputFolderError(f"{target / foreign[0]} exists and was not written by fem-couette; move it away "
                                "(fem-couette never replaces a file it did not write)")
    previous = []
    with contextlib.suppress(OSError, ValueError, AttributeError):
        if owned(record):
            previous = list(json.loads((target / record).read_text()).get("files", {}))
    with interrupt_deferred():
        (target / record).unlink(missing_ok=True)
        for name in [n for n in names if n != record] + [record]:
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / name, target / name)
        for name in previous:
            if isinstance(name, str) and name not in names and owned(name) and ".." not in Path(name).parts:
                (target / name).unlink(missing_ok=True)
        shutil.rmtree(stage, ignore_errors=True)  # only empty folders are left in it
    return names


def place(stage: Path, target: Path, record: str, owned: Callable[[str], bool]) -> None:
    """Put a staged folder at ``target``: renamed whole where ``target`` does not exist yet (one atomic
    step), else committed into it file by file (:func:`commit`)."""
    try:
        with interrupt_deferred():
            os.rename(stage, target)
        return
    except OSError as err:
        if err.errno not in (errno.EEXIST, errno.ENOTEMPTY, errno.EISDIR, errno.ENOTDIR):
            raise
    commit(stage, target, record, owned)


def new_stage(parent: Path) -> Path:
    """A fresh staging folder inside ``parent``, named for the process that owns it."""
    stage = Path(parent) / f"{STAGE_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    stage.mkdir()
    return stage


def remove_stage(stage: Path) -> None:
    """Remove a staging folder of this run (never anything else: the name is checked)."""
    stage = Path(stage)
    if stage.name.startswith(STAGE_PREFIX):
        shutil.rmtree(stage, ignore_errors=True)


def _looks_like_output(folder: Path) -> bool:
    """A legacy temporary folder holds only fem-couette's own kinds of files."""
    allowed = {".json", ".h5", ".xdmf", ".png", ".pdf", ".csv", ".npz", ".md"}
    return folder.is_dir() and not folder.is_symlink() and all(
        p.suffix in allowed or p.is_dir() for p in folder.rglob("*"))


def _leftover(name: str) -> bool:
    """A name that only fem-couette's staging folders and temporaries have."""
    return name.startswith(STAGE_PREFIX) or name.startswith(".") and TMP_TAG in name


def remove_leftovers(folder: Path) -> list[str]:
    """Remove what killed runs left in ``folder``: staging folders, temporaries of atomic writes, and
    fem-couette 0.1.0's ``.NAME.partial-*``/``.NAME.old-*`` folders. Call only while holding the folder's lock
    (a sweep's workers have not started yet): nothing of a live run is touched then. Returns the names."""
    removed = []
    with contextlib.suppress(FileNotFoundError):
        for entry in os.scandir(folder):
            path = Path(entry.path)
            if entry.name.startswith(STAGE_PREFIX) and entry.is_dir(follow_symlinks=False):
                shutil.rmtree(path, ignore_errors=True)
            elif TMP_TAG in entry.name and entry.name.startswith(".") and entry.is_file(follow_symlinks=False):
                path.unlink(missing_ok=True)
            elif LEGACY.match(entry.name) and _looks_like_output(path):
                shutil.rmtree(path, ignore_errors=True)
            elif LEGACY.match(entry.name) and entry.is_file(follow_symlinks=False) and path.suffix in (
                    ".json", ".csv", ".xdmf"):  # 0.1.0's table temporaries: .sweep.json.partial-XXXXXXXX
                path.unlink(missing_ok=True)
            else:
                continue
            removed.append(entry.name)
    return removed


# ----------------------------------------------------------------------------------- the folder rule


def dangerous(path: Path) -> str | None:
    """Why writing into ``path`` could mix results with a user's files (None: it could not)."""
    path = Path(os.path.realpath(path))
    cwd = Path(os.path.realpath(os.getcwd()))
    home = Path(os.path.realpath(Path.home()))
    if path == Path(path.anchor):
        return "it is the root folder"
    if path == cwd:
        return "it is the current folder"
    if path in cwd.parents:
        return "it is a parent of the current folder"
    if path == home:
        return "it is the home folder"
    return None


def read_marker(folder: Path) -> dict | None:
    """The marker of fem-couette in ``folder`` (its list of files), or None."""
    try:
        marker = json.loads((Path(folder) / MARKER).read_text())
    except (OSError, ValueError):
        return None
    return marker if isinstance(marker, dict) and isinstance(marker.get("files"), list) else None


def _write_marker(folder: Path, files: Iterable[str]) -> None:

    write_atomic(Path(folder) / MARKER, json_text({
        "written_by": "fem-couette", "version": __version__,
        "about": "fem-couette replaces only the files listed here; every other file in this folder is left alone",
        "files": sorted(set(files))}))


def _lock_holder(folder: Path) -> int | None:
    """The pid that holds an flock on ``folder`` (Linux /proc/locks), or None if it cannot be told."""
    try:
        st = os.stat(folder)
        device = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        for line in Path("/proc/locks").read_text().splitlines():
            fields = line.split()
            if "FLOCK" in fields and device in fields:
                return int(fields[fields.index(device) - 1])
    except (OSError, ValueError, IndexError):
        return None
    return None


class OutputFolder:
    """A folder that a run writes results into under the rule of this module (collective under MPI: rank 0
    checks, creates, locks and moves; every rank gets the same paths and the same errors).

    ``names``: the top-level files (or folders) this run will write, checked before any work so that a
    collision with a user's file is refused before the solve and not after it. ``force``: write into a
    dangerous folder or one with files of others (their files are still never touched).
    """

    def __init__(self, path, comm=None, force: bool = False, names: Iterable[str] = ()):
        text = os.fspath(path)
        if not text.strip():
            raise OutputFolderError(f"--out {text!r}: an empty path (give a folder name)")
        self.path = Path(os.path.abspath(text))
        self.comm = comm
        self.force = force
        self.names = tuple(names)
        self.created: list[Path] = []  # folders this run created, outermost last
        self.files: set[str] = set()  # the files fem-couette wrote here (the marker's list)
        self.stages: list[Path] = []
        self.committed = False
        self._fd: int | None = None

    # collective helpers
    def _rank(self) -> int:
        return 0 if self.comm is None else self.comm.rank

    def _collective(self, action):
        """Run ``action`` on rank 0; every rank returns its value or raises its error."""
        value, error = None, None
        if self._rank() == 0:
            try:
                value = action()
            except Exception as err:  # noqa: BLE001 - raised on every rank below
                error = err
        if self.comm is not None and self.comm.size > 1:
            value, error = self.comm.bcast((value, error), root=0)
        if error is not None:
            raise error
        return value

    # opening and closing
    def open(self) -> OutputFolder:
        """Check, create and lock the folder (collective); raises OutputFolderError with one line."""
        self._collective(self._open)
        return self

    def check(self) -> OutputFolder:
        """The refusals of :meth:`open` that need no lock and write nothing, on the calling rank alone: cheap
        enough to run before anything heavy is imported."""
        self._refusals()
        if self.path.is_dir():
            marker = read_marker(self.path)
            self.files = set(marker["files"]) if marker else set()
            self._clashes()
        return self

    def _refusals(self) -> None:
        path = self.path
        if path.exists() and not path.is_dir():
            raise OutputFolderError(f"--out {path}: exists and is not a folder")
        reason = dangerous(path)
        if reason and not self.force:
            raise OutputFolderError(f"--out {path}: refused, {reason} (results go into a folder of their own; "
                                    "--force writes beside the files there)")
        if path.is_dir():
            marker = read_marker(path)
            # a run killed before its first commit leaves only its staging folder (no marker yet): not foreign
            entries = [e for e in os.listdir(path) if e != MARKER and not _leftover(e)]
            if marker is None and entries and not self.force:
                raise OutputFolderError(
                    f"--out {path}: refused, the folder holds files that fem-couette did not write ({entries[0]}"
                    f"{f' and {len(entries) - 1} more' if len(entries) > 1 else ''}); choose a new folder, or "
                    "--force to write beside them")
        else:
            parent = path.parent
            while not parent.exists():
                parent = parent.parent
            if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
                raise OutputFolderError(f"--out {path}: cannot write in {parent}")

    def _clashes(self) -> None:
        for name in self.names:
            if (self.path / name).exists() and not self.owns(name):
                raise OutputFolderError(f"--out {self.path}: {self.path / name} exists and was not written by "
                                        "fem-couette; move it away (fem-couette never replaces a file it did "
                                        "not write)")

    def _open(self) -> None:
        self._refusals()
        path = self.path
        if path.is_dir():
            marker = read_marker(path)
            self.files = set(marker["files"]) if marker else set()
        else:
            missing = [path]
            while not missing[-1].parent.exists():
                missing.append(missing[-1].parent)
            for folder in reversed(missing):
                try:
                    folder.mkdir()
                    self.created.insert(0, folder)
                except FileExistsError:  # made meanwhile by another run: it is not ours to remove
                    pass
        try:
            self._lock()
        except BaseException:
            self._remove_created()
            raise
        try:
            self._clashes()
            remove_leftovers(path)
            if path.parent.exists():
                for entry in os.listdir(path.parent):  # 0.1.0's temporaries of this very folder
                    match = LEGACY.match(entry)
                    if match and match["name"] == path.name and _looks_like_output(path.parent / entry):
                        shutil.rmtree(path.parent / entry, ignore_errors=True)
        except BaseException:
            self._release()
            self._remove_created()
            raise

    def _remove_created(self) -> None:
        """rmdir the folders this run created, innermost first (a folder that is not empty stays)."""
        with contextlib.suppress(OSError):
            for folder in self.created:
                folder.rmdir()
        self.created = []

    def owns(self, relative: str) -> bool:
        """Whether fem-couette wrote ``relative`` here: it is in the marker's list, or under a folder listed as
        ``NAME/`` (everything under it is fem-couette's, e.g. a sweep's cases/), or it is a folder that holds
        a marker of its own (a sweep store inside a reproduce folder) or only files in the list."""
        parts = relative.split("/")
        if relative in self.files or any("/".join(parts[:i]) + "/" in self.files for i in range(1, len(parts) + 1)):
            return True
        folder = self.path / relative
        if folder.is_dir() and not folder.is_symlink():
            if (folder / MARKER).exists():
                return True
            files = _files(folder)
            return bool(files) and all(self.owns(f"{relative}/{f}") for f in files)
        return False

    def _lock(self) -> None:
        fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise
            holder = _lock_holder(self.path)
            raise FolderBusy(f"--out {self.path}: in use by another fem-couette run"
                             + (f" (pid {holder})" if holder else "") + "; wait for it or choose another folder"
                             ) from None
        self._fd = fd

    def _release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def close(self) -> None:
        """Remove this run's staging folders; if the run created the folder and committed nothing, remove the
        folder again (only if it is empty), and the parents it created; release the lock. Collective."""
        if self._rank() == 0:
            with interrupt_deferred():
                for stage in self.stages:
                    remove_stage(stage)
                self.stages.clear()
                if self.created and not self.committed:
                    self._remove_created()
                self._release()
        if self.comm is not None and self.comm.size > 1:
            self.comm.barrier()

    def __enter__(self) -> OutputFolder:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # writing
    def stage(self, collective: bool = True) -> Path:
        """A fresh staging folder inside this folder, the same path on every rank (collective unless
        ``collective=False``: then made by the caller's rank alone)."""
        if collective:
            checkpoint(self.comm)  # under mpiexec a recorded Ctrl-C is raised here, on every rank
        def make():
            stage = new_stage(self.path)
            self.stages.append(stage)
            return stage
        return self._collective(make) if collective else make()

    def commit(self, stage: Path, record: str, collective: bool = True) -> None:
        """Move a staged result into the folder, ``record`` last (collective unless ``collective=False``, then
        on rank 0 only; see :func:`commit`). The marker lists the new files before they appear, so that a
        killed commit leaves only files known as fem-couette's."""
        def move():
            names = _files(stage)
            foreign = [n for n in names if (self.path / n).exists() and not self.owns(n)]
            if foreign:
                raise OutputFolderError(f"{self.path / foreign[0]} exists and was not written by fem-couette; "
                                        "move it away (fem-couette never replaces a file it did not write)")
            # a signal during the moves is delivered once the folder knows it holds the result: one that came
            # between the moves and ``committed`` was reported as "the folder holds what it held before"
            with interrupt_deferred():
                self.files |= set(names)
                _write_marker(self.path, self.files)
                commit(stage, self.path, record, self.owns)
                self.stages.remove(stage)
                self.committed = True
        if collective:
            checkpoint(self.comm)
            self._collective(move)
        elif self._rank() == 0:
            move()

    def adopt(self, relative: str) -> None:
        """Record a file or folder (``NAME/`` for everything under it) that the run writes in place, such as a
        sweep's tables and cases/, in the marker before it is written (rank 0)."""
        if self._rank() == 0 and relative not in self.files:
            self.files.add(relative)
            _write_marker(self.path, self.files)
        self.committed = True


@contextlib.contextmanager
def result_folder(path, comm=None, force: bool = False, names: Iterable[str] = ()):
    """``with result_folder(DIR, comm) as folder:`` an open :class:`OutputFolder` (or ``path`` itself, when it
    is one already: the command line opens the folder before the solve, the writers reuse it)."""
    if isinstance(path, OutputFolder):
        yield path
        return
    folder = OutputFolder(path, comm, force=force, names=names).open()
    try:
        yield folder
    finally:
        folder.close()
