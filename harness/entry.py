"""The ``dgem`` console script: the command line, with SIGINT and SIGTERM
answered alike everywhere, in one line and exit 130, start-up included.

The imports behind the command line take seconds; a signal then used to
print a ``KeyboardInterrupt`` traceback (SIGINT) or end the process with
no word (SIGTERM).  This module imports nothing heavy: it turns SIGTERM
into :class:`signals.Interrupted` (a ``KeyboardInterrupt``, as SIGINT raises)
before the rest is loaded, and records every signal it raises for: one
raised inside a C callback during the imports (numba's and llvmlite's) is
swallowed there, and the record still stops the command before it starts.
A native run's own handlers take over while it steps (``dgem.run``) and hand
back to these.
"""
from __future__ import annotations

import signal
import sys

from .signals import EXIT_INTERRUPTED, Interrupted, signal_name


#: the signals received while the command line loads (see main)
_received: list[int] = []


def _raise(signum, frame):
    _received.append(signum)
    raise Interrupted(signum)


def main() -> None:
    signal.signal(signal.SIGTERM, _raise)
    signal.signal(signal.SIGINT, _raise)  # as Python's own, and recorded
    try:
        from .cli import main as cli
        if _received:
            # raised where a C callback (numba's, llvmlite's) swallowed it: the
            # imports went on, the command must not
            raise Interrupted(_received[0])
    except KeyboardInterrupt as e:
        sys.stderr.write(f"error: interrupted ({signal_name(e)}) during start-up; nothing was run\n")
        sys.exit(EXIT_INTERRUPTED)
    cli()
