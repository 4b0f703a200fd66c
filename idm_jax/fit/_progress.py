"""Progress of a fit on stderr, from the host loop (never from inside compiled code).

On a terminal a tqdm bar; in a log (stderr not a terminal) one plain line per step, so
a piped log stays readable. The first step of a new problem structure says that it is
compiling.
"""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress("fit", max_steps) as p: p.step(n, accepted, rms_m)``."""

    def __init__(self, label: str, total: int, enabled: bool = True):
        self.label, self.total, self.enabled = label, int(total), bool(enabled)
        self._bar = None
        self._t0 = time.perf_counter()

    def __enter__(self):
        if self.enabled and sys.stderr.isatty():
            from tqdm.auto import tqdm

            self._bar = tqdm(
                total=self.total, desc=self.label, file=sys.stderr, leave=False, dynamic_ncols=True
            )
        return self

    def note(self, text: str) -> None:
        """A one-off message (e.g. "compiling")."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.set_postfix_str(text)
        else:
            print(f"{self.label}: {text}", file=sys.stderr, flush=True)

    def step(self, n: int, accepted: int, rms: float) -> None:
        """Report step `n` (`accepted` of them accepted) at residual RMS `rms` [m]."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(n - self._bar.n)
            self._bar.set_postfix_str(f"accepted {accepted}, rms {rms:.3e} m")
        else:
            print(
                f"{self.label}: step {n}/{self.total} ({accepted} accepted), rms "
                f"{rms:.3e} m, {time.perf_counter() - self._t0:.1f} s",
                file=sys.stderr,
                flush=True,
            )

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.close()
        return False
