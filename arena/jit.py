"""Shared helpers of the camera's compiled kernels (numba)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numba
from numba import types
from numba.extending import intrinsic

# The files the kernels are compiled from: a kernel inlines the compiled functions it calls,
# from whichever of these files they come.
KERNEL_SOURCES = tuple(Path(__file__).with_name(name) for name in ("imaging.py", "jit.py", "raycast.py"))


def kernel_sources_digest() -> bytes:
    """SHA-256 over the kernel files' names and contents."""
    digest = hashlib.sha256()
    for path in KERNEL_SOURCES:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.digest()


try:
    from numba.core.caching import CacheImpl, _CacheLocator
except ImportError:  # another numba: its own locators, stamped with each kernel's file alone
    CacheImpl = None
else:

    class KernelSourcesLocator(_CacheLocator):
        """Where numba's own locators would cache an arena kernel, with a source stamp over
        every kernel file (:data:`KERNEL_SOURCES`): numba stamps a kernel with its own file
        only, so an edit of a function it inlines from another file would leave it stale."""

        def __init__(self, inner: _CacheLocator) -> None:
            self._inner = inner

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return self._inner.get_source_stamp(), kernel_sources_digest()

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        _delegating = False  # another locator that delegates as this one does must not loop

        @classmethod
        def from_function(cls, py_func, py_file):
            """A locator for a function of a kernel file, when all of them are files that can
            be read (not in a zip); else None, and numba's own locators take over."""
            if cls._delegating or not all(path.is_file() for path in KERNEL_SOURCES):
                return None
            if Path(py_file).resolve() not in {path.resolve() for path in KERNEL_SOURCES}:
                return None
            cls._delegating = True
            try:
                for locator_class in CacheImpl._locator_classes:
                    if locator_class is not cls:
                        inner = locator_class.from_function(py_func, py_file)
                        if inner is not None:
                            return cls(inner)
            finally:
                cls._delegating = False
            return None

    if not any(c.__name__ == "KernelSourcesLocator" for c in CacheImpl._locator_classes):
        CacheImpl._locator_classes.insert(0, KernelSourcesLocator)


def compile_kernel(func):
    """numba's nopython JIT, cached on disk wherever numba finds a writable cache folder, the
    cache stamped with every kernel file (:class:`KernelSourcesLocator`; numba's own stamp
    when ``NUMBA_CACHE_LOCATOR_CLASSES`` names the locators)."""
    options = {"nogil": True, "error_model": "numpy"}  # numpy: x / 0 gives inf, as in NumPy
    try:
        return numba.njit(cache=True, **options)(func)
    except RuntimeError:  # no writable cache folder (read-only install and home): compile per process
        return numba.njit(**options)(func)


@intrinsic
def fma(typingctx, a, b, c):
    """``a * b + c`` with a single rounding (LLVM's ``fma``), on every CPU; all three of one
    float type (float32 or float64)."""
    if not (isinstance(a, types.Float) and a == b == c):
        return None
    signature = a(a, b, c)

    def codegen(context, builder, sig, args):
        return builder.fma(*args)

    return signature, codegen
