"""The Omega picture of a solve (omega.png), drawn here or by a second process while this one solves.

Importing matplotlib and drawing the picture take about a second, as long as the solve of an open scene
(benchmarks/default_answer.md). The command line therefore starts ``Painter`` before it imports DOLFINx: a
child process (``python -m fem_couette.output.painter``) imports matplotlib on the machine's other core, then
draws the newest picture sent to it and, when asked, answers with the PNG's bytes. It draws with
``draw_omega_map``, the function that draws the picture in this process otherwise, so the picture is the same
either way.

Whatever goes wrong with the child (it did not start, died, answered an error or did not answer within
``TIMEOUT``), ``Painter.picture`` returns None and the caller draws the picture itself. The child ignores
Ctrl-C, ends quietly on a closed pipe, writes nothing to the terminal, and ends when its input ends, so it
never outlives the run (even one killed with SIGKILL) and never prints over the run's one line.

This module imports no DOLFINx: a picture is a plain ``spec`` (output.plots.omega_spec).
"""

from __future__ import annotations

import io
import os
import pickle
import queue
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from fem_couette.interrupts import interrupt_deferred

MAX_ASPECT = 3.0  # picture height / width of the section, beyond which a tall section is drawn narrower
WIDTH_INCHES, DPI = 7.0, 160  # 1120 pixels wide
# The margins around the section, in inches: the tick labels and axis label on the left, the title on top, the
# axis label, the colour bar and its label below. A fixed layout: matplotlib's constrained layout drew the
# picture twice (0.83 against 0.42 s, one run).
LEFT, RIGHT, TOP, BOTTOM = 0.78, 0.26, 0.36, 0.56  # BOTTOM: the axis's tick labels and label
BAR_HEIGHT, BAR_BOTTOM = 0.2, 0.56  # the colour bar, above its tick labels and label
TIMEOUT = 60.0  # seconds to wait for the child's answer before drawing here
CLOSE_WAIT = 10.0  # seconds that close() lets the child finish
_HEADER = struct.Struct("<Q")


def _matplotlib():
    """matplotlib's Figure and Agg canvas (no pyplot: it costs a fifth more import), imported with signals
    held: an interrupt inside the import of an extension module can leave it half-initialised (a segfault at
    exit, seen with VTK)."""
    with interrupt_deferred():
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.ticker import MaxNLocator

    return Figure, FigureCanvasAgg, MaxNLocator


def draw_omega_map(spec: dict, target) -> None:
    """Draw the picture of ``spec`` (output.plots.omega_spec) as a PNG into ``target`` (a path or a binary
    file): Omega / Omega_max on the (r/R_s, z/R_s) section, bilinear between the samples, the band contours in
    white and every moving wall in red, the colour bar below. The section keeps its aspect up to MAX_ASPECT
    (a taller one is drawn MAX_ASPECT high); the figure is WIDTH_INCHES wide."""
    Figure, FigureCanvasAgg, MaxNLocator = _matplotlib()
    x, y, field = np.asarray(spec["x"]), np.asarray(spec["y"]), np.asarray(spec["field"])
    width, height = x[-1] - x[0], y[-1] - y[0]
    equal = height / width <= MAX_ASPECT
    axes_width = WIDTH_INCHES - LEFT - RIGHT
    axes_height = axes_width * max(min(height / width, MAX_ASPECT), 0.05)
    below = BAR_BOTTOM + BAR_HEIGHT  # the colour bar with its tick labels and label, under the axis label
    fig_height = TOP + axes_height + BOTTOM + below
    fig = Figure(figsize=(WIDTH_INCHES, fig_height))
    FigureCanvasAgg(fig)
    ax = fig.add_axes((LEFT / WIDTH_INCHES, (below + BOTTOM) / fig_height, axes_width / WIDTH_INCHES,
                       axes_height / fig_height))
    dx, dy = (x[1] - x[0]) / 2, (y[1] - y[0]) / 2  # the samples are cell centres of the image: a uniform grid
    image = ax.imshow(field, origin="lower", extent=(x[0] - dx, x[-1] + dx, y[0] - dy, y[-1] + dy),
                      interpolation="bilinear", cmap="viridis", vmin=spec["low"], vmax=1.0)
    for k, line in enumerate(spec["contours"]):
        if len(line[0]) > 1:
            ax.plot(line[0], line[1], color="white", lw=2.0,
                    label="band: Omega at the mean of the rigid zones" if k == 0 else None)
    for (wall_x, wall_y), label in spec["walls"]:
        ax.plot(wall_x, wall_y, color="tab:red", lw=6, solid_capstyle="butt", clip_on=False, label=label)
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    ax.set_aspect("equal" if equal else "auto")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))
    ax.set_xlabel("r / R_s", fontsize=12)
    ax.set_ylabel("z / R_s", fontsize=12)
    ax.tick_params(labelsize=11)
    ax.set_title(spec["title"], fontsize=12)
    ax.legend(loc="upper right", fontsize=9, framealpha=0.85)
    bar_axes = fig.add_axes((LEFT / WIDTH_INCHES, BAR_BOTTOM / fig_height, axes_width / WIDTH_INCHES,
                             BAR_HEIGHT / fig_height))
    bar = fig.colorbar(image, cax=bar_axes, orientation="horizontal")
    bar.set_label("Omega / Omega_max (the fastest wall)", fontsize=12)
    bar.ax.tick_params(labelsize=11)
    fig.savefig(target, dpi=DPI, format="png", pil_kwargs={"compress_level": 1})  # zlib 6: 0.23 s, 1: 0.03 s


