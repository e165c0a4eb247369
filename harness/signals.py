"""What the command line says of a signal (light: imported before the rest)."""
from __future__ import annotations

import signal

EXIT_INTERRUPTED = 130


class Interrupted(KeyboardInterrupt):
    """A signal other than SIGINT stopped the command (``signum``)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def signal_name(exc: BaseException) -> str:
    """The signal behind a KeyboardInterrupt: SIGINT unless it says otherwise."""
    return signal.Signals(getattr(exc, "signum", signal.SIGINT)).name
