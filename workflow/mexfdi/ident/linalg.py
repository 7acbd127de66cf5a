"""Small dense least-squares problems of the identification routines.

Least squares on row spaces (the coefficient form of projections on a correlation factor),
triangular solves, the spectral radius and the real modal form. Operations large enough to be
threaded go through numpy, scipy only serves the rank-revealing and condition-estimate paths
(``docs/identification.md``, "BLAS threads").

References
----------
P. Van Overschee and B. De Moor, *Subspace Identification for Linear Systems*, Kluwer, 1996,
sec. 1.4 (projections of row spaces).
G. H. Golub and C. F. Van Loan, *Matrix Computations*, 4th ed., Johns Hopkins UP, 2013,
sec. 5.4 (complete orthogonal decomposition) and sec. 7.1-7.2 (eigenvector conditioning).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

__all__ = [
    "MODAL_COND",
    "QR_RCOND",
    "RCOND",
    "ModalForm",
    "RowBasis",
    "lstsq",
    "lstsq_rows",
    "modal_form",
    "oblique",
    "perp",
    "solve_lower",
    "solve_triangular",
    "spectral_radius",
]

Arr = NDArray[np.float64]

#: Relative cut-off for the small least-squares problems on a correlation factor. The factor
#: carries ~sqrt(eps) relative error in directions where the data are exactly collinear
#: (noise-free records); directions below this level are treated as null.
RCOND = 1e-8
#: Reciprocal condition (1-norm estimate) above which the row-space least squares on the
#: factor are done by an unpivoted numpy QR: two decades clear of the gelsy cut-off
#: :data:`RCOND`, so that on such a basis gelsy would not truncate either and both solve the
#: same full-rank problem.
QR_RCOND = 1e-6
#: Largest condition number of a modal basis :func:`modal_form` returns: a product carried
#: into modal coordinates and back loses about ``cond(V)·eps`` relative accuracy.
MODAL_COND = 1e6


def solve_triangular(r: Arr, b: Arr) -> Arr:
    """``r⁻¹ b`` for an upper-triangular ``r`` through numpy's BLAS.

    ``numpy.linalg.solve`` factors ``r`` as ``P L U``; on an upper-triangular matrix the
    partial pivoting exchanges no rows and ``L = I``, ``U = r`` exactly, so this is back
    substitution (scipy's ``solve_triangular`` would alternate the two BLAS thread pools).
    """
    return np.linalg.solve(r, b)


def solve_lower(lo: Arr, b: Arr) -> Arr:
    """``lo⁻¹ b`` for a lower-triangular ``lo`` (forward substitution, index-reversed)."""
    return solve_triangular(lo[::-1, ::-1], b[::-1])[::-1]


def lstsq(a: Arr, b: Arr) -> Arr:
    """Minimum-norm least squares ``a x ≈ b`` with the relative rank cut-off :data:`RCOND`."""
    # Complete orthogonal factorisation (QR with column pivoting) is rank revealing and
    # several times faster than the SVD-based driver on these small dense problems.
    return sla.lstsq(a, b, cond=RCOND, lapack_driver="gelsy", check_finite=False)[0]


def lstsq_rows(target: Arr, basis: Arr) -> Arr:
    """Coefficients ``Θ`` minimising ``‖target - Θ basis‖`` (row spaces)."""
    return lstsq(basis.T, target.T).T


class RowBasis:
    """Least squares onto the row space of ``basis`` (``k × c``, ``k <= c``).

    A numpy QR of ``basisᵀ`` when it is well conditioned (:data:`QR_RCOND`), otherwise
    the rank-revealing :func:`lstsq` (singular factors of noise-free data).
    """

    def __init__(self, basis: Arr) -> None:
        self.basis = basis
        self.q: Arr | None = None
        k = basis.shape[0]
        if 0 < k <= basis.shape[1]:
            q, r = np.linalg.qr(basis.T)
            d = np.abs(np.diag(r))
            if d.min() > 0.0:
                rc = sla.lapack.dtrcon(r, norm="1", uplo="U", diag="N")[0]
                if rc > QR_RCOND:
                    self.q, self.r = q, r

    def coefficients(self, target: Arr) -> Arr:
        """``Θ`` minimising ``‖target - Θ basis‖``."""
        if self.q is None:
            return lstsq_rows(target, self.basis)
        return solve_triangular(self.r, self.q.T @ target.T).T

    def project(self, target: Arr) -> Arr:
        """``target Π_basis`` (the fitted rows ``Θ basis``)."""
        if self.q is None:
            return lstsq_rows(target, self.basis) @ self.basis
        return (target @ self.q) @ self.q.T


def oblique(a: Arr, b: Arr, c: Arr, basis: RowBasis | None = None) -> Arr:
    """Oblique projection ``a /_b c`` of row spaces, in coefficient form.

    ``basis``: the :class:`RowBasis` of ``[b; c]`` if already built.
    """
    rb = RowBasis(np.vstack([b, c])) if basis is None else basis
    theta = rb.coefficients(a)
    return theta[:, b.shape[0] :] @ c


def perp(x: Arr, b: Arr | RowBasis) -> Arr:
    """``x Π_b^⊥``: remove the component of ``x`` in the row space of ``b``."""
    rb = b if isinstance(b, RowBasis) else RowBasis(b)
    return x - rb.project(x)


def spectral_radius(M: Arr) -> float:
    """Largest eigenvalue modulus of a square ``M`` (0 for an empty one)."""
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


@dataclass(frozen=True, eq=False)
class ModalForm:
    """Real modal form ``F V = V Λ`` of a square ``F`` (n × n).

    ``Λ`` is block diagonal: a real eigenvalue ``λ`` is a 1 × 1 block, a complex pair
    ``a ± ib`` (``b > 0``) the 2 × 2 block ``[[a, b], [-b, a]]`` on the columns ``p, q`` of
    ``V`` with ``p + iq`` the eigenvector of ``a + ib``. Row ``j`` of ``Λ`` has at most two
    entries, ``diag[j]`` on the diagonal and ``off[j]`` in column ``partner[j]`` (``j``
    itself, with ``off[j] = 0``, for a real eigenvalue).

    Attributes
    ----------
    V, V_inv : ndarray, shape (n, n)
    diag, off : ndarray, shape (n,)
    partner : ndarray of int64, shape (n,)
    """

    V: Arr
    V_inv: Arr
    diag: Arr
    off: Arr
    partner: NDArray[np.int64]

    def block_diagonal(self) -> Arr:
        """``Λ`` (n × n)."""
        n = self.diag.size
        lam = np.diag(self.diag)
        lam[np.arange(n), self.partner] += self.off
        return lam


def modal_form(F: Arr, max_cond: float = MODAL_COND) -> ModalForm | None:
    """The real modal form of ``F``, or None when its eigenvector basis is worse
    conditioned than ``max_cond`` (near-defective ``F``, e.g. a nilpotent ARX predictor).

    Parameters
    ----------
    F : ndarray, shape (n, n)
    max_cond : float
        Largest 2-norm condition number of ``V`` accepted.
    """
    n = F.shape[0]
    w, W = np.linalg.eig(F)
    V = np.empty((n, n))
    diag = w.real.copy()
    off = np.zeros(n)
    partner = np.arange(n, dtype=np.int64)
    j = 0
    while j < n:
        # LAPACK returns a real matrix's complex eigenvalues in adjacent conjugate pairs,
        # the one of positive imaginary part first.
        if w[j].imag == 0.0:
            V[:, j] = W[:, j].real
            j += 1
            continue
        if j + 1 == n or w[j].imag < 0.0 or w[j + 1] != np.conj(w[j]):
            return None
        V[:, j], V[:, j + 1] = W[:, j].real, W[:, j].imag
        off[j], off[j + 1] = w[j].imag, -w[j].imag
        partner[j], partner[j + 1] = j + 1, j
        j += 2
    if not np.isfinite(V).all() or np.linalg.cond(V) > max_cond:
        return None
    return ModalForm(V, np.linalg.inv(V), diag, off, partner)