def _send(write, fd: int, message, deadline: float | None = None) -> bool:
    """One framed message (its length, then its pickle) written whole by ``write`` (bytes -> count) to ``fd``;
    with a ``deadline`` (time.monotonic) on a non-blocking ``fd``, False where it did not take it by then."""
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_HEADER.pack(len(data)) + data)
    while view:
        if deadline is not None:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([], [fd], [], remaining)[1]:
                return False
        try:
            view = view[write(view):]
        except BlockingIOError:
            continue
    return True


def _read(fd: int, size: int) -> bytes | None:
    chunks = []
    while size:
        chunk = os.read(fd, size)
        if not chunk:
            return None
        chunks.append(chunk)
        size -= len(chunk)
    return b"".join(chunks)


def _receive(fd: int):
    """One framed message from the pipe ``fd``, or None at its end. Unbuffered reads, so that select() on the
    descriptor tells whether a message is waiting."""
    header = _read(fd, _HEADER.size)
    data = None if header is None else _read(fd, _HEADER.unpack(header)[0])
    return None if data is None else pickle.loads(data)


class Painter:
    """A child process that draws pictures: ``submit(spec)`` returns a job number at once, ``picture(job)``
    the PNG's bytes of that job (or None: draw it yourself).

    The child answers only when asked (``picture``), and reads its input all the time (a thread), so neither
    side waits for the other to read: the first version answered each job at once, and a --tolerance solve
    hung when the child's answer and the next job each filled their pipe. The child draws the newest job as
    soon as nothing else waits; a job that a newer one overtook before it was drawn is answered None (a
    --tolerance solve sends each mesh's picture, and only the last one is wanted). Every write and read of this
    side has a deadline (TIMEOUT): a child that does not keep up is killed and the caller draws."""

    def __init__(self):
        self.jobs = 0
        # the fem_couette that this process runs, whatever the child's working folder and installation
        package_root = str(Path(__file__).resolve().parents[2])
        path = os.pathsep.join([package_root] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []))
        # the child's input is a socket: a write to a dead child then fails with EPIPE (MSG_NOSIGNAL) instead of
        # killing this process with SIGPIPE, whatever a library set it to (Gmsh resets it; a test run died of it)
        self.channel, child_end = socket.socketpair()
        try:
            self.process = subprocess.Popen([sys.executable, "-m", "fem_couette.output.painter"],
                                            stdin=child_end, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                            bufsize=0, env={**os.environ, "PYTHONPATH": path})
        except OSError:
            self.process = None
            self.channel.close()
            return
        finally:
            child_end.close()
        self.channel.setblocking(False)

    def _send(self, message, timeout: float) -> bool:
        try:
            if _send(lambda view: self.channel.send(view, socket.MSG_NOSIGNAL), self.channel.fileno(), message,
                     time.monotonic() + timeout):
                return True
        except OSError:  # BrokenPipeError: the child died
            pass
        self._abandon()
        return False

    def submit(self, spec: dict, timeout: float = TIMEOUT) -> int | None:
        """Send ``spec`` to the child; its job number, or None where the child is gone."""
        if self.process is None:
            return None
        self.jobs += 1
        return self.jobs if self._send(("job", self.jobs, spec), timeout) else None

    def picture(self, job: int | None, timeout: float = TIMEOUT) -> bytes | None:
        """The PNG of ``job``, waiting at most ``timeout`` seconds; None where there is none (no child, an
        error, a job overtaken before it was drawn, the timeout: the child is then stopped)."""
        if self.process is None or job is None:
            return None
        deadline = time.monotonic() + timeout
        if not self._send(("want", job, None), timeout):
            return None
        fd = self.process.stdout.fileno()
        remaining = deadline - time.monotonic()
        answer = _receive(fd) if remaining > 0 and select.select([fd], [], [], remaining)[0] else None
        if answer is None:  # the child died, or did not answer in time
            self._abandon()
            return None
        return answer[1]

    def newest(self) -> bytes | None:
        """The PNG of the last job submitted (picture)."""
        return self.picture(self.jobs or None)

    def close(self) -> None:
        """End the child: the end of its input (it finishes what it draws), SIGKILL after CLOSE_WAIT seconds."""
        process, self.process = self.process, None
        if process is None:
            return
        for stream in (self.channel, process.stdout):
            try:
                stream.close()
            except OSError:
                pass
        try:
            process.wait(timeout=CLOSE_WAIT)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()

    def _abandon(self) -> None:
        """A child that failed or did not answer: SIGKILL now, so that it neither outlives the run nor delays it."""
        if self.process is not None:
            self.process.kill()
        self.close()


def _draw(spec: dict) -> bytes | None:
    try:
        buffer = io.BytesIO()
        draw_omega_map(spec, buffer)
        return buffer.getvalue()
    except Exception:  # the parent draws it itself, and reports what goes wrong there
        return None


def main() -> None:
    """The child: read messages all the time (a thread); draw the newest job whenever nothing else waits;
    answer ("want", N) with (N, its PNG bytes or None)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C; this process ends with its input
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    inbox: queue.Queue = queue.Queue()

    def read():
        while (message := _receive(sys.stdin.fileno())) is not None:
            inbox.put(message)
        inbox.put(None)

    threading.Thread(target=read, daemon=True).start()
    _matplotlib()
    stdout = sys.stdout.fileno()
    drawn, pending = (0, None), None  # (number, PNG) of the newest job drawn; (number, spec) of one not yet
    while (message := inbox.get()) is not None:
        kind, number, payload = message
        if kind == "job":
            pending = (number, payload)
        elif kind == "want":
            if pending is not None and pending[0] == number:
                drawn, pending = (number, _draw(pending[1])), None
            _send(lambda view: os.write(stdout, view), stdout, (number, drawn[1] if drawn[0] == number else None))
        if pending is not None and inbox.empty():
            drawn, pending = (pending[0], _draw(pending[1])), None


if __name__ == "__main__":
    main()
