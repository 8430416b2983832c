"""Signals that must end a hardware run the way Ctrl-C does (the loop's ``finally`` vents).

SIGINT, SIGTERM, SIGHUP (a closed terminal, a dropped SSH session) and SIGQUIT (Ctrl-\\)
raise :class:`KeyboardInterrupt` once inside :func:`fatal_signals_as_interrupt`; further
signals while the run is cleaning up (venting, finishing the log) are ignored, so a second
Ctrl-C cannot cut the log. Inside :meth:`SignalGuard.deferred` (a tick's record: its row of
the log and its count) the interrupt waits for the block's end, so the count reported is
the rows written. SIGKILL cannot be caught: the module's host-silence timeout
(``hardware/module_sim.py``, docs/hardware.md) covers it.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: The signals turned into KeyboardInterrupt (those present on this platform).
FATAL_SIGNALS = tuple(getattr(signal, name) for name in
                      ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT") if hasattr(signal, name))


class SignalGuard:
    """What :func:`fatal_signals_as_interrupt` yields: :meth:`hold` makes further signals
    no-ops (call it first thing in the ``finally`` that vents and finishes the log);
    :meth:`deferred` holds the interrupt back over a short block that must not be cut."""

    def __init__(self) -> None:
        self.raised = False
        self.deferring = 0
        self.pending = False

    def hold(self) -> None:
        """From now on a fatal signal is ignored (the run is ending anyway)."""
        self.raised = True

    def interrupt(self) -> None:
        """A fatal signal arrived: raise KeyboardInterrupt now, or at the end of the
        :meth:`deferred` block it came in (the first signal only)."""
        if self.raised:
            return
        self.raised = True
        if self.deferring:
            self.pending = True
            return
        raise KeyboardInterrupt

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """A block a signal must not cut (microseconds: a tick's command and its record); the
        interrupt that came in it is raised when it ends."""
        self.deferring += 1
        try:
            yield
        finally:
            self.deferring -= 1
            if not self.deferring and self.pending:
                self.pending = False
                raise KeyboardInterrupt


@contextlib.contextmanager
def fatal_signals_as_interrupt() -> Iterator[SignalGuard]:
    """Within the block, the :data:`FATAL_SIGNALS` raise KeyboardInterrupt, the first one
    only (main thread only; elsewhere the block runs unchanged)."""
    guard = SignalGuard()
    if threading.current_thread() is not threading.main_thread():
        yield guard
        return

    def handler(signum: int, frame: object) -> None:
        guard.interrupt()

    previous = {s: signal.signal(s, handler) for s in FATAL_SIGNALS}
    try:
        yield guard
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


#: The former name (SIGTERM only); now every fatal signal.
sigterm_as_interrupt = fatal_signals_as_interrupt
