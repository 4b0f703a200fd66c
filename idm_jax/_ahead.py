"""Compile later programs on a spare core while the current one runs.

An identification runs three stages, each with its own compiled programs (a screen, a
solver step, a start). On a CPU the ODE solves of a stage run on about one core, and
XLA compiles a program on one core too: :class:`Ahead` runs a list of warm-up jobs (each
compiles a later stage's programs, ``.lower(...).compile()`` on data of that stage's
shapes, so that JAX's in-memory cache holds them) in a background thread, and the stage
waits for its job before it starts, so no program is compiled twice.

A warm-up that fails costs nothing but its time: the stage then compiles as it would
have (its own error, if any, is raised there, in the caller's thread).
"""

from __future__ import annotations

import threading
from collections.abc import Callable


class Ahead:
    """``Ahead([("joint", job), ...])`` runs the jobs in order on one daemon thread;
    ``wait("joint")`` blocks until that job has run (at once if it was never given)."""

    def __init__(self, jobs: list[tuple[str, Callable[[], object]]]):
        self._done = {name: threading.Event() for name, _ in jobs}
        self.failed: dict[str, BaseException] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(list(jobs),), daemon=True)
        self._thread.start()

    def _run(self, jobs) -> None:
        # one thread: two compile beside a stage's solves on two cores (oversubscribed)
        for name, job in jobs:
            try:
                if not self._stop.is_set():
                    job()
            except Exception as e:  # noqa: BLE001 -- the stage compiles (and raises) itself
                self.failed[name] = e
            finally:
                self._done[name].set()

    def close(self) -> None:
        """Skip the jobs not yet started and wait for the running one: a caller that
        stops early (an error) never leaves a compilation running into the
        interpreter's exit, which XLA answers with an abort."""
        self._stop.set()
        self._thread.join()

    def wait(self, *names: str) -> None:
        """Block until every job of `names` that was given has run."""
        for name in names:
            ev = self._done.get(name)
            if ev is not None:
                ev.wait()


class Pending:
    """A value that one thread sets and another waits for (``None`` if cancelled)."""

    def __init__(self):
        self._ev = threading.Event()
        self.value: object = None

    def set(self, value) -> None:
        if not self._ev.is_set():
            self.value = value
            self._ev.set()

    def get(self):
        self._ev.wait()
        return self.value
