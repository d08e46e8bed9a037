"""NARX regressors, p-step rollouts and the latent observer in feature space.

``rollout`` is the paper's eq. multi_step_prediction; ``filtered`` and ``fit_gain``
are the predictor-corrector filter of ``observer="scalar"``, whose filtered features
the rollout can start from instead of the encoded frames.

The same code builds CasADi graphs (training objectives) and runs on numpy arrays
(prediction), so what is trained is exactly what predicts.
"""

import casadi as ca
import numpy as np

__all__ = ["rollout", "regressor", "bilinear_regressors", "filtered", "fit_gain"]


def _vcat(blocks):
    return np.vstack(blocks) if isinstance(blocks[0], np.ndarray) else ca.vertcat(*blocks)


def regressor(z_lags, u_lags):
    """Stack ``[z_{t-1}; u_{t-1}; ...; z_{t-n}; u_{t-n}]`` (the paper's order), column-wise.

    Parameters
    ----------
    z_lags : sequence of ndarray or casadi.MX
        ``z_lags[k]`` holds the features of lag ``k + 1``, one column per sample.
    u_lags : sequence of ndarray or casadi.MX, or None
        The inputs of the same lags; None for a system without inputs.

    Returns
    -------
    ndarray or casadi.MX
        The regressors, one column per sample (numpy for numpy blocks, else MX).
    """
    if u_lags is None:
        return _vcat(list(z_lags))
    return _vcat([b for pair in zip(z_lags, u_lags) for b in pair])


def bilinear_regressors(Phi, order, latent_dim, nu):
    """The products of every input and every feature of the regressors (``narx_bilinear``).

    The one definition of the bilinear regressors: the network's
    :meth:`~sysid_deep.networks.AutoencoderNARX.bilinear_regressors` and the
    least-squares fits of ``validation/`` use it.

    Parameters
    ----------
    Phi : ndarray or casadi.MX, shape (order * (latent_dim + nu), K)
        Regressors ``[z_{t-1}; u_{t-1}; ...; z_{t-n}; u_{t-n}]`` (:func:`regressor`),
        one column per sample.
    order, latent_dim, nu : int
        NARX order, feature dimension and number of inputs (``nu >= 1``).

    Returns
    -------
    ndarray or casadi.MX, shape (order * nu * order * latent_dim, K)
        Row ``a * order * latent_dim + b`` is the product of the ``a``-th input
        and the ``b``-th feature of ``Phi``, both counted in the regressor's order
        (lag 1 first).
    """
    block = latent_dim + nu
    z_rows = [k * block + i for k in range(order) for i in range(latent_dim)]
    u_rows = [k * block + latent_dim + i for k in range(order) for i in range(nu)]
    if isinstance(Phi, np.ndarray):
        Zr, Ur = Phi[z_rows], Phi[u_rows]
        return (Ur[:, None, :] * Zr[None, :, :]).reshape(-1, Phi.shape[1])
    Zr = ca.vertcat(*[Phi[i, :] for i in z_rows])
    return ca.vertcat(*[ca.repmat(Phi[a, :], len(z_rows), 1) * Zr for a in u_rows])


def rollout(step, Z, U, order, horizon, stride=1):
    """Iterate the one-step predictor from every origin of a record.

    Parameters
    ----------
    step : callable
        ``step(Phi) -> Zhat``: the NARX network applied to the columns of a regressor
        matrix ``(order * (m + nu), K)``.
    Z : (m, N) array or CasADi matrix
        Features ``z_t = g^-1(y_t)`` of the record, time along columns.
    U : (nu, N) array or CasADi matrix, or None
        Inputs ``u_t``.
    order : int
        NARX order ``n``.
    horizon : int
        Number of steps ``p >= 1``.
    stride : int, default 1
        Number of records interleaved along the columns, time-major: column
        ``t * stride + w`` is time ``t`` of record ``w`` (random subsequences of a
        long record trained as one batch). Every record is rolled out on its own;
        1 is one record.

    Returns
    -------
    list of (m, K_j) matrices, j = 1..p
        ``out[j-1][:, i]`` is ``zhat(t | t - j)`` for ``t = order - 1 + j + i``: the
        prediction made at origin ``o = order - 1 + i`` from the measured features
        ``z_o ... z_{o-n+1}`` and the known inputs up to ``t - 1``. ``K_j = N - order - j + 1``,
        so column ``i`` of every horizon shares its origin and ``out[j-1]`` targets
        ``Z[:, order - 1 + j:]`` (with ``stride`` s: ``K_j * s`` columns, interleaved
        as ``Z``, targeting ``Z[:, (order - 1 + j) * s:]``).
    """
    n, s = order, int(stride)
    N = Z.shape[1] // s
    K = N - n
    # lag k + 1 of the step taken at origin o is time o - k; with interleaved records a
    # time step is ``s`` columns, so the same slices take every record at once
    z_lags = [Z[:, (n - 1 - k) * s : (n - 1 - k + K) * s] for k in range(n)]
    out = []
    for j in range(1, horizon + 1):
        K = N - n - j + 1
        z_lags = [z[:, : K * s] for z in z_lags]
        u_lags = None if U is None else [U[:, (n + j - 2 - k) * s : (n + j - 2 - k + K) * s] for k in range(n)]
        zhat = step(regressor(z_lags, u_lags))
        out.append(zhat)
        z_lags = [zhat] + z_lags[:-1]
    return out


