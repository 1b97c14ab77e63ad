"""Compile the native kernel on first use and register it with XLA.

The shared library is built with the system C++ compiler (``$CXX``, default
``c++``) against the XLA FFI headers of the installed jaxlib
(``jax.ffi.include_dir()``), into a cache directory keyed by the sources
(:func:`source_digest`), the compiler and the jaxlib version: ``$GRANJAX_CACHE_DIR`` or
``$XDG_CACHE_HOME/granjax`` (default ``~/.cache/granjax``), ``native/<key>/``.
It is a plain shared library (no Python C API), so one build serves every
Python version. ``GRANJAX_NATIVE=0`` disables the native engine.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

import jax
import jaxlib

TARGET = "granjax_granular_evolve"
_SYMBOL = "GranjaxGranularEvolve"
_HERE = Path(__file__).resolve().parent
_SOURCES = ("granular_ffi.cc", "granular_core.h", "island_tree.h", "island_core.h")
_FLAGS = ("-O2", "-std=c++17", "-shared", "-fPIC", "-DNDEBUG", "-pthread", "-ffp-contract=off")
"""-ffp-contract=off: no multiply-add is fused into an FMA, on any CPU, so the kernel's
arithmetic is the one its source spells (and its own exp and log give the same bits
everywhere)."""


class NativeUnavailable(RuntimeError):
    """The native kernel cannot be built or loaded here (the message says why)."""


def cache_dir() -> Path:
    """Where built libraries are kept."""
    if os.environ.get("GRANJAX_CACHE_DIR"):
        return Path(os.environ["GRANJAX_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "granjax"


def _compiler() -> list[str]:
    command = shlex.split(os.environ.get("CXX", "c++"))
    if not command or shutil.which(command[0]) is None:
        raise NativeUnavailable(
            f"no C++ compiler found (tried {command[0] if command else '$CXX'!r}); install one "
            "(e.g. g++) or set CXX to build the native engine; the jax engine still works")
    return command


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """The first 16 hex digits of the SHA-256 of the kernel's sources: which kernel
    a result comes from (datasets and experiment pieces carry it)."""
    digest = hashlib.sha256()
    for name in _SOURCES:
        digest.update(name.encode() + b"\0" + (_HERE / name).read_bytes())
    return digest.hexdigest()[:16]


def build() -> Path:
    """Compile the kernel if no cached build matches; return the library's path."""
    if os.environ.get("GRANJAX_NATIVE", "1") == "0":
        raise NativeUnavailable("disabled by GRANJAX_NATIVE=0")
    ffi = getattr(jax, "ffi", None)
    if not all(hasattr(ffi, name) for name in ("ffi_call", "include_dir", "register_ffi_target")):
        raise NativeUnavailable(f"jax {jax.__version__} lacks the jax.ffi API the native engine "
                                "needs; upgrade jax")
    compiler = _compiler()
    include = jax.ffi.include_dir()
    digest = hashlib.sha256()
    for part in (*compiler, *_FLAGS, include, jaxlib.__version__, source_digest()):
        digest.update(part.encode() + b"\0")
    target = cache_dir() / "native" / digest.hexdigest()[:16] / "libgranjax_native.so"
    if target.exists():
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise NativeUnavailable(f"cannot create the build cache ({error}); set GRANJAX_CACHE_DIR "
                                "to a writable directory") from None
    with tempfile.TemporaryDirectory(dir=target.parent) as scratch:
        built = Path(scratch) / target.name
        command = [*compiler, *_FLAGS, "-isystem", include, "-o", str(built),
                   str(_HERE / "granular_ffi.cc")]
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.TimeoutExpired) as error:
            raise NativeUnavailable(f"compiling the native engine failed: {error}") from None
        if done.returncode != 0:
            raise NativeUnavailable("compiling the native engine failed:\n" + shlex.join(command)
                                    + "\n" + done.stderr[-4000:])
        os.replace(built, target)  # atomic: concurrent builds do not clash
    return target


@functools.lru_cache(maxsize=1)
def load() -> str | NativeUnavailable:
    """Build, load and register the kernel once per process: the FFI target name,
    or the reason it is unavailable."""
    try:
        library = ctypes.cdll.LoadLibrary(str(build()))
    except NativeUnavailable as reason:
        return reason
    except OSError as error:
        return NativeUnavailable(f"loading the native engine failed: {error}")
    jax.ffi.register_ffi_target(TARGET, jax.ffi.pycapsule(getattr(library, _SYMBOL)), platform="cpu")
    return TARGET
