"""The Omega picture drawn by a second process (fem_couette.output.painter): the same picture as drawn in this
process, only the newest of the jobs waiting is drawn, and whatever happens to the child the caller gets None
and draws the picture itself."""

from __future__ import annotations

import io
import signal

import numpy as np
import pytest

from fem_couette.model.scene import load_scene
from fem_couette.output import painter, plots


def spec(height=0.05):
    scene = load_scene(None, {"geometry.fill_height": height})
    g = scene.geometry
    r = np.linspace(0, g.outer_radius, 40)
    z = np.linspace(0, g.fill_height, 21)
    field = scene.drive.disc_angular_velocity * np.exp(-np.subtract.outer(z, r) ** 2 / 1e-3)
    contours = [{"r/R_s": np.array([0.9, 1.0]), "z/R_s": np.array([0.3, 0.0])}]
    return plots.omega_spec(r, z, field, scene, contours)


def pixels(png: bytes) -> np.ndarray:
    from matplotlib.image import imread

    return imread(io.BytesIO(png), format="png")


@pytest.fixture
def child():
    p = painter.Painter()
    yield p
    p.close()


def test_the_child_draws_the_picture_drawn_here(child):
    job = child.submit(spec())
    png = child.picture(job)
    here = io.BytesIO()
    painter.draw_omega_map(spec(), here)
    assert png is not None
    assert np.array_equal(pixels(png), pixels(here.getvalue()))


def test_only_the_newest_waiting_job_is_drawn(child):
    jobs = [child.submit(spec(h)) for h in (0.03, 0.04, 0.05)]
    # an overtaken job is answered None if it was not drawn, and never with another job's picture
    middle = child.picture(jobs[1])
    if middle is not None:
        here = io.BytesIO()
        painter.draw_omega_map(spec(0.04), here)
        assert np.array_equal(pixels(middle), pixels(here.getvalue()))
    newest = child.picture(jobs[2])
    assert newest is not None and pixels(newest).shape[1] == painter.WIDTH_INCHES * painter.DPI


def test_jobs_sent_without_reading_do_not_block(child):
    """A --tolerance solve sends a picture per mesh and asks for the last one only: with the first protocol
    (each job answered at once) the child's answer and the next job each filled their pipe, and both sides
    waited for ever."""
    big = spec()
    big["field"] = np.tile(big["field"], (8, 8))  # 168 x 320 samples: a pickle of about 430 kB, 7 pipes full
    jobs = [child.submit(big) for _ in range(5)]
    assert None not in jobs
    assert child.picture(jobs[-1], timeout=120) is not None


def test_a_dead_child_gives_none(child):
    child.process.send_signal(signal.SIGKILL)
    child.process.wait()
    job = child.submit(spec())  # the pipe may still take it
    assert child.picture(job) is None
    assert child.process is None and child.submit(spec()) is None


def test_a_silent_child_times_out(child):
    child.process.send_signal(signal.SIGSTOP)
    assert child.picture(child.submit(spec()), timeout=0.5) is None
    assert child.process is None  # stopped: killed, not left behind


def test_the_child_ends_with_its_input_and_says_nothing():
    p = painter.Painter()
    process = p.process
    p.close()
    assert process.returncode == 0


def test_ctrl_c_does_not_stop_the_child(child):
    assert child.picture(child.submit(spec())) is not None  # started: past its signal handlers' set-up
    child.process.send_signal(signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
    assert child.picture(child.submit(spec())) is not None
