"""Output directories: checked before any work, written whole or not at all, replaced only when
hexajax wrote them, and used by one process at a time.

- ``check_out`` validates ``--out`` before anything is compiled or flown: an existing file, a
  parent that is a file or not writable, a name too long for the file system, or ``--force`` on
  a directory that hexajax did not write (no ``MARKER``), on the working directory, one of its
  parents, the home directory or a file-system root — each is one ``OutputError`` line; so is an
  ``--out`` that another hexajax process is using (``claim``).
- ``claim`` (every writer: simulate, reproduce, certify, tune, sweep, export) holds an exclusive
  ``flock`` on ``.NAME.hexajax.lock`` beside ``--out`` for as long as the process writes it: a
  second process is refused before it deletes, stages or replaces anything. The lock file is
  removed when the claim ends; one left by a killed process holds no lock (the kernel releases
  it with the process) and is reused.
- ``staged`` (simulate, reproduce, certify) writes into a hidden sibling (a unique ``mkdtemp``
  name) that becomes ``--out`` only once complete; siblings left by a killed run (their process
  is gone) are removed on the next run.
- ``fresh`` (tune, sweep) creates a resumable run directory under a claim.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import socket
import tempfile
from pathlib import Path

from hexajax import interrupt
from hexajax.errors import ConfigError, OutputError, OutputExistsError

MARKER = ".hexajax"  # JSON file in every directory hexajax writes: what --force may replace
LOCK_SUFFIX = ".hexajax.lock"  # .NAME.hexajax.lock beside --out: its claim
LOCK_TEXT = b"hexajax lock (an flock on this file claims the output beside it)\n"
STAGING_SUFFIX = ".part"
NAME_MAX = 255  # bytes per path component (ext4, xfs, btrfs, tmpfs)
PATH_MAX = 4000


def _version() -> str:
    from hexajax import __version__

    return __version__


def is_hexajax_dir(path: Path) -> bool:
    marker = Path(path) / MARKER
    return marker.is_file() and not marker.is_symlink()


def _check_name(out: Path) -> None:
    text = os.fsencode(str(out))
    if len(text) > PATH_MAX:
        raise OutputError(f"--out: the path is longer than {PATH_MAX} bytes")
    for i, part in enumerate(out.parts):
        # the last part also names the lock file beside it (.NAME.hexajax.lock)
        limit = NAME_MAX - (1 + len(LOCK_SUFFIX) if i == len(out.parts) - 1 else 0)
        if len(os.fsencode(part)) > limit:
            raise OutputError(
                f"--out: the name {part[:24]!r}… is {len(os.fsencode(part))} bytes long; "
                f"at most {limit} here (a file system allows {NAME_MAX}, and hexajax names its "
                "lock after it)"
            )


def _check_creatable(out: Path) -> None:
    ancestor = out.absolute().parent
    while not ancestor.exists() and not ancestor.is_symlink():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(f"--out: cannot create {out}: {ancestor} is a file, not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(f"--out: cannot create {out}: {ancestor} is not writable")


def check_replaceable(out: Path, inputs=()) -> None:
    """Refuse to let ``--force`` delete anything but a directory that hexajax wrote, or one that
    holds an input of the run (``inputs``: the config, gains files)."""
    if Path(out).is_symlink():
        raise OutputError(
            f"--out: {out} is a symbolic link; --force never replaces one "
            "(name the directory itself)"
        )
    resolved = Path(out).resolve()
    cwd = Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise OutputError(
            f"--out: {out} is the working directory or one of its parents; "
            "--force never replaces it"
        )
    if resolved == Path.home().resolve() or resolved == Path(resolved.anchor):
        raise OutputError(
            f"--out: {out} is the home directory or a file-system root; --force never replaces it"
        )
    if not is_hexajax_dir(out):
        raise OutputError(
            f"--out: {out} was not written by hexajax (no {MARKER} marker in it); --force "
            "replaces only hexajax's own output directories: choose another --out"
        )
    for path in inputs:
        if path and (resolved == Path(path).resolve() or resolved in Path(path).resolve().parents):
            raise OutputError(
                f"--out: {out} holds {path}, an input of this run; --force would delete it"
            )


def check_out(
    out, force: bool = False, resume: bool = False, resumable: bool = False, inputs=()
) -> Path:
    """``out`` as a Path if the command may write it as asked; one OutputError line if not.
    ``resumable``: the command has ``--resume`` (named in the message); ``inputs``: files the
    run reads, which ``--force`` must not delete."""
    if not str(out).strip():
        raise OutputError("--out: must name a directory, got an empty string")
    out = Path(out)
    _check_name(out)
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise OutputError(f"--out: {out} exists and is not a directory")
        if resume:
            check_not_in_use(out)  # now, not after the command announced its compile
            return out
        if not force:
            if not is_hexajax_dir(out):  # --force could not replace it either
                raise OutputExistsError(
                    f"--out: {out} already exists and was not written by "
                    "hexajax: choose another --out"
                )
            hint = (
                "--resume to continue it, --force to replace it"
                if resumable
                else ("--force to replace it")
            )
            raise OutputExistsError(f"--out: {out} already exists (use {hint})")
        check_replaceable(out, inputs)
        check_not_in_use(out)
        return out
    if resume:
        raise OutputError(f"--resume: {out} does not exist")
    _check_creatable(out)
    check_not_in_use(out)  # another process may be staging it
    return out


def _write_marker(directory: Path, command: str) -> None:
    info = dict(hexajax=_version(), command=command, pid=os.getpid(), host=socket.gethostname())
    (directory / MARKER).write_text(json.dumps(info) + "\n")


def umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _mkdir(path: Path, **kwargs) -> None:
    try:
        path.mkdir(**kwargs)
    except OSError as e:
        raise OutputError(f"--out: cannot create {path} ({e.strerror or e})") from None


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale_staging(out: Path) -> list[Path]:
    """Remove the hidden staging siblings of ``out`` whose writer on this host is gone (a run
    killed by SIGKILL or a power cut); returns what was removed."""
    removed = []
    from hexajax.userfiles import load_json

    for path in Path(out).parent.glob(f".{Path(out).name}.*{STAGING_SUFFIX}"):
        try:  # load_json never blocks on a FIFO named like our marker
            info = load_json(path / MARKER, "staging")
            stale = info["host"] == socket.gethostname() and not _process_alive(int(info["pid"]))
        except (ConfigError, ValueError, KeyError, TypeError):
            continue  # not ours, or not readable: leave it
        if stale and path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


@contextlib.contextmanager
def staged(out, force: bool = False, command: str = "", inputs=()):
    """Yield a fresh hidden directory that becomes ``out`` only if the block succeeds; ``out``
    is claimed for the whole block."""
    out = check_out(out, force=force, inputs=inputs)
    _mkdir(out.parent, parents=True, exist_ok=True)
    with claim(out):
        remove_stale_staging(out)
        try:
            tmp = Path(
                tempfile.mkdtemp(prefix=f".{out.name}.", suffix=STAGING_SUFFIX, dir=out.parent)
            )
        except OSError as e:
            raise OutputError(f"--out: cannot write in {out.parent} ({e.strerror or e})") from None
        remove = functools.partial(shutil.rmtree, tmp, ignore_errors=True)
        interrupt.cleanups.append(remove)  # an exit that cannot wait for the block leaves nothing
        try:
            os.chmod(tmp, 0o777 & ~umask())  # like any directory the user creates (mkdtemp: 0700)
            _write_marker(tmp, command)
            yield tmp
            with interrupt.critical():  # an exit at once never falls between the two
                if out.exists() or out.is_symlink():  # it may have appeared while we ran
                    if not force:
                        raise OutputExistsError(
                            f"--out: {out} appeared while this run wrote it; nothing was replaced"
                        )
                    check_replaceable(out, inputs)
                    shutil.rmtree(out)
                os.replace(tmp, out)
        except BaseException:
            remove()
            raise
        finally:
            interrupt.cleanups.remove(remove)


def fresh(out, force: bool = False, command: str = "", inputs=()) -> Path:
    """Create ``out`` for a resumable job (tune, sweep); an existing one only with ``force``,
    and only if hexajax wrote it. The caller holds ``claim(out)``."""
    out = check_out(out, force=force, resumable=True, inputs=inputs)
    if out.exists():
        shutil.rmtree(out)
    _mkdir(out, parents=True)
    _write_marker(out, command)
    return out


_held: set[Path] = set()  # the claims this process holds


def lock_path(out) -> Path:
    """The lock file of the output ``out``: a hidden sibling, so that it exists before ``out``
    does and survives ``out`` being replaced."""
    out = Path(out).resolve()  # one lock per directory, however it is named (a symlink too)
    return out.parent / f".{out.name}{LOCK_SUFFIX}"


def _in_use(out) -> OutputError:
    return OutputError(
        f"--out: {out} is in use by another hexajax process; wait for it to finish or stop it first"
    )


def check_not_in_use(out) -> None:
    """Refuse an output another process holds (``claim``), without creating anything: the claim
    itself, taken later, is what decides a race."""
    import fcntl

    if lock_path(out) in _held:
        return
    try:
        fd = os.open(lock_path(out), os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
    except OSError:  # never claimed (or not ours to open): nothing to check
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise _in_use(out) from None
    finally:
        os.close(fd)  # releases the probe's lock


@contextlib.contextmanager
def claim(out):
    """Hold the exclusive claim on the output ``out`` (a directory or a file) for the block;
    OutputError if another process holds it. The kernel releases it with the process, however
    the process ends."""
    import fcntl
    import stat

    path = lock_path(out)
    _mkdir(path.parent, parents=True, exist_ok=True)
    while True:
        try:
            fd = os.open(path, os.O_CREAT | os.O_RDWR | os.O_NOFOLLOW | os.O_NONBLOCK, 0o666)
        except OSError as e:
            raise OutputError(
                f"--out: cannot create the lock file {path} ({e.strerror or e})"
            ) from None
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise OutputError(
                    f"--out: {path} is not a regular file; hexajax keeps its lock there: remove it"
                )
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise _in_use(out) from None
        except BaseException:
            os.close(fd)
            raise
        try:  # the holder before us may have removed the file after we opened it: retry
            same = os.path.samestat(os.fstat(fd), os.stat(path, follow_symlinks=False))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    content = os.pread(fd, len(LOCK_TEXT) + 1, 0)
    if content and not content.startswith(LOCK_TEXT):  # a file of the user's by that name
        os.close(fd)
        raise OutputError(
            f"--out: {path} exists and was not written by hexajax (hexajax keeps "
            "the lock of --out under that name): move it"
        )
    if not content:
        os.pwrite(fd, LOCK_TEXT, 0)
    _held.add(path)

    def release():
        if path not in _held:  # released already (the main thread and an exit at once race)
            return
        _held.discard(path)
        try:
            os.unlink(path)  # while still held: whoever opened it before retries
        except OSError:
            pass

    interrupt.cleanups.append(release)
    try:
        yield
    finally:
        interrupt.cleanups.remove(release)
        release()
        os.close(fd)


lock = claim  # a run directory's lock is its claim
