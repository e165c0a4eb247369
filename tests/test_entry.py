"""harness.entry, the console script: SIGINT and SIGTERM during the seconds
of start-up give one line and exit 130, and nothing runs, even where the
signal's handler ran inside a C callback that swallowed its exception."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from .console import DGEM, as_from_a_terminal


@pytest.mark.parametrize("signum", ["SIGINT", "SIGTERM"])
def test_a_signal_during_start_up_is_one_line(signum):
    """The imports take seconds: a signal then used to print a
    KeyboardInterrupt traceback (SIGINT) or end dgem without a word (SIGTERM)."""
    import signal
    import time

    p = subprocess.Popen([*DGEM, "scene", "paper-A", "--packing", "0.5", "--rate", "10"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, preexec_fn=as_from_a_terminal)
    # wait until the entry point runs (it catches SIGTERM: bit 14 of the kernel's mask of caught signals),
    # not a fixed time, which a loaded machine can spend before the interpreter is up
    deadline = time.time() + 60
    while time.time() < deadline and p.poll() is None:
        caught = [ln for ln in Path(f"/proc/{p.pid}/status").read_text().splitlines() if ln.startswith("SigCgt:")]
        if caught and int(caught[0].split()[1], 16) >> (signal.SIGTERM - 1) & 1:
            break
        time.sleep(0.005)
    p.send_signal(getattr(signal, signum))
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130 and out == "", err
    assert err == f"error: interrupted ({signum}) during start-up; nothing was run\n"



@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the swallowed exception itself
def test_a_start_up_signal_that_a_c_callback_swallows_still_stops_the_command(monkeypatch, capsys):
    """A signal whose handler runs inside a C callback during the imports
    (numba's and llvmlite's use them) raises there, where the exception is
    swallowed, and the imports go on: the command used to run and exit 0.
    Here the "import" of the command line calls libc's qsort back into
    Python, and the signal arrives inside that callback."""
    import ctypes
    import os
    import signal
    import types

    from harness import entry

    monkeypatch.setattr(entry, "_received", [])
    compare = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)
    calls = []

    def one_comparison(a, b):
        if not calls:  # one signal in all
            calls.append(1)
            os.kill(os.getpid(), signal.SIGTERM)  # its handler runs here, in the callback
        return 0

    class Loading(types.ModuleType):
        def __getattr__(self, name):
            values = (ctypes.c_int * 2)(2, 1)
            ctypes.CDLL(None).qsort(values, 2, ctypes.sizeof(ctypes.c_int), compare(one_comparison))
            return lambda: pytest.fail("the command ran after the signal")

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setitem(sys.modules, "harness.cli", Loading("harness.cli"))
    try:
        with pytest.raises(SystemExit) as info:
            entry.main()
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    assert calls and entry._received == [signal.SIGTERM]
    assert info.value.code == 130
    assert capsys.readouterr().err.splitlines()[-1] == "error: interrupted (SIGTERM) during start-up; nothing was run"
