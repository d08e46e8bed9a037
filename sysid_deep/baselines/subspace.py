"""Numerical kernels of subspace identification, for :class:`~sysid_deep.N4SID`.

The steps of Van Overschee & De Moor's robust combined algorithm as functions on
matrices (the estimator's module docstring lists the steps): the block Hankel
factorisation (QR, or Cholesky of its Gram matrix), the weighted SVD and its fast
form for many outputs, ``B``/``D`` least squares, the Kalman gain from the Riccati
equation, and the LTI recursion used for prediction and simulation. Section and
equation references are to VODM (1996).
"""

import math
import warnings

import numpy as np
import scipy.linalg as sla
from numpy.lib.stride_tricks import sliding_window_view
from scipy.signal import lfilter

from ..exceptions import DataError, warn_external

# Relative size below which a singular value counts as round-off. Used for the order
# rule (no gap among round-off values is a "system" gap) and for rank warnings.
_RANK_RTOL = 1e3 * np.finfo(float).eps
# Reciprocal condition of the input Hankel block below which the inputs are declared
# not persistently exciting: past it the oblique projection is a division by noise.
_PE_RCOND = 1e-10
# Above this many rows (block_rows * ny) of the projection the SVD's singular vectors
# and the rank-revealing least squares dominate the run time; cheaper forms are used.
_FULL_SVD_ROWS = 120


def _check_inputs(U):
    """Name the input at fault when the inputs are not persistently exciting."""
    nu = U.shape[1]
    span = np.ptp(U, axis=0)
    for k in range(nu):
        if span[k] == 0.0:
            raise DataError(
                f"input u{k + 1} is constant: a constant input is not persistently exciting "
                "and its effect cannot be separated from the initial state; remove it"
            )
    if nu > 1:
        Uc = U - U.mean(axis=0)
        Uc = Uc / np.linalg.norm(Uc, axis=0)
        sv = np.linalg.svd(Uc, compute_uv=False)
        if sv[-1] < 1e-8 * sv[0]:
            raise DataError(
                f"the {nu} inputs are collinear (rank {int(np.sum(sv > 1e-8 * sv[0]))} after "
                "removing their means): B and D cannot be identified; drop dependent inputs"
            )


def _hankel_lq(U, Y, s, factorization="auto", lengths=None):
    """Lower-triangular ``L`` with ``H H' = L L'`` for the scaled block Hankel ``H``.

    Rows of ``H`` are ``[U_{0|2s-1}; Y_{0|2s-1}]`` (VODM's order), scaled by
    ``1/sqrt(j)`` so that products of rows of ``L`` are sample covariances. Returns
    ``(L, method)`` with ``method`` "cholesky" or "qr".

    With ``lengths`` the rows of ``U`` and ``Y`` are several experiments end to end,
    and ``H`` is the block Hankel matrices of the experiments side by side (VODM
    section 4.4; MATLAB's ``n4sid`` on multi-experiment data): ``j`` is their total
    number of columns, and no column spans two experiments.

    "auto" forms the Gram matrix ``H H'`` from its block-Hankel structure in
    ``O(N (nu + ny)^2 s)`` operations and factorises it by Cholesky, as SLICOT's
    ``ALG='C'``; the Gram squares the condition number, so when a relative pivot falls
    below ``1e-8`` (noise-free or nearly dependent data, where only the QR is
    accurate) it falls back to the QR of the transposed Hankel matrix.
    """
    N, ny = Y.shape
    nu = 0 if U is None else U.shape[1]
    Z = Y if nu == 0 else np.hstack([U, Y])
    parts = [Z] if lengths is None else np.split(Z, np.cumsum(lengths)[:-1])
    j = sum(part.shape[0] - 2 * s + 1 for part in parts)
    if factorization == "auto" and j >= 2 * s * (nu + ny):
        L = _gram_cholesky(parts, s, nu, j)
        if L is not None:
            return L, "cholesky"
    return _qr_factor(parts, s, nu, j), "qr"


def _column_order(s, nu, ny):
    """Permutation from lag-major columns (lag k, channel c) to ``[U_{0|2s-1}, Y_{0|2s-1}]``."""
    p = nu + ny
    lag = np.arange(2 * s)
    u_cols = (lag[:, None] * p + np.arange(nu)[None, :]).ravel()
    y_cols = (lag[:, None] * p + nu + np.arange(ny)[None, :]).ravel()
    return np.concatenate([u_cols, y_cols])


