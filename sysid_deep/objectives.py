"""The paper's costs V_P and V_R as CasADi graphs over the flat parameter vector.

Errors are measured in pixel space, exactly as the paper writes them,

    V_R = log( 1/(2 N M) sum_t ||y_t - g(g^-1(y_t))||^2 ),
    V_P = log( 1/(2 N M) sum_t ||y_t - g(l(z_{t-1}, u_{t-1}, ..., z_{t-n}, u_{t-n}))||^2 ),

but computed on PCA scores: with an orthonormal basis the pixel error of a frame is
its score error plus the frame's constant truncation residual ``r_t``
(:mod:`sysid_deep.preprocessing`), so the graph adds ``sum_t r_t`` and works on 50
numbers per frame instead of 2601. The reported numbers are therefore the paper's,
not an approximation of them, and the gradients are unchanged by the constant.

The optional multi-step term (``loss_horizon = k > 1``, beyond the paper) replaces
the one-step sum by the sum over ``j = 1..k`` of the ``j``-step prediction errors of
the rolled-out NARX, normalised by the number of terms.
"""

from functools import cached_property

import casadi as ca
import numpy as np

from .numpy_eval import numpy_or_casadi
from .optimizers import Problem
from .predictor import rollout

__all__ = ["CostGraph", "KINDS"]

#: The costs a training stage can minimise: ``V_R + V_P``, ``V_R``, ``V_P``, ``V_F``.
KINDS = ("joint", "reconstruction", "prediction", "features")


