"""Compile a kernel's C++ source with the system compiler and load it (cached by source hash).

The shared object goes next to JAX's persistent compilation cache when the CLI has turned that
on (``<cache>/kernels/``; a second run loads it instead of compiling), else into a directory of
this process's own that is removed at exit (a library import never writes to the user's cache).
``-march=native``: the kernel runs where it was compiled. ``-ffp-contract=fast``: fused
multiply-adds, as XLA CPU emits them (where each of the two fuses a product differs: round-off).
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import jax

COMPILER_ENV = "CXX"
FLAGS = (
    "-O1",
    "-march=native",
    "-std=c++17",
    "-shared",
    "-fPIC",
    "-fno-math-errno",
    "-ffp-contract=fast",
    "-pthread",
)
_loaded: dict[str, str] = {}
_own_dir: Path | None = None


class BuildError(Exception):
    """No compiler, or the compiler refused the source (the message says which)."""


def compiler() -> str | None:
    return shutil.which(os.environ.get(COMPILER_ENV, "g++")) or shutil.which("c++")


def kernel_dir() -> Path:
    cache = getattr(jax.config, "jax_compilation_cache_dir", None)
    if cache:
        path = Path(cache).parent / "kernels"
        try:
            path.mkdir(parents=True, exist_ok=True)
            return path
        except OSError:
            pass
    global _own_dir
    if _own_dir is None:
        _own_dir = Path(tempfile.mkdtemp(prefix="hexajax-kernels-"))
        atexit.register(shutil.rmtree, _own_dir, True)
    return _own_dir


def load(source: str) -> str:
    """The XLA FFI target name of ``source``'s handler, compiled once per source and flags and
    registered with XLA."""
    cxx = compiler()
    if cxx is None:
        raise BuildError("no C++ compiler (g++ or c++; set CXX)")
    digest = hashlib.sha256("\n".join([cxx, *FLAGS, source]).encode()).hexdigest()[:24]
    if digest in _loaded:
        return _loaded[digest]
    directory = kernel_dir()
    target = directory / f"hj_{digest}.so"
    if not target.exists():
        _compile(cxx, source, directory, digest, target)
    lib = ctypes.CDLL(str(target))
    name = f"hexajax_{digest}"
    jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(lib.hj_ffi), platform="cpu")
    _loaded[digest] = name
    return name


def _compile(cxx, source, directory, digest, target):
    """Compile to ``target`` (atomically: a concurrent process sees all of it or none), with
    glibc's vector math where the machine has it, else without."""
    src = directory / f"hj_{digest}.{os.getpid()}.cpp"
    tmp = directory / f"hj_{digest}.{os.getpid()}.so"
    src.write_text(source)
    try:
        for extra in (["-DHJ_MVEC", "-lmvec"], []):
            command = [cxx, *FLAGS, "-I", jax.ffi.include_dir(), str(src), "-o", str(tmp), *extra]
            done = subprocess.run(command, capture_output=True, text=True)
            if done.returncode == 0:
                os.replace(tmp, target)
                return
        first = (done.stderr.strip().splitlines() or ["(no message)"])[0]
        raise BuildError(f"{cxx} failed: {first}")
    finally:
        src.unlink(missing_ok=True)
        tmp.unlink(missing_ok=True)