def _qr_factor(parts, s, nu, j):
    p = parts[0].shape[1]
    K = 2 * s
    ncol = K * p
    # Fortran order so that LAPACK factorises in place without a copy; the lag-major
    # window (j, K, p) is permuted to the [U; Y] column order while it is copied (the
    # windows of each experiment in turn).
    Ht = np.empty((j, ncol), order="F")
    row = 0
    for Z in parts:
        jk = Z.shape[0] - K + 1
        win = sliding_window_view(Z, K, axis=0).transpose(0, 2, 1).reshape(jk, ncol)
        Ht[row : row + jk] = win[:, _column_order(s, nu, p - nu)]
        row += jk
    Ht *= 1.0 / math.sqrt(j)
    qr, _, _, info = sla.lapack.dgeqrf(Ht, overwrite_a=1)
    if info != 0:  # pragma: no cover - only on invalid arguments
        raise np.linalg.LinAlgError(f"QR of the Hankel matrix failed (LAPACK info={info})")
    k = min(j, ncol)
    L = np.zeros((ncol, ncol))
    L[:, :k] = np.triu(qr[:k]).T
    return L


def _gram_cholesky(parts, s, nu, j):
    """Cholesky factor of the structured Gram matrix, or None when it is ill-conditioned.

    ``parts``: the experiments (their Gram matrices add up); ``j``: their columns in all.
    """
    p = parts[0].shape[1]
    K = 2 * s
    G = _gram(parts[0], s, nu, parts[0].shape[0] - K + 1)
    for Z in parts[1:]:
        G += _gram(Z, s, nu, Z.shape[0] - K + 1)
    G /= j
    diag = np.diag(G).copy()
    # An identically zero channel (a zero row of H) makes the Gram singular without
    # making the problem ill-posed: factorise the rest and give it a zero row of L.
    live = diag > 0
    Gl = G if live.all() else G[np.ix_(live, live)]
    # potrf on the (symmetric) transpose works in place in Fortran order: no copies.
    R, info = sla.lapack.dpotrf(Gl.T, lower=0, clean=1, overwrite_a=1)
    if info != 0 or not np.all(np.diag(R) ** 2 > 1e-8 * diag[live]):
        return None
    if live.all():
        return R.T
    L = np.zeros_like(G)
    L[np.ix_(live, live)] = R.T
    return L


def _gram(Z, s, nu, j):
    """``H H'`` (unscaled) of one experiment's block Hankel matrix of ``j`` columns, from its structure."""
    p = Z.shape[1]
    K = 2 * s
    # Block (k, k + d) of the Gram is sum_{t<j} z(t + k) z(t + k + d)'. The first
    # block row costs one product; every later block follows from the one above and
    # to the left by adding z(j + k) z(j + k + d)' and removing z(k) z(k + d)'.
    Z0t = np.ascontiguousarray(Z[:j].T)
    G0 = np.stack([Z0t @ Z[d: d + j] for d in range(K)])  # K BLAS products, no Hankel copy
    a = np.zeros((2 * K, p))
    b = np.zeros((2 * K, p))
    a[: K - 1] = Z[j: j + K - 1]
    b[: K - 1] = Z[: K - 1]
    idx = np.arange(K - 1)[:, None] + np.arange(K)[None, :]  # i + d
    corr = np.einsum("ip,idq->idpq", a[: K - 1], a[idx]) - np.einsum("ip,idq->idpq", b[: K - 1], b[idx])
    cum = np.zeros((K, K, p, p))
    np.cumsum(corr, axis=0, out=cum[1:])
    blocks = G0[None] + cum  # blocks[k, d] = Gram block (k, k + d) where k + d < K
    Gb = np.empty((K, K, p, p))
    kk, dd = np.nonzero(np.arange(K)[:, None] + np.arange(K)[None, :] < K)
    Gb[kk, kk + dd] = blocks[kk, dd]
    low = dd > 0
    Gb[kk[low] + dd[low], kk[low]] = np.swapaxes(blocks[kk[low], dd[low]], -1, -2)
    # [U_{0|2s-1}; Y_{0|2s-1}] order by slicing channels out of the lag blocks
    parts = (slice(0, nu), slice(nu, p))
    return np.block([[Gb[:, :, a, c].transpose(0, 2, 1, 3).reshape(K * (a.stop - a.start), -1)
                      for c in parts] for a in parts]) if nu else Gb.transpose(0, 2, 1, 3).reshape(K * p, K * p)