class CostGraph:
    """V_P, V_R and a training cost on one record, as functions of the free parameters.

    Parameters
    ----------
    net : AutoencoderNARX
        The architecture whose parameters are optimised.
    X : ndarray, shape (N, d)
        Encoder inputs (PCA scores), time first.
    U : ndarray, shape (N, nu) or None
        Inputs (already scaled as the model scales them).
    residual : ndarray, shape (N,)
        Truncation residual ``r_t`` of each frame (zeros when no PCA is used).
    n_pixels : int
        ``M``, the dimension of the data space the paper's costs are normalised by.
    kind : {"joint", "reconstruction", "prediction", "features"}
        ``V_R + V_P``, ``V_R`` alone, ``V_P`` alone, or ``V_F``: the log mean squared
        error of the 1..``loss_horizon``-step feature predictions against the encoded
        features of ``X`` (the clean ones, with ``X_input``), over their variance (so
        that it does not depend on their scale), scored in feature space instead of
        through the decoder.
    loss_horizon : int, default 1
        ``k`` of the multi-step prediction term (1 is the paper's V_P).
    w_fixed : ndarray, optional
        Values of the parameters that are not free (separate training's second stage
        keeps the auto-encoder at these values).
    free : ndarray of int, optional
        Positions of the free parameters (default: all).
    X_input : ndarray, shape (N, d), optional
        What the encoder sees, when it is not ``X``: a denoising auto-encoder (Vincent
        et al. 2008) encodes corrupted inputs and is scored against the clean ``X``.
    stride : int, default 1
        Number of records interleaved in the rows of ``X``, ``U``, ``residual`` (and
        ``X_input``), time-major: row ``t * stride + w`` is time ``t`` of record ``w``
        (random subsequences of a long record). Each record is rolled out on its own,
        and the costs are the means over all of them; 1 is one record.

    Attributes
    ----------
    cost : casadi.Function
        ``cost(x) -> J`` over the free parameters ``x``.
    terms : casadi.Function
        ``terms(x) -> (V_P, V_R)`` (V_P is the one-step cost whatever ``loss_horizon``).
    cost_grad : casadi.Function
        ``cost_grad(x) -> (J, dJ/dx)``.
    cost_grad_terms : casadi.Function
        ``x -> (J, dJ/dx, V_P, V_R)``.
    cost_terms : casadi.Function
        ``x -> (J, V_P)``.

    Raises
    ------
    ValueError
        ``kind`` is unknown, the record is too short for the order and
        ``loss_horizon``, or ``free`` is not increasing.
    """

    def __init__(self, net, X, U, residual, n_pixels, kind="joint", loss_horizon=1, w_fixed=None, free=None,
                 X_input=None, stride=1):
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        n, s = net.order, int(stride)
        N = X.shape[0]
        if s < 1 or N % s:
            raise ValueError(f"stride must be a positive divisor of the N={N} rows, got {stride!r}")
        if N // s <= n + loss_horizon - 1:
            raise ValueError(f"a record of N={N // s} is too short for order={n} and loss_horizon={loss_horizon}")
        free = np.arange(net.n_params) if free is None else np.asarray(free, dtype=int)
        self.free = free
        self.w_fixed = np.zeros(net.n_params) if w_fixed is None else np.array(w_fixed, dtype=float)
        x = ca.MX.sym("x", len(free))
        P = net.layout.unpack(_assemble(self.w_fixed, free, x))

        # the record enters the graph as inputs fed at each evaluation, not as constants:
        # building a CasADi constant from numpy costs 0.1-0.7 us per element, most of the
        # setup of a long record (docs/performance.md)
        data = {"X": X.T} if X_input is None else {"X": X.T, "X_input": X_input.T}
        if U is not None:
            data["U"] = U.T
        horizon = int(loss_horizon)
        if horizon > 1:
            data["targets"] = np.hstack([X.T[:, (n - 1 + j) * s :] for j in range(1, horizon + 1)])
        # own read-only copies: the compiled graph may keep derived arrays of them
        self.data = {k: np.array(v, dtype=float, order="C") for k, v in data.items()}
        for v in self.data.values():
            v.setflags(write=False)
        syms = {k: ca.MX.sym(k, *v.shape) for k, v in self.data.items()}
        Xc, Uc = syms["X"], syms.get("U")
        r = np.asarray(residual, dtype=float)
        Z = net.encoder(P, syms.get("X_input", Xc))
        V_R = ca.log((ca.sumsqr(Xc - net.decoder(P, Z)) + r.sum()) / (2.0 * N * n_pixels))

        preds = rollout(lambda Phi: net.step(P, Phi), Z, Uc, n, horizon, s)
        # one decoder call and one error sum for every horizon: one product per layer
        # and one reduction instead of k (docs/performance.md)
        dec = net.decoder(P, ca.horzcat(*preds))
        K1 = preds[0].shape[1]
        V_P = ca.log((ca.sumsqr(Xc[:, n * s :] - dec[:, :K1]) + r[n * s :].sum()) / (2.0 * K1 * n_pixels))
        if horizon == 1:
            V_Pk = V_P
        else:
            targets = syms["targets"]
            res = sum(r[(n - 1 + j) * s :].sum() for j in range(1, horizon + 1))
            V_Pk = ca.log((ca.sumsqr(targets - dec) + res) / (2.0 * targets.shape[1] * n_pixels))
        if kind == "features":
            # scored against the clean record, as every cost (a denoising encoder's
            # rollouts start from its corrupted features)
            Zc = Z if X_input is None else net.encoder(P, Xc)
            Zt = ca.horzcat(*[Zc[:, (n - 1 + j) * s :] for j in range(1, horizon + 1)])
            spread = ca.sumsqr(Zc - ca.repmat(ca.sum2(Zc) / N, 1, N)) / N
            J = ca.log(ca.sumsqr(Zt - ca.horzcat(*preds)) / Zt.shape[1] / spread)
        else:
            J = {"joint": V_R + V_Pk, "reconstruction": V_R, "prediction": V_Pk}[kind]
        self._x, self._J, self._VP, self._VR = x, J, V_P, V_R
        self._syms = list(syms.values())

    # the Functions are built on first use: a validation graph needs no gradient, and
    # building one costs about 50 ms of the setup of a pendulum run
    _OUTPUTS = {
        "cost": ["J"], "terms": ["V_P", "V_R"], "cost_grad": ["J", "grad"],
        "cost_grad_terms": ["J", "grad", "V_P", "V_R"], "cost_terms": ["J", "V_P"],
    }

    @cached_property
    def _grad(self):
        return ca.gradient(self._J, self._x)

    def _function(self, name):
        """``(x, *data) -> outputs``: the graph with the record as inputs."""
        key = f"_fn_{name}"
        if key not in self.__dict__:
            nodes = {"J": self._J, "V_P": self._VP, "V_R": self._VR}
            outs = self._OUTPUTS[name]
            exprs = [self._grad if o == "grad" else nodes[o] for o in outs]
            self.__dict__[key] = ca.Function(f"{name}_graph", [self._x, *self._syms], exprs,
                                             ["x", *self.data], outs)
        return self.__dict__[key]

    def _embedded(self, name):
        # x -> outputs, the record embedded as constants (for CasADi's own use: IPOPT's
        # exact Hessian, symbolic calls); the numeric fast path is ``evaluator``
        f = self._function(name)
        x = ca.MX.sym("x", self._x.shape[0])
        outs = f.call([x, *(ca.DM(v) for v in self.data.values())])
        return ca.Function(name, [x], outs, ["x"], self._OUTPUTS[name])

    def evaluator(self, name):
        """The numeric fast path of one Function: ``x -> outputs`` with numpy arrays.

        Parameters
        ----------
        name : {"cost", "terms", "cost_grad", "cost_grad_terms", "cost_terms"}
            Which Function (the attributes of the same name).

        Returns
        -------
        callable
            ``f(x)`` returning the outputs as a tuple of 2-D float64 arrays; the graph is
            compiled once (:func:`sysid_deep.numpy_eval.numpy_or_casadi`) and fed the
            record at each call. ``f.function`` is the CasADi Function of ``x`` alone.
        """
        key = f"_ev_{name}"
        if key not in self.__dict__:
            self.__dict__[key] = _Fed(numpy_or_casadi(self._function(name)), self.data.values(),
                                      lambda: getattr(self, name))
        return self.__dict__[key]

    @cached_property
    def cost(self):
        """``x -> J``, the training cost over the free parameters."""
        return self._embedded("cost")

    @cached_property
    def terms(self):
        """``x -> (V_P, V_R)``, the paper's costs (V_P one-step whatever ``loss_horizon``)."""
        return self._embedded("terms")

    @cached_property
    def cost_grad(self):
        """``x -> (J, dJ/dx)``, the cost and its exact gradient."""
        return self._embedded("cost_grad")

    @cached_property
    def cost_grad_terms(self):
        """``x -> (J, dJ/dx, V_P, V_R)``, the cost, its gradient and the paper's costs.

        The training history's terms are nodes of the gradient's graph, so they come
        with every evaluation at no cost.
        """
        return self._embedded("cost_grad_terms")

    @cached_property
    def cost_terms(self):
        """``x -> (J, V_P)`` in one forward pass (what a validation monitor needs)."""
        return self._embedded("cost_terms")

    def problem(self, validation=None):
        """The training problem on this graph, evaluated on the fast path.

        Parameters
        ----------
        validation : callable, optional
            ``x -> (cost, V_P)`` on validation data (see :class:`sysid_deep.optimizers.Problem`).

        Returns
        -------
        Problem
            Cost, gradient and terms from :meth:`evaluator`.
        """
        return Problem(self.evaluator("cost"), self.evaluator("cost_grad_terms"), self.evaluator("terms"),
                       validation)

    def full(self, x):
        """Assemble the full parameter vector from the free parameters.

        Parameters
        ----------
        x : array_like, shape (n_free,)
            Values of the free parameters.

        Returns
        -------
        ndarray
            ``w_fixed`` with ``x`` at the positions ``free`` (a new array).
        """
        w = self.w_fixed.copy()
        w[self.free] = np.asarray(x, dtype=float).ravel()
        return w


