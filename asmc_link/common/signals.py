"""How every process of the project stops: SIGINT, SIGTERM and SIGHUP all mean "stop cleanly now".

The first stop signal raises ``StopRequested`` (a KeyboardInterrupt, so ``except KeyboardInterrupt`` blocks and
``finally`` clean-ups run as for Ctrl-C); every later one while that stop is under way is ignored, so a second
Ctrl-C 100 ms after the first, or a terminal's Ctrl-C reaching the whole process group, cannot interrupt the
clean-up half way (a traceback instead of ``outcome.json``, an unclosed log). SIGKILL remains for a hung stop.
"""

from __future__ import annotations

import signal
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopRequested(KeyboardInterrupt):
    """A stop signal arrived; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_stopping = threading.Event()


def _on_stop(signum: int, frame: object) -> None:
    if _stopping.is_set():
        return  # a stop is under way: let it finish
    _stopping.set()
    raise StopRequested(signum)


def install_stop_handlers(signals: tuple[signal.Signals, ...] = STOP_SIGNALS) -> None:
    """Make ``signals`` raise StopRequested once (main thread only; elsewhere Python cannot set handlers).
    Installed explicitly, so a child started with SIGINT ignored (a background job of a script) still stops."""
    if threading.current_thread() is not threading.main_thread():
        return
    _stopping.clear()
    for s in signals:
        signal.signal(s, _on_stop)


def stop_status(exc: BaseException) -> int:
    """The exit status for a stop: 128 + the signal's number (130 for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP)."""
    return 128 + (exc.signum if isinstance(exc, StopRequested) else signal.SIGINT)


def stop_reason(exc: BaseException) -> str:
    """'interrupted' for Ctrl-C, else 'stopped by SIGTERM' (what outcome.json and the last line say)."""
    if isinstance(exc, StopRequested) and exc.signum != signal.SIGINT:
        return f"stopped by {signal.Signals(exc.signum).name}"
    return "interrupted"