def _check_excitation(L, s, nu, U):
    Lu = L[: 2 * s * nu, : 2 * s * nu]
    # LAPACK's triangular condition estimate is O(k^2); the SVD runs only to confirm.
    rcond = sla.lapack.dtrcon(Lu, norm="1", uplo="L")[0] if Lu.shape[0] else 1.0
    if rcond > 1e3 * _PE_RCOND:
        return
    sv = np.linalg.svd(Lu, compute_uv=False)
    if sv[-1] <= _PE_RCOND * sv[0]:
        _check_inputs(U)
        raise DataError(
            f"the inputs are not persistently exciting of order 2*block_rows = {2 * s} "
            f"(reciprocal condition {sv[-1] / sv[0]:.2g} of their Hankel matrix): they are "
            "too smooth, periodic with too few frequencies, or collinear; use richer inputs "
            "or fewer block_rows"
        )


class _Blocks:
    """Row/column ranges of ``L`` (VODM order ``[U_p; U_f; Y_p; Y_f]``)."""

    def __init__(self, s, nu, ny):
        mi, li = s * nu, s * ny
        self.up = slice(0, mi)
        self.uf = slice(mi, 2 * mi)
        self.yp = slice(2 * mi, 2 * mi + li)
        self.yf = slice(2 * mi + li, 2 * mi + 2 * li)
        self.cu = 2 * mi            # columns spanned by all inputs
        self.cz = 2 * mi + li       # columns spanned by [U; Y_p]
        self.cz1 = 2 * mi + li + ny  # columns spanned by [U; Y_{0|s}]


def _uf_basis(L, b):
    """Orthonormal basis (rows) of the row space of ``U_f``, which lies in the input columns."""
    if b.cu == 0:
        return None
    return np.linalg.svd(L[b.uf, : b.cu], full_matrices=False)[2]


def _perp_uf(M, Vt, b):
    """Rows of ``M`` (in the Q basis of ``L``) projected orthogonally to the future inputs."""
    if Vt is None:
        return M
    out = M.copy()
    out[:, : b.cu] -= (M[:, : b.cu] @ Vt.T) @ Vt
    return out


def _weighted_svd(L, s, nu, ny, weighting):
    """Singular values and left vectors of the weighted oblique projection."""
    b = _Blocks(s, nu, ny)
    Rf = L[b.yf, : b.cz]
    Rp = np.vstack([L[b.up, : b.cz], L[b.yp, : b.cz]])
    Vt = _uf_basis(L, b)
    Rfp = _perp_uf(Rf, Vt, b)
    Rpp = _perp_uf(Rp, Vt, b)
    # Oblique projection Y_f /_{U_f} W_p = (Y_f Pi_perp)(W_p Pi_perp)^+ W_p.
    coef = _solve_rows(Rpp, Rfp)
    W1 = None
    if weighting == "N4SID":
        WOW = coef @ Rp
    else:
        WOW = coef @ Rpp  # = (Y_f /_{U_f} W_p) Pi_perp, the PO-MOESP matrix
        if weighting == "CVA":
            Rff = _perp_uf(L[b.yf, :], Vt, b)
            G = Rff @ Rff.T
            # A ridge of round-off size keeps the weight finite on noise-free data,
            # where the future output covariance has rank n only.
            G[np.diag_indices_from(G)] += 1e-12 * np.trace(G) / G.shape[0] + np.finfo(float).tiny
            W1 = np.linalg.cholesky(G)
            WOW = sla.solve_triangular(W1, WOW, lower=True)
    if WOW.shape[0] <= _FULL_SVD_ROWS:
        Uw, sv, _ = np.linalg.svd(WOW, full_matrices=False)
    else:
        # Many outputs (PCA scores): a full SVD would spend most of its time on the
        # singular vectors nobody uses. The values alone are cheap; the n leading left
        # vectors come later from the Gram of the projection (see _leading_vectors).
        Uw, sv = None, np.linalg.svd(WOW, compute_uv=False)
    return sv, Uw, W1, Vt, WOW


def _leading_vectors(WOW, n):
    """The ``n`` leading left singular vectors of a wide matrix, from its Gram's eigenvectors.

    Their error is about ``eps * (sigma_1 / sigma_n)^2`` instead of
    ``eps * sigma_1 / sigma_n``, immaterial on noisy data with a clear order; only
    used above ``_FULL_SVD_ROWS`` rows, never on the small exact-recovery problems.
    """
    k = WOW.shape[0]
    w, V = sla.eigh(WOW @ WOW.T, subset_by_index=[k - n, k - 1], check_finite=False)
    return V[:, ::-1]


