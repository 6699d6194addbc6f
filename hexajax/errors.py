"""The errors a user can cause: each carries one line that names the field (or file) at fault
and what is allowed. The CLI prints that line and exits with status 2; nothing else in hexajax
raises these for programming errors."""

from __future__ import annotations


class ConfigError(ValueError):
    """A bad config value, option or input file; the message is one line that names it."""


class OutputError(ConfigError):
    """An output directory that cannot be written, replaced or resumed as asked."""


class OutputExistsError(OutputError, FileExistsError):
    """``--out`` exists and the command was told neither to replace nor to resume it."""
