"""The CLI's persistent compilation cache: on by default in its own directory, off with
--no-cache or HEXAJAX_NO_CACHE, and a damaged entry is one warning line, never a failure.

The CLI runs in subprocesses (jax's cache settings are global to a process)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ARGS = ["simulate", "--duration", "0.5", "--force", "--out"]


def _hexajax(args, cache: Path, **env):
    environ = {k: v for k, v in os.environ.items() if k != "HEXAJAX_NO_CACHE"}
    environ |= {"HEXAJAX_CACHE_DIR": str(cache), "JAX_PLATFORMS": "cpu", **env}
    code = "import sys; from hexajax.cli import entry; sys.exit(entry())"
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        env=environ,
        capture_output=True,
        text=True,
        timeout=600,
    )


def _entries(cache: Path) -> list[Path]:
    return sorted(cache.glob("jax-*/*-cache"))


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """A cache filled by one run (the first run compiles and stores)."""
    d = tmp_path_factory.mktemp("cache")
    r = _hexajax([*ARGS, str(d / "run1")], d / "cache")
    assert r.returncode == 0, r.stderr
    assert _entries(d / "cache"), "the first run stored its compiled functions"
    return d


def test_cache_can_be_switched_off(tmp_path, monkeypatch):
    r = _hexajax([*ARGS, str(tmp_path / "a"), "--no-cache"], tmp_path / "c1")
    assert r.returncode == 0, r.stderr
    assert not _entries(tmp_path / "c1")
    from hexajax import compile_cache

    for value, off in (("1", True), ("yes", True), ("0", False), ("", False)):
        monkeypatch.setenv("HEXAJAX_NO_CACHE", value)
        assert compile_cache.disabled_by_env() is off
    monkeypatch.setenv("HEXAJAX_NO_CACHE", "1")
    assert compile_cache.enable() is None  # and jax's settings are left alone


def test_damaged_entries_are_a_warning_and_are_replaced(filled):
    cache = filled / "cache"
    entries = _entries(cache)
    for e in entries:
        data = e.read_bytes()
        e.write_bytes(data[: len(data) // 3])  # truncated, as by a full disk or a killed write
    r = _hexajax([*ARGS, str(filled / "run2")], cache)
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stderr.splitlines() if "compilation cache" in line]
    assert len(lines) == 1 and "damaged" in lines[0] and "Traceback" not in r.stderr, r.stderr
    from jax._src import compilation_cache as cc

    assert len(_entries(cache)) == len(entries)  # the unreadable ones replaced by fresh ones
    for e in _entries(cache):
        cc.extract_executable_and_time(cc.decompress_executable(e.read_bytes()))
    r = _hexajax([*ARGS, str(filled / "run3")], cache)
    assert r.returncode == 0 and "damaged" not in r.stderr, r.stderr
