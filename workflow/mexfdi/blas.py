"""numpy's own BLAS, for loops compiled with numba that must round as numpy does.

A compiled loop that multiplies through numba's ``np.dot`` calls scipy's BLAS, another build
whose kernels may sum in another order than the library numpy's ``@`` calls; compiling a loop
for speed would then change the last bits of whatever it computes (the identified models, and
every table downstream of them). This module binds the CBLAS ``dgemv`` of the library numpy
itself is linked with, found through numpy's extension module (``dlsym`` searches a library's
dependencies), and keeps it only if it reproduces numpy's vector-matrix product ``x @ M`` bit
for bit: :func:`gemv` is None otherwise (no such symbol, or another convention), and callers
keep their numpy loop.

numpy's ``x @ M`` for a vector ``x`` (n,) and a C-ordered ``M`` (n, p) is the row-major,
transposed ``dgemv`` with ``alpha = 1`` and ``beta = 0``; a compiled loop calls it as::

    gemv(ROW_MAJOR, TRANS, n, p, 1.0, M.ctypes.data, p, x.ctypes.data, 1, 0.0,
         y.ctypes.data, 1)

References
----------
L. S. Blackford et al., "An updated set of Basic Linear Algebra Subprograms (BLAS)", *ACM
Trans. Math. Softw.* 28(2), 2002 (the CBLAS interface).
"""

from __future__ import annotations

import ctypes
import functools
from typing import Any

import numpy as np
from numba import njit
from numpy._core import _multiarray_umath

__all__ = ["ROW_MAJOR", "TRANS", "gemv"]

#: CBLAS ``CblasRowMajor`` and ``CblasTrans``.
ROW_MAJOR, TRANS = 101, 112

#: ``dgemv`` symbols of the libraries numpy ships with or is built against, with their integer
#: width: numpy's wheels link scipy-openblas with 64-bit integers and suffixed names; a build
#: against a system CBLAS has the plain name and 32-bit integers.
_SYMBOLS = (
    ("scipy_cblas_dgemv64_", ctypes.c_int64),
    ("cblas_dgemv64_", ctypes.c_int64),
    ("cblas_dgemv", ctypes.c_int),
)


def _bind(name: str, integer: type) -> Any | None:
    try:
        f = getattr(ctypes.CDLL(_multiarray_umath.__file__), name)
    except (OSError, AttributeError):
        return None
    ptr, dbl, enum = ctypes.c_void_p, ctypes.c_double, ctypes.c_int
    f.argtypes = [enum, enum, integer, integer, dbl, ptr, integer, ptr, integer, dbl, ptr,
                  integer]
    f.restype = None
    return f


@njit(cache=True)
def _matvec(g, M, x):  # pragma: no cover - compiled
    n, p = M.shape
    y = np.empty(p)
    g(ROW_MAJOR, TRANS, n, p, 1.0, M.ctypes.data, p, x.ctypes.data, 1, 0.0, y.ctypes.data, 1)
    return y


def _reproduces_numpy(g: Any) -> bool:
    """``g`` gives numpy's ``x @ M`` bit for bit on products of several shapes (summation
    order differs between kernels from a few terms on, so the sizes span the kernels'
    unrolling)."""
    for n, p in ((1, 1), (3, 2), (7, 7), (13, 20), (33, 17)):
        # Entries with full mantissas, so a different summation order shows in the last bits.
        M = np.sin(np.arange(1.0, n * p + 1.0)).reshape(n, p) * 1e3
        x = np.cos(np.arange(1.0, n + 1.0)) / 7.0
        if not np.array_equal(_matvec(g, M, x).view(np.uint64), (x @ M).view(np.uint64)):
            return False
    return True


@functools.cache
def gemv() -> Any | None:
    """numpy's CBLAS ``dgemv`` as a ctypes function a compiled function can take as an
    argument, or None when it cannot be found or does not reproduce ``x @ M`` (module notes).
    """
    for name, integer in _SYMBOLS:
        g = _bind(name, integer)
        if g is not None and _reproduces_numpy(g):
            return g
    return None
