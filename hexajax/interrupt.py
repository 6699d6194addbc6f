"""Ctrl-C and SIGTERM as a request, honoured at safe points.

A KeyboardInterrupt raised wherever the interpreter happens to be — inside XLA's compile
callbacks, a garbage-collection hook, half-way through writing a checkpoint — can be swallowed
("Exception ignored in ...") or, at interpreter shutdown with compile threads still running,
end in a segmentation fault. So the CLI installs ``handle_signals``: a signal only records the
request, and the long-running loops call ``check()`` between compiled calls (after a compile,
between optimiser steps, between sweep chunks, before outputs are committed), which raises
``Interrupted`` there. ``Interrupted`` is a KeyboardInterrupt, so the same cleanup paths serve
Ctrl-C in a notebook, where no handler is installed and ``check()`` does nothing.
"""

from __future__ import annotations

import contextlib
import signal
import sys

_pending: list[int] = []
_depth = [0]  # nested handle_signals blocks (the console script installs them first)


class Interrupted(KeyboardInterrupt):
    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def signum_of(e: KeyboardInterrupt) -> int:
    """The signal behind an interrupt (a plain KeyboardInterrupt is Ctrl-C)."""
    return getattr(e, "signum", signal.SIGINT)


def requested() -> int | None:
    """The signal received since the handlers were installed, if any."""
    return _pending[0] if _pending else None


def check() -> None:
    """Raise ``Interrupted`` if a signal has been received."""
    if _pending:
        raise Interrupted(_pending[0])


def _record(signum, frame):
    if not _pending:
        _pending.append(signum)
        name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        print(f"\nhexajax: {name} received; stopping at the next safe point (after the "
              "current compile, step or chunk)", file=sys.stderr, flush=True)  # fmt: skip


@contextlib.contextmanager
def handle_signals(signals=(signal.SIGINT, signal.SIGTERM)):
    """Within the block, the given signals are recorded instead of raising. Nested blocks keep
    what the outer one recorded (a Ctrl-C during start-up is honoured by the first check)."""
    previous = {s: signal.signal(s, _record) for s in signals}
    if _depth[0] == 0:
        _pending.clear()
    _depth[0] += 1
    try:
        yield
    finally:
        _depth[0] -= 1
        for s, handler in previous.items():
            signal.signal(s, handler)
