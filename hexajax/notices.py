"""Warnings about the environment, not the input — an unwritable compilation cache
(``HEXAJAX_CACHE_DIR``, ``XDG_CACHE_HOME``), matplotlib's config directory (``MPLCONFIGDIR``),
a gains file tuned for another vehicle — held until the command has checked its input: a bad
input is one line, its error, alone; an accepted one prints them before anything compiles.
"""

from __future__ import annotations

import contextlib
import logging


class Notices:
    """One-line notices, held until ``release``, then passed to ``say`` as they come."""

    def __init__(self, say):
        self.say, self.held, self.released = say, [], False

    def add(self, message: str) -> None:
        if self.released:
            self.say(message)
        else:
            self.held.append(message)

    def release(self) -> None:
        """The input is accepted: print what was held (once), and anything later at once."""
        self.released = True
        for message in self.held:
            self.say(message)
        self.held.clear()

    @contextlib.contextmanager
    def capturing(self, logger_name: str):
        """Route ``logger_name``'s warnings here (not to Python's last-resort stderr) inside."""
        handler = _Handler(self)
        logger = logging.getLogger(logger_name)
        propagate = logger.propagate
        logger.addHandler(handler)
        logger.propagate = False
        try:
            yield self
        finally:
            logger.removeHandler(handler)
            logger.propagate = propagate


class _Handler(logging.Handler):
    def __init__(self, notices: Notices):
        super().__init__(logging.WARNING)
        self.notices = notices

    def emit(self, record) -> None:
        self.notices.add(record.getMessage())
