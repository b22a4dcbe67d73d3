"""A signal that lands after the command's last line (while the signal handlers are put back) ends the
tool with its exit code and one line, never with a traceback."""

from __future__ import annotations

import signal

from piezo_uio.cli import main
from piezo_uio.pipeline import signals


def test_a_signal_while_the_handlers_are_restored_is_one_line(tmp_path, capsys, monkeypatch):
    real = signals.restore
    calls = []

    def late_sigterm(previous):
        calls.append(1)
        if len(calls) == 1:  # as if SIGTERM ran its handler right there
            raise signals.Interrupted(signal.SIGTERM)
        real(previous)

    monkeypatch.setattr(signals, "restore", late_sigterm)
    rc = main(["excitation", "-o", str(tmp_path / "exc"), "--profile", "step-y", "-q"])
    err = capsys.readouterr().err
    assert rc == 143, err
    assert err.strip() == "piezo-uio: interrupted (signal 15)"
    assert len(calls) == 2  # the handlers were put back all the same
    assert signal.getsignal(signal.SIGTERM) is not signals._raise
