"""Reading files that come from outside hexajax's control: the user's configs and gains files,
and the state files of a run directory that a crash, a full disk or a person may have damaged.

Every failure is one ``ConfigError`` line that names the file and what is wrong with it
(missing, a directory, unreadable, too large, binary, malformed, nested too deep), never a
traceback.
"""

from __future__ import annotations

import json
import os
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
    data = read_head(path, what, max_bytes + 1)
    if len(data) > max_bytes:
        raise ConfigError(f"{what}: {path} is larger than {max_bytes // 2**20} MiB")
    return data


def read_head(path, what: str, count: int) -> bytes:
    """The first ``count`` bytes of the regular file ``path`` (a flight log's magic number);
    ``what`` names it in the message."""
    path = Path(path)
    try:
        # O_NONBLOCK: a FIFO opens at once (a blocking open would hold Ctrl-C with it forever)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        with open(fd, "rb") as f:
            mode = os.fstat(fd).st_mode
            if stat.S_ISDIR(mode):
                raise ConfigError(f"{what}: {path} is a directory, not a file")
            if not stat.S_ISREG(mode):  # a FIFO or device would block the read forever
                raise ConfigError(f"{what}: {path} is not a regular file")
            os.set_blocking(fd, True)
            return f.read(count)
    except IsADirectoryError:
        raise ConfigError(f"{what}: {path} is a directory, not a file") from None
    except FileNotFoundError:
        raise ConfigError(f"{what}: file not found: {path}") from None
    except PermissionError:
        raise ConfigError(f"{what}: {path} is not readable (permission denied)") from None
    except OSError as e:
        raise ConfigError(f"{what}: cannot read {path} ({e.strerror or e})") from None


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
        names: dict[type, str] = {dict: "an object", list: "an array"}
        kind = names.get(expect, expect.__name__)
        raise ConfigError(f"{what}: {path} must hold {kind} at the top level")
    return data


# Keys of a config whose value names a file: read relative to the config that names it, so
# that a config means the same files from whichever directory it is run.
CONFIG_PATHS = (("px4", "params"),)


def load_config(path, what: str = "--config") -> dict:
    """A TOML config with every file it names (``CONFIG_PATHS``) made absolute, relative to the
    config's own directory (an absolute path stays as it is)."""
    doc = load_toml(path, what)
    base = Path(path).absolute().parent
    for table, key in CONFIG_PATHS:
        t = doc.get(table)
        if isinstance(t, dict) and isinstance(t.get(key), str) and t[key].strip():
            t[key] = str(base / Path(t[key]).expanduser())
    return doc


def sha256(path, what: str) -> str:
    import hashlib

    return hashlib.sha256(read_bytes(path, what)).hexdigest()


def check_inputs(doc: dict, files=(), what: str = "inputs") -> dict[str, str]:
    """{path: SHA-256} of the files a config reads (``CONFIG_PATHS``, and ``files``: those named
    elsewhere in it, such as a sweep's gains files), which a resumable run
    records in its config (``inputs``) as part of its identity: a recorded input that has
    changed since is one ConfigError line naming it, so that a resumed run never mixes the
    values of two versions of a file."""
    now = {}
    for table, key in CONFIG_PATHS:
        t = doc.get(table)
        if isinstance(t, dict) and isinstance(t.get(key), str):
            now[t[key]] = sha256(t[key], f"{table}.{key}")
    for path in files:
        now[str(path)] = sha256(path, str(path))
    recorded = doc.get("inputs", {})
    if not isinstance(recorded, dict) or not all(isinstance(v, str) for v in recorded.values()):
        raise ConfigError(
            f"{what}: expected a table of file SHA-256 digests (hexajax records "
            f"it), got {recorded!r}"
        )
    for name, digest in recorded.items():
        if name in now and now[name] != digest:
            raise ConfigError(
                f"{what}: {name} has changed since this run started (SHA-256 "
                f"{digest[:12]}…, now {now[name][:12]}…): restore it, or start a "
                "new run"
            )
    return now


def record_inputs(doc: dict, files=()) -> None:
    """``doc["inputs"]`` = ``check_inputs`` of it (refusing a changed file), only where the
    config reads a file: a config that reads none keeps the identity it always had (a run
    started before inputs were recorded still resumes)."""
    digests = check_inputs(doc, files)
    if digests:
        doc["inputs"] = digests
    else:
        doc.pop("inputs", None)
