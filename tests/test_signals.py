"""harness.signals: the name the command line gives the signal behind a
KeyboardInterrupt, and the exit status of an interrupted command."""
from __future__ import annotations

import signal

import pytest

from harness.signals import EXIT_INTERRUPTED, Interrupted, signal_name


def test_a_plain_keyboard_interrupt_is_sigint():
    assert signal_name(KeyboardInterrupt()) == "SIGINT"


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_interrupted_carries_its_signal_and_is_a_keyboard_interrupt(signum):
    exc = Interrupted(signum)
    assert isinstance(exc, KeyboardInterrupt) and exc.signum == signum
    assert signal_name(exc) == signal.Signals(signum).name


def test_the_exit_status_is_the_shell_s_for_sigint():
    assert EXIT_INTERRUPTED == 128 + signal.SIGINT
