"""SLICOT reference N4SID through ``ctrlsys`` (the C port of SLICOT's IB01AD/IB01BD).

Used by ``tests/test_n4sid.py`` (reference estimates) and ``benchmarks/bench_n4sid.py``
(timings). ``ib01ad`` computes the triangular factor of the block Hankel matrix and the
singular values; ``ib01bd`` with ``METH='C'`` (combined: MOESP for ``A, C``, N4SID for
``B, D``) returns the system matrices, the covariances and the Kalman gain.
"""

import numpy as np


def slicot_n4sid(u, y, nobr, n, meth="M", alg="C", kalman=True):
    """Identify ``(A, B, C, D, K)`` with SLICOT.

    Parameters
    ----------
    u, y : ndarray, shape (N, nu) and (N, ny)
        Time-first data (``u`` may have ``nu = 0`` columns only if SLICOT accepts it;
        callers pass inputs).
    nobr : int
        Block rows; SLICOT requires ``n < nobr``.
    n : int
        Order.
    meth : {"M", "N"}
        IB01AD's method (MOESP or N4SID projection).
    alg : {"C", "F", "Q"}
        IB01AD's factorisation: Cholesky of the structured correlation matrix (falls
        back to QR when it is not positive definite), fast QR, or QR.
    kalman : bool
        Also compute the covariances and the Kalman gain (``JOBCK='K'``).

    Returns
    -------
    dict with A, B, C, D, Q, Ry, S, K, sv (IB01AD singular values) and n_est (its order).
    """
    import ctrlsys

    u = np.asfortranarray(np.array(u, dtype=float, copy=True))
    y = np.asfortranarray(np.array(y, dtype=float, copy=True))
    N, nu = u.shape
    ny = y.shape[1]
    # ctrlsys mutates its array arguments: every call gets fresh copies.
    n_est, r, sv, iwarn, info = ctrlsys.ib01ad(
        meth, alg, "N", "O", "N", "N", nobr, nu, ny, u.copy(order="F"), y.copy(order="F"), 0.0, -1.0
    )
    if info != 0:
        raise RuntimeError(f"SLICOT IB01AD failed with INFO={info}")
    A, C, B, D, Q, Ry, S, K, iwarn2, info2 = ctrlsys.ib01bd(
        "C", "A", "K" if kalman else "N", nobr, n, nu, ny, N, np.array(r, order="F", copy=True), 0.0
    )
    if info2 != 0:
        raise RuntimeError(f"SLICOT IB01BD failed with INFO={info2}")
    return dict(A=A, B=B, C=C, D=D, Q=Q, Ry=Ry, S=S, K=K, sv=np.asarray(sv), n_est=int(n_est))


def h2_distance(sys1, sys2, n_freq=4096):
    """``||G1 - G2||_H2`` of two discrete-time systems, by the periodic trapezoid rule.

    ``||G||_2^2 = (1/2 pi) int_{-pi}^{pi} ||G(e^{jw})||_F^2 dw``; the integrand is smooth
    and periodic, so the uniform-grid mean converges geometrically. Unlike a Lyapunov
    solve on the difference system it cannot lose the difference to cancellation.
    """
    w = 2 * np.pi * np.arange(n_freq) / n_freq
    z = np.exp(1j * w)

    def resp(sys):
        A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (sys.A, sys.B, sys.C, sys.D))
        n = A.shape[0]
        # (zI - A)^{-1} B at every grid point in one batched solve
        M = z[:, None, None] * np.eye(n)[None] - A[None]
        X = np.linalg.solve(M, np.broadcast_to(B, (n_freq,) + B.shape))
        return C[None] @ X + D[None]

    diff = resp(sys1) - resp(sys2)
    return float(np.sqrt(np.mean(np.sum(np.abs(diff) ** 2, axis=(1, 2)))))
