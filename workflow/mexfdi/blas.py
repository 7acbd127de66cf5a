"""numpy's own BLAS, for loops compiled with numba that must round as numpy does.

A compiled loop that multiplies through numba's ``np.dot`` calls scipy's BLAS, another build
whose kernels may sum in another order than the library numpy's ``@`` calls; compiling a loop
for speed would then change the last bits of whatever it computes (the identified models, and
every table downstream of them). This module binds the CBLAS ``dgemv`` and ``dgemm`` of the
library numpy itself is linked with, found through numpy's extension module (``dlsym``
searches a library's dependencies), and keeps each only if it reproduces numpy's own product
bit for bit: :func:`gemv` or :func:`gemm` is None otherwise (no such symbol, or another
convention), and callers keep their numpy loop.

numpy's ``x @ M`` for a vector ``x`` (n,) and a C-ordered ``M`` (n, p) is the row-major,
transposed ``dgemv`` with ``alpha = 1`` and ``beta = 0``; its ``A @ M`` for C-ordered ``A``
(m, n) and ``M`` (n, p) is the row-major ``dgemm`` of neither transposed. A compiled loop
calls them as::

    gemv(ROW_MAJOR, TRANS, n, p, 1.0, M.ctypes.data, p, x.ctypes.data, 1, 0.0,
         y.ctypes.data, 1)
    gemm(ROW_MAJOR, NO_TRANS, NO_TRANS, m, p, n, 1.0, A.ctypes.data, n, M.ctypes.data, p,
         0.0, out.ctypes.data, p)

References
----------
L. S. Blackford et al., "An updated set of Basic Linear Algebra Subprograms (BLAS)", *ACM
Trans. Math. Softw.* 28(2), 2002 (the CBLAS interface).
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit
from numpy._core import _multiarray_umath

__all__ = ["NO_TRANS", "ROW_MAJOR", "TRANS", "gemm", "gemv"]

#: CBLAS ``CblasRowMajor``, ``CblasNoTrans`` and ``CblasTrans``.
ROW_MAJOR, NO_TRANS, TRANS = 101, 111, 112

#: Name prefix and suffix of the CBLAS symbols of the libraries numpy ships with or is built
#: against, with their integer width: numpy's wheels link scipy-openblas with 64-bit integers
#: and suffixed names; a build against a system CBLAS has the plain names and 32-bit integers.
_SYMBOLS = (
    ("scipy_cblas_", "64_", ctypes.c_int64),
    ("cblas_", "64_", ctypes.c_int64),
    ("cblas_", "", ctypes.c_int),
)

#: Argument kinds of the two routines: e an enum (C int), i an integer of the library's width,
#: d a double, p a pointer.
_ARGS = {"dgemv": "eeiidpipidpi", "dgemm": "eeeiiidpipidpi"}


def _bind(routine: str, prefix: str, suffix: str, integer: type) -> Any | None:
    try:
        f = getattr(ctypes.CDLL(_multiarray_umath.__file__), prefix + routine + suffix)
    except (OSError, AttributeError):
        return None
    kinds = {"e": ctypes.c_int, "i": integer, "d": ctypes.c_double, "p": ctypes.c_void_p}
    f.argtypes = [kinds[c] for c in _ARGS[routine]]
    f.restype = None
    return f


@njit(cache=True)
def _matvec(g, M, x):  # pragma: no cover - compiled
    n, p = M.shape
    y = np.empty(p)
    g(ROW_MAJOR, TRANS, n, p, 1.0, M.ctypes.data, p, x.ctypes.data, 1, 0.0, y.ctypes.data, 1)
    return y


@njit(cache=True)
def _matmat(g, A, M):  # pragma: no cover - compiled
    m, n = A.shape
    p = M.shape[1]
    out = np.empty((m, p))
    g(ROW_MAJOR, NO_TRANS, NO_TRANS, m, p, n, 1.0, A.ctypes.data, n, M.ctypes.data, p, 0.0,
      out.ctypes.data, p)
    return out


def _full_mantissas(shape: tuple[int, ...], phase: float) -> np.ndarray:
    # Entries with full mantissas, so a different summation order shows in the last bits.
    return np.sin(np.arange(1.0, np.prod(shape) + 1.0) + phase).reshape(shape) * 1e3


def _reproduces(compiled: Callable[[Any, np.ndarray, np.ndarray], np.ndarray], g: Any,
                shapes: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...]) -> bool:
    """``compiled(g, a, b)`` equals numpy's ``a @ b`` bit for bit on operands of the given
    shapes (summation order differs between kernels from a few terms on, so the sizes span
    the kernels' unrolling)."""
    for sa, sb in shapes:
        a, b = _full_mantissas(sa, 0.0), _full_mantissas(sb, 0.5) / 7.0
        if compiled(g, a, b).tobytes() != (a @ b).tobytes():
            return False
    return True


def _first_reproducing(routine: str, check: Callable[[Any], bool]) -> Any | None:
    for prefix, suffix, integer in _SYMBOLS:
        g = _bind(routine, prefix, suffix, integer)
        if g is not None and check(g):
            return g
    return None


@functools.cache
def gemv() -> Any | None:
    """numpy's CBLAS ``dgemv`` as a ctypes function a compiled function can take as an
    argument, or None when it cannot be found or does not reproduce ``x @ M`` (module notes).
    """
    shapes = (((1,), (1, 1)), ((3,), (3, 2)), ((7,), (7, 7)), ((13,), (13, 20)),
              ((33,), (33, 17)))
    return _first_reproducing(
        "dgemv", lambda g: _reproduces(lambda f, x, M: _matvec(f, M, x), g, shapes))


@functools.cache
def gemm() -> Any | None:
    """numpy's CBLAS ``dgemm`` as a ctypes function a compiled function can take as an
    argument, or None when it cannot be found or does not reproduce ``A @ M`` (module notes).
    """
    shapes = (((1, 1), (1, 1)), ((3, 2), (2, 2)), ((10, 4), (4, 4)), ((57, 13), (13, 13)),
              ((220, 20), (20, 20)), ((5, 40), (40, 9)))
    return _first_reproducing("dgemm", lambda g: _reproduces(_matmat, g, shapes))
