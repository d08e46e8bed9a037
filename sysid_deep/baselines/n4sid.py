"""N4SID subspace identification (Van Overschee & De Moor) with an innovation-form predictor.

The estimator follows the *robust combined* algorithm of Van Overschee & De Moor,
"Subspace Identification for Linear Systems" (1996), section 4.3 (the same split as
SLICOT's ``IB01AD``/``IB01BD`` with ``METH='C'``):

1. one QR factorisation of the (transposed) block Hankel matrix of the data;
2. a weighted SVD of the oblique projection of the future outputs on the past data
   along the future inputs (weighting "N4SID", "MOESP" or "CVA"); its left singular
   vectors span the extended observability matrix ``Gamma``;
3. ``C`` is the first block row of ``Gamma`` and ``A`` solves its shift invariance
   (the MOESP step, which needs no state sequence);
4. ``B`` and ``D`` solve the linear least-squares problem of the robust algorithm,
   which stays consistent for finite block rows (no bias from the non-steady Kalman
   states of the simple N4SID variant);
5. the residuals of the state regression give the noise covariances ``Q, S, R`` and
   the Riccati equation gives the steady Kalman gain.

Everything after the QR works on matrices whose size depends on the block rows and
the numbers of signals, never on the number of samples, so the QR (LAPACK ``geqrf``)
is the only cost that grows with ``N``.
"""

import math

import control
import numpy as np
from sklearn.utils.validation import check_is_fitted

from ..base import DynamicModel
from ..checks import check_choice, check_flags, check_horizon, check_int
from ..exceptions import DataError, warn_external
from .subspace import (
    _RANK_RTOL,
    _check_excitation,
    _estimate_bd,
    _hankel_lq,
    _kalman,
    _leading_vectors,
    _lstsq,
    _lti_recursion,
    _observability,
    _output_power,
    _select_order,
    _spectral_radius,
    _weighted_svd,
)

__all__ = ["N4SID", "WEIGHTINGS"]

#: Accepted values of ``weighting`` (case-insensitive).
WEIGHTINGS = ("N4SID", "MOESP", "CVA")

# Total default block rows summed over the outputs (about 20 for one output, 10 for
# two, the minimum of 2 for many): enough rows that (s - 1) * ny exceeds usual orders.
_DEFAULT_ROW_BUDGET = 20


