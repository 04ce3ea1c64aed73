"""Signal-safe stops: SIGINT or SIGTERM asks the run to stop after the current update.

Inside :class:`StopOnSignal`, the first SIGINT or SIGTERM (what a cluster
scheduler sends before pre-emption) only sets :attr:`StopOnSignal.signum`; the
training loop checks it after each update and each collected batch, writes a
checkpoint and raises :class:`Interrupted`, whose exit status is the shell's
``128 + signal`` (130 for SIGINT, 143 for SIGTERM). A second signal exits at
once with that status (the checkpoint protocol survives any kill).
"""

from __future__ import annotations

import os
import signal
import sys
import threading

__all__ = ["Interrupted", "StopOnSignal"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(SystemExit):
    """The run stopped on a signal after writing a checkpoint; ``code`` is ``128 + signum``.

    Examples:
        >>> Interrupted(15).code
        143
    """

    def __init__(self, signum: int):
        super().__init__(128 + signum)
        self.signum = signum


class StopOnSignal:
    """A context manager that turns SIGINT/SIGTERM into a request to stop (the previous handlers come back).

    Outside the main thread (where handlers cannot be installed) it does nothing.

    Examples:
        >>> import os, signal
        >>> with StopOnSignal() as stop:
        ...     os.kill(os.getpid(), signal.SIGTERM)
        ...     stop.signum == signal.SIGTERM
        received SIGTERM: stopping after the current update with a checkpoint (send it again to exit at once)
        True
    """

    def __init__(self):
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        """Whether a signal asked the run to stop."""
        return self.signum is not None

    def _handle(self, signum, frame) -> None:
        name = signal.Signals(signum).name
        if self.signum is not None:
            print(f"received {name} again: exiting now", flush=True)
            sys.stdout.flush()
            os._exit(128 + signum)
        self.signum = signum
        print(f"received {name}: stopping after the current update with a checkpoint "
              "(send it again to exit at once)", flush=True)  # fmt: skip

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()