def _solve_rows(Rpp, Rfp):
    """``X`` minimising ``||X Rpp - Rfp||`` (rows in the Q basis)."""
    k = Rpp.shape[0]
    if k > _FULL_SVD_ROWS:
        # Normal equations by Cholesky: several times faster than a rank-revealing
        # least squares at this size, and accurate while Rpp is well conditioned
        # (noisy, persistently exciting data); otherwise fall back.
        G = Rpp @ Rpp.T
        try:
            c = sla.cho_factor(G, lower=True, check_finite=False)
            if np.min(np.abs(np.diag(c[0]))) ** 2 > 1e-10 * np.max(np.diag(G)):
                return sla.cho_solve(c, Rpp @ Rfp.T, check_finite=False).T
        except np.linalg.LinAlgError:
            pass
    return _lstsq(Rpp.T, Rfp.T).T


def _select_order(sv, n_max):
    floor = _RANK_RTOL * sv[0]
    logs = np.log(np.maximum(sv[: n_max + 1], floor))
    gaps = logs[:-1] - logs[1:]
    return int(np.argmax(gaps)) + 1


def _observability(A, C, s):
    n = A.shape[0]
    ny = C.shape[0]
    gam = np.empty((s * ny, n))
    gam[:ny] = C
    for k in range(1, s):
        gam[k * ny:(k + 1) * ny] = gam[(k - 1) * ny: k * ny] @ A
    return gam


def _estimate_bd(L, s, nu, ny, A, gam, Vt, feedthrough):
    """``B``, ``D`` of the robust algorithm and the residuals of the state regression.

    With ``A`` and ``Gamma`` (hence ``C``) fixed, the regression
    ``[Gamma_{s-1}^+ Z_{s+1}; Y_{s|s}] = [A; C] Gamma_s^+ Z_s + Kappa U_f + [w; v]`` has
    ``Kappa`` linear in ``[D; B]`` (VODM section 4.3.3); its residuals orthogonal to
    ``U_f`` estimate the noise ``[w; v]``. ``Gamma`` is the one from the SVD, not
    rebuilt from ``A`` and ``C`` (SLICOT's choice, so the two agree to round-off).
    """
    b = _Blocks(s, nu, ny)
    n = A.shape[0]
    li = s * ny
    C = gam[:ny]
    gamm = gam[:-ny]
    gam_inv = np.linalg.pinv(gam)
    gamm_inv = np.linalg.pinv(gamm)  # both small (s ny x n); pinv copes with a rank-deficient order
    Yf = L[b.yf, : b.cz1]
    states = gam_inv @ Yf[:, : b.cz]  # state sequence X_s in the Q basis
    lhs = np.vstack([gamm_inv @ Yf[ny:], Yf[:ny]])
    P = lhs.copy()
    P[:, : b.cz] -= np.vstack([A, C]) @ states
    res = _perp_uf(P, Vt, b)
    if nu == 0:
        return np.zeros((n, 0)), np.zeros((ny, 0)), res
    Qu = L[b.uf, : b.cu]  # future inputs, (mi, 2 mi)
    Pu = P[:, : b.cu]
    L1 = A @ gam_inv
    L2 = C @ gam_inv
    M = np.hstack([np.zeros((n, ny)), gamm_inv])
    X = np.zeros((li, ny + n))
    X[:ny, :ny] = np.eye(ny)
    X[ny:, ny:] = gamm
    # sum_k kron(Q_k', N_k) without forming the Kronecker products one by one
    Nk = np.zeros((s, n + ny, li))
    for k in range(s):
        w = li - k * ny
        Nk[k, :n, :w] = M[:, k * ny:] - L1[:, k * ny:]
        Nk[k, n:, :w] = -L2[:, k * ny:]
    Nk[0, n:, :ny] += np.eye(ny)
    NX = Nk @ X  # (s, n + ny, ny + n)
    Qk = Qu.reshape(s, nu, b.cu)  # Q_k = rows k*nu:(k+1)*nu
    # vec(Pu) = sum_k (Q_k' kron N_k) vec([D; B]): element [(c, r), (a, q)] = sum_k Q_k[a, c] NX_k[r, q]
    T = np.einsum("kac,krq->craq", Qk, NX).reshape(b.cu * (n + ny), nu * (ny + n))
    if not feedthrough:
        keep = (np.arange(nu * (ny + n)) % (ny + n)) >= ny
        sol = np.zeros(nu * (ny + n))
        sol[keep] = np.linalg.lstsq(T[:, keep], Pu.ravel(order="F"), rcond=None)[0]
    else:
        sol = np.linalg.lstsq(T, Pu.ravel(order="F"), rcond=None)[0]
    DB = sol.reshape((ny + n, nu), order="F")
    return DB[ny:].copy(), DB[:ny].copy(), res