class N4SID(DynamicModel):
    """Linear state-space model identified by subspace identification (N4SID family).

    The model is the innovation form

    .. math::

        x_{t+1} = A x_t + B u_t + K e_t, \\qquad y_t = C x_t + D u_t + e_t,

    on the outputs (raw signals, or PCA scores of image outputs). It is the "linear
    subspace identification" baseline of Wahlström, Schön and Deisenroth.

    Parameters
    ----------
    order : int or None, default None
        State dimension ``n``. None chooses it from the singular values (see Notes).
    block_rows : int or None, default None
        Number ``s`` of block rows of the past and of the future Hankel matrices
        (SLICOT's ``NOBR``, VODM's ``i``); at least 2. None picks
        ``max(2, ceil(20 / ny))``, raised to ``ceil(order / ny) + 1`` when ``order`` is
        given, and lowered until the Hankel matrix has at least twice as many
        columns (``N - 2 s + 1``) as the ``2 s nu + (s + 1) ny`` regressors of the
        projections (an error when even the smallest admissible ``s`` does not). An
        explicit value only needs more columns than regressors, with a warning
        below twice.
    weighting : {"N4SID", "MOESP", "CVA"}, default "N4SID"
        Weighting of the oblique projection before the SVD: none (N4SID), the
        orthogonal complement of the future inputs on the right (PO-MOESP), or in
        addition the inverse square root of the future output covariance on the left
        (canonical variate analysis).
    pca_components : int or None, default 10
        Outputs with more channels than this (image frames) are reduced to this many
        PCA scores, fitted on the training data; None never reduces. The default is
        below the paper's 50 because a linear model cannot use the tail components of
        a pendulum image (they encode the nonlinear image of the angle) while every
        extra output widens the Hankel matrix: see Notes.
    stable : bool, default True
        When the estimated ``A`` has a spectral radius ``>= 1``, re-estimate it with
        the stabilising least squares of Chui & Maciejowski (the shifted observability
        matrix padded with a zero block row), which guarantees ``|eig(A)| <= 1``, and
        warn. With False an unstable ``A`` is kept, with a warning.
    feedthrough : bool, default False
        Estimate the direct term ``D``. The default ``D = 0`` (MATLAB's ``n4sid``
        default too) suits sampled physical systems: a camera frame at ``t`` is taken
        before the input held from ``t`` acts, so the prediction of ``y_t`` uses the
        inputs up to ``t - 1`` only, as every other model of the package does.
    factorization : {"auto", "qr"}, default "auto"
        How the triangular factor of the block Hankel matrix is computed. "qr": the
        QR factorisation of the transposed Hankel matrix (LAPACK ``geqrf``), always
        accurate. "auto": Cholesky of the Gram matrix built from its block-Hankel
        structure (SLICOT's fast ``ALG='C'``; faster than the QR, docs/performance.md),
        falling back to the QR when the Gram is too ill-conditioned for Cholesky to be
        accurate (noise-free or nearly dependent data).
    output_disturbance : {"persistent", None}, default "persistent"
        ``"persistent"`` (the default, as for the deep models, so that the two compare
        like for like; None: the innovation-form predictor alone): the ``p``-step prediction adds ``c_p`` times the residual of
        the frame measured at ``t - p`` (the frame minus the filtered output
        ``yhat(t - p | t - p)``, mapped back to pixels), ``c_p`` fitted by least
        squares on the training record (``disturbance_coef_``). With PCA scores the
        innovation form sees only the scores, and the pixels the PCA drops are
        mostly the same in consecutive frames; this correction gives them to the
        predictor as it does for the deep models (the mechanism is in the Notes of
        :class:`~sysid_deep.base.DynamicModel`).
    shrinkage : {None, "mean"}, default None
        ``"mean"``: each ``p``-step prediction moved part of the way to the mean
        training frame by a least-squares weight in [0, 1] fitted on the training
        record (``shrinkage_coef_``; the mechanism, the same for every model, is in
        the Notes of :class:`~sysid_deep.base.DynamicModel`).

    Attributes
    ----------
    order_ : int
        Chosen state dimension.
    block_rows_ : int
        Block rows used.
    singular_values_ : ndarray
        Singular values of the weighted oblique projection (normalised by the
        number of Hankel columns); the order is read from them.
    A_, B_, C_, D_ : ndarray
        System matrices; ``B_`` is ``(n, 0)`` and ``D_`` ``(ny, 0)`` without inputs.
    K_ : ndarray, shape (n, ny)
        Kalman gain of the innovation-form (one-step) predictor.
    Kf_ : ndarray, shape (n, ny)
        Filter gain: ``x(t|t) = x(t|t-1) + Kf (y_t - C x(t|t-1) - D u_t)``.
    Q_, S_, R_ : ndarray
        Process, cross and measurement noise covariances estimated from the
        residuals of the state regression.
    P_ : ndarray, shape (n, n)
        Steady one-step state prediction error covariance (Riccati solution).
    innovation_cov_ : ndarray, shape (ny, ny)
        ``C P C' + R``, the covariance of the innovations ``e_t``.
    ss : control.StateSpace
        ``StateSpace(A, B, C, D, dt=Ts)``, built from the fitted matrices on access
        (a property, hence no trailing underscore; it is never stored). Without inputs (a time series), where
        python-control cannot hold a system with no inputs, it is the innovations
        model ``StateSpace(A, K, C, I, dt=Ts)`` driven by ``e_t``.
    factorization_ : {"cholesky", "qr"}
        The factorisation that was used.
    stabilised_ : bool
        True when ``A`` was re-estimated to make it stable.
    init_samples_ : int
        Samples from which the initial state of a record is estimated (``block_rows_``).
    n_initial_ : int
        0: no history is required (without any, the state starts at zero).
    disturbance_coef_ : ndarray of shape (10,) or None
        ``c_1 .. c_10`` of ``output_disturbance="persistent"``; None without it.
    shrinkage_coef_, shrinkage_target_ : ndarray or None
        ``a_1 .. a_10`` and the mean training frame of ``shrinkage="mean"``; None
        without it.

    Notes
    -----
    **Order rule** (``order=None``): the order is the position of the largest gap
    ``log(sigma_k) - log(sigma_{k+1})`` among the singular values, over
    ``1 <= k <= (s - 1) ny`` (the most the shift invariance can determine), with
    singular values below ``1e3 eps sigma_1`` clipped to that floor so that round-off
    values create no gap. On noise-free data of a minimal system of order ``n`` the
    values beyond ``n`` are round-off and the gap at ``n`` is many decades wide, so
    the rule returns the true order. It is SLICOT's ``TOL < 0`` rule.

    **Prediction**: ``predict(data, p)`` runs the predictor
    ``x(t+1|t) = A x(t|t-1) + B u_t + K (y_t - C x(t|t-1) - D u_t)`` over the record.
    Its initial state is the least-squares fit of the predictor's output errors over
    the first ``init_samples_`` samples (better than ``x = 0``, whose transient
    lasts as long as the slowest mode of ``A - K C``), so predictions are defined from
    ``t = init_samples_ - 1 + p`` on: ``first_defined(p)``. For ``p >= 1``,
    ``x(t|t-p)`` is ``x(t-p+1|t-p)`` propagated ``p - 1`` steps with the known inputs
    and ``yhat(t|t-p) = C x(t|t-p) + D u_t``; ``p = 0`` gives the filtered
    ``C x(t|t) + D u_t``. The recursion over time runs in a complex Schur basis of the
    predictor matrix, one scalar IIR filter (``scipy.signal.lfilter``) per state, so no
    Python loop runs over samples.

    **PCA components for images**: the tail components of a pendulum image encode
    the nonlinear image of the angle, which a linear model cannot predict, while
    each extra output widens the Hankel matrix (with 50 outputs and 400 frames only
    ``block_rows=2`` fits) and makes the order choice less stable. The default 10 was
    chosen from a sweep of 5 to 50 components on the pendulum: docs/reproduction.md,
    "Measured choices behind the defaults".

    References
    ----------
    P. Van Overschee and B. De Moor, *Subspace Identification for Linear Systems*,
    Kluwer, 1996. T. Chui and J. Maciejowski, "Realization of stable models with
    subspace methods", Automatica 32(11), 1996.

    Examples
    --------
    >>> import numpy as np, control
    >>> from sysid_deep import IdData
    >>> from sysid_deep.baselines.n4sid import N4SID
    >>> rng = np.random.default_rng(0)
    >>> G = control.ss([[0.9, 0.2], [0.0, 0.5]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]], dt=1)
    >>> u = rng.standard_normal(500)
    >>> y = control.forced_response(G, U=u).outputs
    >>> model = N4SID().fit(IdData(y, u))
    >>> model.order_
    2
    >>> np.allclose(np.sort(np.linalg.eigvals(model.A_).real), [0.5, 0.9])
    True
    """

    # files saved before output_disturbance existed were fitted without it
    _defaults_before = {"output_disturbance": None}

    method_name = "n4sid"

    def __init__(self, order=None, block_rows=None, weighting="N4SID", pca_components=10,
                 stable=True, feedthrough=False, factorization="auto", output_disturbance="persistent",
                 shrinkage=None):
        self.order = order
        self.block_rows = block_rows
        self.weighting = weighting
        self.pca_components = pca_components
        self.stable = stable
        self.feedthrough = feedthrough
        self.factorization = factorization
        self.output_disturbance = output_disturbance
        self.shrinkage = shrinkage

    # -- settings ---------------------------------------------------------------------
    def _check_settings(self):
        check_int(self.order, "order", 1, allow_none=True)
        check_int(self.block_rows, "block_rows", 2, allow_none=True)
        self._check_pca_components(allow_auto=False)
        if not isinstance(self.weighting, str) or self.weighting.upper() not in WEIGHTINGS:
            raise ValueError(f"weighting must be one of {', '.join(WEIGHTINGS)}, got {self.weighting!r}")
        check_choice(self.factorization, "factorization", ("auto", "qr"))
        check_flags(self, "stable", "feedthrough")
        self._check_output_disturbance()

    def _min_record_length(self):
        """The fewest samples a record may have: ``2 * block_rows``, one Hankel column.

        With ``block_rows=None`` the automatic choice depends on the data; the
        smallest it can be is ``s_min = max(2, ceil(order / ny) + 1)`` (2 without
        an ``order``) with ``ny`` at most ``pca_components`` (unbounded when None),
        so ``2 * s_min`` is the shortest record any data could pass. Data may ask
        for more (the Hankel columns of all records together must outnumber the
        regressors twice over: one record alone needs far more than this).

        Returns
        -------
        need : int
            A record of fewer samples is refused by :meth:`fit`.
        why : str
            The settings that ask for it, for messages.
        """
        if self.block_rows is not None:
            return 2 * int(self.block_rows), f"block_rows={self.block_rows}"
        if self.order is None or self.pca_components is None:
            s_min = 2
        else:
            s_min = max(2, math.ceil(int(self.order) / int(self.pca_components)) + 1)
        setting = "" if s_min == 2 else f" for order={self.order} with pca_components={self.pca_components}"
        return 2 * s_min, f"the automatic block_rows >= {s_min}{setting}"

    def fit(self, data, validation_data=None):
        """Identify the model from training data.

        Parameters
        ----------
        data : IdData
            Training data; ``data.u`` None gives a stochastic (time-series) model.
        validation_data : IdData, optional
            Checked for compatibility and otherwise unused (subspace identification
            has no iterations to stop).

        Returns
        -------
        self
            The fitted model.

        Raises
        ------
        TypeError, ValueError
            A setting has the wrong type or is out of range (the message names it).
        DataError
            The data cannot be identified (constant outputs, too few samples for the
            block rows, ``validation_data`` not matching ``data``).
        """
        return super().fit(data, validation_data)

    def _expected_shapes(self):
        n, nu, p = self.order_, self.n_inputs_, self._feature_dim()
        want = {"A_": (n, n), "B_": (n, nu), "C_": (p, n), "D_": (p, nu), "Q_": (n, n), "S_": (n, p),
                "R_": (p, p), "P_": (n, n), "K_": (n, p), "Kf_": (n, p), "innovation_cov_": (p, p)}
        return super()._expected_shapes() + [(k, getattr(self, k), v) for k, v in want.items()]

    @property
    def ss(self):
        """The identified model as a ``control.StateSpace``, built from the stored matrices.

        Built on access rather than stored: python-control 0.10's StateSpace holds a
        lambda, and storing one would make the fitted model unpicklable (joblib's
        process workers could not return it).
        """
        check_is_fitted(self, "A_")
        inputs, outputs = self._signal_labels()
        if self.n_inputs_:
            return control.StateSpace(self.A_, self.B_, self.C_, self.D_, dt=self.Ts_,
                                      inputs=inputs, outputs=outputs)
        return control.StateSpace(self.A_, self.K_, self.C_, np.eye(self.C_.shape[0]), dt=self.Ts_,
                                  inputs=[f"e_{y}" for y in outputs], outputs=outputs)

    def first_defined(self, horizon):
        """First time index at which the ``horizon``-step prediction is defined.

        Parameters
        ----------
        horizon : int
            The prediction horizon ``p`` (``0`` for the filtered outputs).

        Returns
        -------
        int
            ``init_samples_ - 1 + p``: the initial state is estimated from the first
            ``init_samples_`` samples.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        TypeError, DataError
            ``horizon`` is not an int, or is negative.
        """
        check_is_fitted(self)
        return self.init_samples_ - 1 + check_horizon(horizon)

    def _min_scored_length(self, horizon, n_channels=None, least=False):
        """``block_rows + horizon``: the initial state is estimated from ``block_rows_`` samples.

        With ``block_rows=None`` the largest the automatic choice can be for outputs
        of ``n_channels`` channels (reduced to ``pca_components``); unknown channels
        count as one, the most block rows the choice can make. Data may make it
        less (short training records lower the choice), never more; with ``least``
        the least it can be, ``s_min = max(2, ceil(order / ny) + 1)``.
        """
        if self.block_rows is not None:
            s, why = int(self.block_rows), f"block_rows={self.block_rows}"
        else:
            ny = 1 if n_channels is None else int(n_channels)
            if self.pca_components is not None:
                ny = min(ny, int(self.pca_components)) if n_channels is not None else 1
            s_min = 2 if self.order is None else max(2, math.ceil(int(self.order) / ny) + 1)
            if least:
                s, bound = s_min, ">="
            else:
                s, bound = max(s_min, math.ceil(_DEFAULT_ROW_BUDGET / ny)), "<="
            why = f"the automatic block_rows {bound} {s} with {ny} output{'s' if ny > 1 else ''}"
        return s + horizon, why

    # -- identification ----------------------------------------------------------------
    _supports_records = True

    def _fit_features(self, X, U, X_val, U_val, residual, residual_val, lengths=None, lengths_val=None):
        Y = np.asarray(X, dtype=float)
        N, ny = Y.shape
        nu = 0 if U is None else U.shape[1]
        if not np.any(Y):
            raise DataError("the outputs are identically zero: there is nothing to identify")
        s = self._choose_block_rows(N, nu, ny, lengths)
        for k, T in enumerate(lengths or ()):
            if T < 2 * s:
                raise DataError(
                    f"data[{k}] has N={T} samples, fewer than 2*block_rows = {2 * s}: the record holds no "
                    "column of the block Hankel matrix; drop it or set block_rows lower"
                )
        n_max = (s - 1) * ny
        if self.order is not None and self.order > n_max:
            raise ValueError(
                f"order={self.order} is too large for block_rows={s} with ny={ny}: the shift "
                f"invariance determines at most (block_rows - 1) * ny = {n_max} states; "
                f"increase block_rows (to at least {math.ceil(self.order / ny) + 1})"
            )
        big = max(float(np.max(np.abs(Y))), float(np.max(np.abs(U))) if nu else 0.0)
        with np.errstate(over="ignore"):
            overflow = not np.isfinite(big * big * N * (nu + ny) * 2 * s)
        if overflow:
            # the covariances (sums of squares) would overflow and leave Q, S, R infinite
            raise DataError(
                f"the data are too large in magnitude for their covariances (largest |y| or |u| "
                f"is {big:.3g}): rescale y and u to moderate magnitudes before identification"
            )
        L, self.factorization_ = _hankel_lq(U, Y, s, self.factorization, lengths)
        if nu:
            _check_excitation(L, s, nu, U)
        weighting = self.weighting.upper()
        sv, Uw, W1, Vt, WOW = _weighted_svd(L, s, nu, ny, weighting)
        if not (np.all(np.isfinite(sv)) and sv[0] > 0):
            raise DataError(
                "the weighted projection of the future outputs is zero or not finite: the data "
                "carry no dynamics that a linear model can identify (outputs too small, "
                f"largest |y| = {np.max(np.abs(Y)):.3g}, or unrelated to the past); rescale y"
            )
        rank = int(np.count_nonzero(sv > _RANK_RTOL * sv[0]))
        n = _select_order(sv, n_max) if self.order is None else int(self.order)
        if n > rank:
            warn_external(
                f"order={n} exceeds the numerical rank {rank} of the weighted projection: "
                "the extra states are fitted to round-off and are meaningless",
                RuntimeWarning,
            )
        # Gamma in the orthonormal basis of the singular vectors (no sqrt(sigma)
        # scaling, as SLICOT): the B, D least squares weights the state rows of its
        # residual, so the basis matters there, and this one keeps it well conditioned.
        gam = Uw[:, :n].copy() if Uw is not None else _leading_vectors(WOW, n)
        if W1 is not None:
            gam = W1 @ gam
        C = gam[:ny].copy()
        A = self._shift_invariance(gam, ny, n)
        B, D, res = _estimate_bd(L, s, nu, ny, A, gam, Vt, self.feedthrough)
        cov = res @ res.T
        cov = 0.5 * (cov + cov.T)
        Q, S, R = cov[:n, :n], cov[:n, n:], cov[n:, n:]
        P, K, Kf, Sigma = _kalman(A, C, Q, S, R, _output_power(L, s, nu, ny))

        self.block_rows_ = s
        self.singular_values_ = sv
        self.order_ = n
        self.A_, self.B_, self.C_, self.D_ = A, B, C, D
        self.Q_, self.S_, self.R_ = Q, S, R
        self.P_, self.K_, self.Kf_, self.innovation_cov_ = P, K, Kf, Sigma
        self.init_samples_ = s
        self.n_initial_ = 0

    def _shift_invariance(self, gam, ny, n):
        """``A`` from the shift invariance of ``Gamma``, constrained stable when ``stable``."""
        A = _lstsq(gam[:-ny], gam[ny:])
        rho = _spectral_radius(A)
        self.stabilised_ = False
        if rho >= 1.0:
            if self.stable:
                # Chui & Maciejowski: the zero block row makes the least squares return
                # an A with spectral radius <= 1 whatever the data.
                A = _lstsq(gam, np.vstack([gam[ny:], np.zeros((ny, n))]))
                self.stabilised_ = True
                warn_external(
                    f"the estimated A was unstable (spectral radius {rho:.4g}); it was "
                    f"re-estimated with the stability constraint (now {_spectral_radius(A):.4g}). "
                    "Pass stable=False to keep the unconstrained estimate",
                    RuntimeWarning,
                )
            else:
                warn_external(
                    f"the estimated A is unstable (spectral radius {rho:.4g}): simulations "
                    "diverge; pass stable=True to constrain it",
                    RuntimeWarning,
                )
        return A

    def _choose_block_rows(self, N, nu, ny, lengths=None):
        """The block rows: as given, or the most the Hankel columns support (of several
        experiments, their columns in all)."""
        def need(s):  # Hankel columns the projections need (rows of the Z_{i+1} projection)
            return 2 * s * nu + (s + 1) * ny

        def cols(s):
            return N - 2 * s + 1 if lengths is None else sum(max(T - 2 * s + 1, 0) for T in lengths)

        # several records: the columns are the records' (N - 2*block_rows + 1 each), N their sum
        where = "" if lengths is None else f" in {len(lengths)} records (each record's columns counted)"
        if self.block_rows is not None:
            s = int(self.block_rows)
            if cols(s) <= need(s):
                s_ok = [k for k in range(2, s) if cols(k) > need(k)]
                hint = f"use block_rows <= {s_ok[-1]}" if s_ok else "use more samples"
                raise DataError(
                    f"block_rows={s} needs more than {need(s) + 2 * s - 1} samples with "
                    f"nu={nu}, ny={ny} (a Hankel matrix of N - 2*block_rows + 1 columns "
                    f"exceeding 2*block_rows*nu + (block_rows+1)*ny), got N={N}{where}; {hint}"
                )
            if cols(s) < 2 * need(s):
                warn_external(
                    f"block_rows={s} leaves only {cols(s)} Hankel columns for {need(s)} "
                    "regressors: the projections are poorly determined and the model may "
                    "overfit; use fewer block_rows or more samples",
                    RuntimeWarning,
                )
            return s
        s_min = 2 if self.order is None else max(2, math.ceil(self.order / ny) + 1)
        s = max(s_min, math.ceil(_DEFAULT_ROW_BUDGET / ny))
        if lengths is not None:  # every record must hold a column (a shorter one is refused)
            s = max(s_min, min(s, min(lengths) // 2))
        while s > s_min and cols(s) < 2 * need(s):
            s -= 1
        if cols(s) < 2 * need(s):
            what = "" if self.order is None else f" for order={self.order}"
            raise DataError(
                f"too few samples: N={N} with nu={nu}, ny={ny} supports no block_rows >= "
                f"{s_min}{what} with two Hankel columns per regressor (block_rows={s} wants "
                f"N >= {2 * need(s) + 2 * s - 1}); use more samples, fewer outputs "
                "(pca_components), a lower order, or set block_rows explicitly"
            )
        return s

    # -- prediction and simulation -----------------------------------------------------
    def _predicted_states(self, Y, U):
        """One-step predicted states ``x(t|t-1)``, ``t = 0..N``, shape ``(N + 1, n)``."""
        A, B, C, D, K = self.A_, self.B_, self.C_, self.D_, self.K_
        N = Y.shape[0]
        F = A - K @ C
        V = Y @ K.T
        if U is not None:
            V += U @ (B - K @ D).T
        # Least-squares initial state from the first samples: the predictor's output
        # error is affine in x0, e_t(x0) = e_t(0) - C F^t x0.
        n0 = min(self.init_samples_, N)
        Xz = _lti_recursion(F, V[:n0], np.zeros(A.shape[0]))
        E0 = Y[:n0] - Xz[:n0] @ C.T
        if U is not None:
            E0 -= U[:n0] @ D.T
        obs = _observability(F, C, n0)
        x0 = np.linalg.lstsq(obs, E0.ravel(), rcond=None)[0]
        return _lti_recursion(F, V, x0)

    def _prediction_start(self, X, U):
        """The Kalman filter's one-step predicted states of the record, shared by every horizon."""
        return self._predicted_states(np.asarray(X, dtype=float), U)

    def _predict_features(self, X, U, horizon, start=None):
        Y = np.asarray(X, dtype=float)
        N = Y.shape[0]
        A, B, C, D = self.A_, self.B_, self.C_, self.D_
        Xp = self._prediction_start(Y, U) if start is None else start
        out = np.full_like(Y, np.nan)
        t0 = self.first_defined(horizon)
        if t0 >= N:
            return out
        if horizon == 0:
            E = Y - Xp[:N] @ C.T
            if U is not None:
                E -= U @ D.T
            Z = (Xp[:N] + E @ self.Kf_.T)[t0:]
            idx = np.arange(t0, N)
        else:
            # x(t|t-p) from x(t-p+1|t-p): p - 1 steps with the known inputs, vectorised over t
            idx = np.arange(t0, N)
            Z = Xp[idx - horizon + 1]
            if U is not None:
                Bt = B.T
                for k in range(1, horizon):
                    Z = Z @ A.T + U[idx - horizon + k] @ Bt
            else:
                Z = Z @ np.linalg.matrix_power(A, horizon - 1).T
        Yh = Z @ C.T
        if U is not None:
            Yh += U[idx] @ D.T
        out[idx] = Yh
        return out

    def _simulate_features(self, X0, U0, U, M):
        n = self.A_.shape[0]
        if X0 is None:
            x = np.zeros(n)
        else:
            x = self._predicted_states(np.asarray(X0, dtype=float), U0)[-1]
        V = np.zeros((M, n)) if U is None else U @ self.B_.T
        Xs = _lti_recursion(self.A_, V, x)[:M]
        Ys = Xs @ self.C_.T
        if U is not None:
            Ys += U @ self.D_.T
        return Ys
