"""The ``dgem`` console script: the command line, with SIGINT and SIGTERM
answered alike everywhere, in one line and exit 130, start-up included.

The imports behind the command line take seconds; a signal then used to
print a ``KeyboardInterrupt`` traceback (SIGINT) or end the process with
no word (SIGTERM).  This module imports nothing heavy: it turns SIGTERM
into :class:`signals.Interrupted` (a ``KeyboardInterrupt``, as SIGINT raises)
before the rest is loaded.  A native run's own handlers take over while it
steps (``dgem.run``) and hand back to these.
"""
from __future__ import annotations

import signal
import sys

from .signals import EXIT_INTERRUPTED, Interrupted, signal_name


def _raise(signum, frame):
    raise Interrupted(signum)


def main() -> None:
    signal.signal(signal.SIGTERM, _raise)
    try:
        from .cli import main as cli
    except KeyboardInterrupt as e:
        sys.stderr.write(f"error: interrupted ({signal_name(e)}) during start-up; nothing was run\n")
        sys.exit(EXIT_INTERRUPTED)
    cli()
