"""Ctrl-C and SIGTERM as a request, honoured at safe points.

A KeyboardInterrupt raised wherever the interpreter happens to be — inside XLA's compile
callbacks, a garbage-collection hook, half-way through writing a checkpoint — can be swallowed
("Exception ignored in ...") or, at interpreter shutdown with compile threads still running,
end in a segmentation fault. So the CLI installs ``handle_signals``: a signal only records the
request, and the long-running loops call ``check()`` between compiled calls (after a compile,
between optimiser steps, between sweep chunks, before outputs are committed), which raises
``Interrupted`` there. ``Interrupted`` is a KeyboardInterrupt, so the same cleanup paths serve
Ctrl-C in a notebook, where no handler is installed and ``check()`` does nothing.

A safe point is never more than ``GRACE_S`` away: a compiled call that runs longer (a long
compile, a certification's gradient over very long flights) would hold the request without
bound, so after that time — or at a second signal — the process exits at once with the same
status, after the registered ``cleanups`` (a staging directory, a lock file). What was already
written stays consistent (every file is replaced atomically, a tune's checkpoint included):
``--resume`` continues from the last checkpoint or chunk.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

_pending: list[int] = []
_depth = [0]  # nested handle_signals blocks (the console script installs them first)
GRACE_S = float(os.environ.get("HEXAJAX_INTERRUPT_GRACE_S", "60"))
cleanups: list = []  # callables run before an exit that skips the safe point
_timers: list = []  # the grace timer of the pending request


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
    if _pending:  # a second signal: the user means now
        _exit_now(_pending[0], "a second signal")
    _pending.append(signum)
    name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
    print(
        f"\nhexajax: {name} received; stopping at the next safe point (after the current "
        f"compile, step or chunk; at most {GRACE_S:g} s, or at once on a second "
        f"{name})",
        file=sys.stderr,
        flush=True,
    )
    timer = threading.Timer(GRACE_S, _exit_now, (signum, f"no safe point within {GRACE_S:g} s"))
    timer.daemon = True
    timer.start()
    _timers.append(timer)


_critical_lock = threading.Lock()  # held while a pair of writes must not be cut (``critical``)
_deferred: list = []  # an exit asked for inside a critical section of the main thread


@contextlib.contextmanager
def critical():
    """A section that an exit at once never cuts (a checkpoint's two files, a staged output's
    replace): the grace timer waits for it, a second signal inside it exits right after it."""
    with _critical_lock:
        yield
    if _deferred:
        _exit_now(*_deferred[0])


def _exit_now(signum: int, why: str) -> None:
    """Exit at once (status 128 + signal) after the cleanups, but never inside a ``critical``
    section: interpreter shutdown with XLA's threads inside a compiled call is what turns an
    exit into a segmentation fault."""
    main = threading.current_thread() is threading.main_thread()
    if not _critical_lock.acquire(blocking=not main):  # the main thread is inside one: after it
        _deferred.append((signum, why))
        return
    print(
        f"hexajax: {why}; exiting now (finished work is kept: --resume continues a tune or sweep)",
        file=sys.stderr,
        flush=True,
    )
    for cleanup in reversed(list(cleanups)):  # the latest first (staging before its lock)
        try:
            cleanup()
        except Exception:  # noqa: BLE001 - best effort on the way out
            pass
    sys.stdout.flush()
    os._exit(128 + signum)


def record_early(signals=(signal.SIGINT, signal.SIGTERM)) -> None:
    """Record the signals from now on, for a program that enters ``handle_signals`` once it has
    loaded: what arrives in between is kept for its first ``check()`` (the program's whole life
    counts as one block, so it is not cleared)."""
    for s in signals:
        signal.signal(s, _record)
    _depth[0] += 1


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
        if _depth[0] == 0:  # the command is over: its request is answered, needs no deadline
            while _timers:
                _timers.pop().cancel()
            _pending.clear()  # nor outlives it (a later search in this process would stop)
        for s, handler in previous.items():
            signal.signal(s, handler)