def _output_power(L, s, nu, ny):
    b = _Blocks(s, nu, ny)
    Yi = L[b.yf][:ny]
    return float(np.sum(Yi * Yi)) / ny


def _kalman(A, C, Q, S, R, power):
    """Steady Kalman predictor and filter gains from the estimated covariances."""
    n, ny = A.shape[0], C.shape[0]
    # On (nearly) noise-free data R is round-off and the Riccati equation singular;
    # a floor relative to the output power keeps it solvable and barely moves K.
    R = R + np.eye(ny) * max(1e-12 * power, np.finfo(float).tiny)
    P = _dare_doubling(A, C, Q, S, R)
    if P is None:
        try:
            P = sla.solve_discrete_are(A.T, C.T, Q, R, s=S)
            if not np.all(np.isfinite(P)):
                raise np.linalg.LinAlgError("non-finite Riccati solution")
        except (np.linalg.LinAlgError, ValueError) as exc:
            warn_external(
                f"the Riccati equation for the Kalman gain has no stabilising solution ({exc}); "
                "using K = 0 (an output-error predictor)",
                RuntimeWarning,
            )
            return np.zeros((n, n)), np.zeros((n, ny)), np.zeros((n, ny)), R
    P = 0.5 * (P + P.T)
    Sigma = C @ P @ C.T + R
    K = np.linalg.solve(Sigma, (A @ P @ C.T + S).T).T
    Kf = np.linalg.solve(Sigma, (P @ C.T).T).T
    return P, K, Kf, Sigma


def _dare_doubling(A, C, Q, S, R, tol=1e-13, max_iter=60):
    """Filter Riccati solution by the structure-preserving doubling algorithm, or None.

    Solves ``P = A P A' - (A P C' + S)(C P C' + R)^{-1}(...)' + Q`` after removing the
    cross term (``A - S R^{-1} C``, ``Q - S R^{-1} S'``), in the form
    ``P = H + F' P (I + G P)^{-1} F``. It converges quadratically when the filter is
    stable, in a handful of small products, where the QZ-based solver spends most of
    its time in Python overhead; None (non-convergence) sends the caller to SciPy.
    """
    n = A.shape[0]
    try:
        RiC = np.linalg.solve(R, C)
        RiSt = np.linalg.solve(R, S.T)
    except np.linalg.LinAlgError:
        return None
    F = (A - S @ RiC).T
    G = C.T @ RiC
    H = Q - S @ RiSt
    H = 0.5 * (H + H.T)
    I = np.eye(n)
    with np.errstate(all="ignore"):
        for _ in range(max_iter):
            try:
                WiAG = np.linalg.solve(I + G @ H, np.hstack([F, G]))
            except np.linalg.LinAlgError:
                return None
            WiA, WiG = WiAG[:, :n], WiAG[:, n:]
            H_new = H + F.T @ H @ WiA
            G = G + F @ WiG @ F.T
            F = F @ WiA
            if not np.all(np.isfinite(H_new)):
                return None
            if np.linalg.norm(H_new - H) <= tol * max(np.linalg.norm(H_new), np.finfo(float).tiny):
                return H_new
            H = H_new
    return None


def _lstsq(A, B):
    # gelsy (complete orthogonal factorisation) is rank-revealing like gelsd and faster.
    return sla.lstsq(A, B, check_finite=False, lapack_driver="gelsy")[0]


def _spectral_radius(A):
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def _lti_recursion(F, V, x0):
    """States ``x_0 = x0``, ``x_{t+1} = F x_t + v_t``; returns ``(N + 1, n)``.

    In the complex Schur basis ``F = Z T Z^H`` the recursion is triangular: the last
    coordinate is a scalar first-order filter of its input, and each earlier one a
    scalar filter of its input plus the later coordinates. Each is one ``lfilter``
    call over all samples, with the unitary (backward-stable) change of basis.
    """
    N, n = V.shape
    T, Z = sla.schur(F, output="complex")
    W = V @ Z.conj()
    z0 = Z.conj().T @ x0
    Zs = np.empty((N + 1, n), dtype=complex)
    Zs[0] = z0
    if N == 0:
        return Zs.real
    for i in range(n - 1, -1, -1):
        d = W[:, i]
        if i < n - 1:
            d = d + Zs[:-1, i + 1:] @ T[i, i + 1:]
        lam = T[i, i]
        Zs[1:, i] = lfilter([1.0], [1.0, -lam], d, zi=[lam * z0[i]])[0]
    return (Zs @ Z.T).real
