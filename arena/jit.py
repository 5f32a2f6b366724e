"""Shared helpers of the camera's compiled kernels (numba)."""

from __future__ import annotations

import numba
from numba import types
from numba.extending import intrinsic


def compile_kernel(func):
    """numba's nopython JIT, cached on disk wherever numba finds a writable cache folder."""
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