class _Fed:
    """A compiled graph of ``(x, *data)`` called as a function of ``x``: the data fed at each call."""

    def __init__(self, compiled, data, function):
        self._compiled, self._data, self._function = compiled, tuple(data), function
        self.n_out = compiled.n_out
        self.shapes_in, self.shapes_out = compiled.shapes_in[:1], compiled.shapes_out

    @property
    def function(self):
        """The CasADi Function of ``x`` alone (the record embedded; built on first use)."""
        return self._function()

    def __call__(self, x):
        return self._compiled(x, *self._data)


def _assemble(w_fixed, free, x):
    """Flat MX vector equal to ``w_fixed`` with ``x`` in the positions ``free``.

    Built from contiguous runs with one ``vertcat``, so the graph holds plain slices
    of ``x`` and constants (no scatter node).
    """
    n = len(w_fixed)
    if len(free) == n and np.array_equal(free, np.arange(n)):
        return x
    mask = np.zeros(n, dtype=bool)
    mask[free] = True
    if not np.all(np.diff(free) > 0):
        raise ValueError("free parameter positions must be increasing")
    pieces, pos, k = [], 0, 0
    while pos < n:
        end = pos
        while end < n and mask[end] == mask[pos]:
            end += 1
        if mask[pos]:
            pieces.append(x[k : k + end - pos])
            k += end - pos
        else:
            pieces.append(ca.DM(w_fixed[pos:end]))
        pos = end
    return ca.vertcat(*pieces)
