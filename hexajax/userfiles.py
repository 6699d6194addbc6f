"""Reading files that come from outside hexajax's control: the user's configs and gains files,
and the state files of a run directory that a crash, a full disk or a person may have damaged.

Every failure is one ``ConfigError`` line that names the file and what is wrong with it
(missing, a directory, unreadable, too large, binary, malformed, nested too deep), never a
traceback.
"""

from __future__ import annotations

import json
import stat
import sys
from pathlib import Path

from hexajax.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

MAX_BYTES = 16 * 2**20  # no config, gains or state-metadata file is near this
_TOO_LONG = "{what}: {path} holds a number with more digits than Python reads (4,300)"


def read_bytes(path, what: str, max_bytes: int = MAX_BYTES) -> bytes:
    """The bytes of ``path``; ``what`` names it in the message (e.g. ``--config``)."""
    path = Path(path)
    try:
        if path.is_dir():
            raise ConfigError(f"{what}: {path} is a directory, not a file")
        if path.exists() and not stat.S_ISREG(path.stat().st_mode):
            # a FIFO or device would block the read (and with it Ctrl-C) forever
            raise ConfigError(f"{what}: {path} is not a regular file")
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise ConfigError(f"{what}: file not found: {path}") from None
    except PermissionError:
        raise ConfigError(f"{what}: {path} is not readable (permission denied)") from None
    except OSError as e:
        raise ConfigError(f"{what}: cannot read {path} ({e.strerror or e})") from None
    if len(data) > max_bytes:
        raise ConfigError(f"{what}: {path} is larger than {max_bytes // 2**20} MiB")
    return data


def read_text(path, what: str, max_bytes: int = MAX_BYTES) -> str:
    data = read_bytes(path, what, max_bytes)
    if b"\x00" in data:
        raise ConfigError(f"{what}: {path} is a binary file, not text")
    try:
        # utf-8-sig: a leading byte-order mark (what Excel and Notepad write) is not content
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ConfigError(f"{what}: {path} is not UTF-8 text") from None


def load_toml(path, what: str = "--config") -> dict:
    text = read_text(path, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{what}: {path} is not valid TOML: {e}") from None
    except RecursionError:
        raise ConfigError(f"{what}: {path} is nested too deeply") from None
    except ValueError:  # Python's integer-digits limit (a 5,000-digit number)
        raise ConfigError(_TOO_LONG.format(what=what, path=path)) from None


def load_json(path, what: str, expect: type | None = dict):
    """Parsed JSON of ``path`` (a ``expect`` at the top level, if given)."""
    text = read_text(path, what)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{what}: {path} is not valid JSON ({e})") from None
    except RecursionError:
        raise ConfigError(f"{what}: {path} is nested too deeply") from None
    except ValueError:  # Python's integer-digits limit (a 5,000-digit number)
        raise ConfigError(_TOO_LONG.format(what=what, path=path)) from None
    if expect is not None and not isinstance(data, expect):
        kind = {dict: "an object", list: "an array"}.get(expect, expect.__name__)
        raise ConfigError(f"{what}: {path} must hold {kind} at the top level")
    return data
