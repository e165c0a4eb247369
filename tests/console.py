"""How the tests start the ``dgem`` console script in a process of its own."""
from __future__ import annotations

import sys

#: the console script, as ``python -m harness`` (the same entry point)
DGEM = [sys.executable, "-m", "harness"]


def as_from_a_terminal():
    """Popen's preexec_fn: SIGINT at its default, as a terminal's foreground
    job has it.  A command started in the background of a shell without job
    control (CI, nohup) inherits SIGINT ignored, and dgem, like every Unix
    program, then leaves it ignored; the SIGINT tests need a Ctrl-C to land."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