def filtered(step, Z, U, order, gain):
    """Filter the encoded features along a record with the NARX as predictor (numpy).

    ``zf_t = (1 - k) l(zf_{t-1}, u_{t-1}, ..., zf_{t-n}, u_{t-n}) + k z_t`` for
    ``t >= n``, ``zf_t = z_t`` for the first ``n`` samples (no prediction of them
    exists): the steady-state Kalman filter's measurement update with the encoded
    frame ``z_t = g^-1(y_t)`` as the measurement of the feature and a scalar gain
    ``k``. ``k = 1`` trusts the encoder and returns ``Z`` (bit for bit: ``0 * prior
    + z``); ``k = 0`` ignores every frame after the first ``n``.

    Parameters
    ----------
    step : callable
        ``step(Phi) -> Zhat`` on numpy regressor columns, as for :func:`rollout`.
    Z : ndarray, shape (m, N)
        Encoded features, time along columns.
    U : ndarray, shape (nu, N), or None
        Inputs (as the NARX sees them).
    order : int
        NARX order ``n``.
    gain : float
        ``k`` in [0, 1].

    Returns
    -------
    ndarray, shape (m, N)
        The filtered features; rollouts (:func:`rollout`) start from them as from ``Z``.
    """
    n, k = int(order), float(gain)
    out = np.array(Z, dtype=float)
    for t in range(n, out.shape[1]):
        z_lags = [out[:, t - 1 - j : t - j] for j in range(n)]
        u_lags = None if U is None else [U[:, t - 1 - j : t - j] for j in range(n)]
        prior = step(regressor(z_lags, u_lags))[:, 0]
        out[:, t] = (1.0 - k) * prior + k * out[:, t]
    return out


#: the grid on which :func:`fit_gain` brackets the gain before refining it
GAIN_GRID = np.linspace(0.0, 1.0, 11)


def fit_gain(step, decode, records, order, horizons):
    """The gain of :func:`filtered` that minimises the multi-step prediction error of records.

    The cost is the sum, over the records and the horizons, of the squared error
    between the targets and the decoded ``p``-step predictions rolled out from the
    filtered features (:func:`rollout` on :func:`filtered`), each over the steps
    where every horizon is defined. It is not convex in the gain in general, so a
    grid of :data:`GAIN_GRID` brackets the best value and a bounded scalar
    minimisation (Brent) refines it within the neighbouring grid points. A gain
    whose predictions are not finite is never chosen, and of equal costs the
    largest gain is (so a cost the gain does not change keeps ``k = 1``, the
    predictions without the observer).

    Parameters
    ----------
    step : callable
        The NARX step, as for :func:`filtered`.
    decode : callable
        ``decode(Zhat) -> Xhat``: features (columns) to the space the error is measured in.
    records : sequence of (Z, U, X)
        Each record's encoded features ``(m, N)``, inputs ``(nu, N)`` or None, and
        targets ``(d, N)`` in the decoded space.
    order : int
        NARX order ``n``.
    horizons : sequence of int
        The horizons ``p >= 1`` whose errors are summed.

    Returns
    -------
    float
        The gain, in [0, 1].

    Raises
    ------
    ValueError
        The predictions are not finite at any gain of the grid.
    """
    from scipy.optimize import minimize_scalar

    n, P = int(order), max(horizons)

    @np.errstate(over="ignore", invalid="ignore")  # a diverging rollout costs inf, below
    def cost(k):
        total = 0.0
        for Z, U, X in records:
            preds = rollout(step, filtered(step, Z, U, n, k), U, n, P)
            K = X.shape[1] - n - P + 1  # origins of the longest horizon: every horizon on the same ones
            for p in horizons:
                d = decode(preds[p - 1][:, :K]) - X[:, n - 1 + p : n - 1 + p + K]
                total += float(np.sum(d * d))
        return total

    # a rollout that diverges (an unstable NARX run from filtered lags) is no candidate
    values = np.array([cost(k) for k in GAIN_GRID])
    values[~np.isfinite(values)] = np.inf
    if not np.isfinite(values).any():
        raise ValueError("observer='scalar': no gain gives finite predictions, the NARX diverges from every "
                         "start; use observer=None")
    # a tie (a cost the gain does not change) goes to k = 1, the model without the observer
    i = GAIN_GRID.size - 1 - int(np.argmin(values[::-1]))
    lo, hi = GAIN_GRID[max(i - 1, 0)], GAIN_GRID[min(i + 1, GAIN_GRID.size - 1)]
    res = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4})
    return float(res.x) if np.isfinite(res.fun) and res.fun < values[i] else float(GAIN_GRID[i])
