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

from .checks import check_int
from .numpy_eval import CasadiFunction, NumpyFunction, UnsupportedOperation
from .optimizers import Problem
from .predictor import rollout

__all__ = ["CostGraph", "KINDS", "BLOCKED_ABOVE", "BLOCK_SAMPLES"]

#: The costs a training stage can minimise: ``V_R + V_P``, ``V_R``, ``V_P``, ``V_F``.
KINDS = ("joint", "reconstruction", "prediction", "features")


#: Records of more than this many samples (time steps times ``stride``) are evaluated a
#: block of ``BLOCK_SAMPLES`` samples' origins at a time (docs/performance.md, "The
#: record in blocks"): the graphs and the activations held at once are then a block's
#: size, not the record's. Measured: at 1600 samples one graph and blocks of 800 cost
#: the same, from 2400 up the blocks are cheaper (0.71x at 25600). The paper's records
#: (400 and 601 frames) are one graph, as they always were.
BLOCKED_ABOVE = 2000
#: Samples (origins times ``stride``) per block of a blocked record.
BLOCK_SAMPLES = 800


class CostGraph:
    """V_P, V_R and a training cost on one record or several, as functions of the free parameters.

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
    block : int, optional
        Rollout origins (time steps) per block of the numeric evaluation
        (:meth:`evaluator`): the sums of squared errors and their gradients are
        evaluated a block at a time and combined outside the logarithms (equal to the
        one-graph evaluation to rounding). 0 evaluates the record as one graph; the
        default blocks records of more than ``BLOCKED_ABOVE`` samples into blocks of
        ``BLOCK_SAMPLES`` samples.
    lengths : sequence of int, optional
        Several records of these lengths end to end in the rows (a
        :class:`~sysid_deep.data.MultiExperiment`), of any lengths: each is rolled out
        on its own, so no window spans two, and each cost is the log of the pooled
        mean, every record's sum of squared errors over the number of terms of all
        of them (not a mean of the records' costs). None (the default) is one record;
        not combined with ``stride``.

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
    block : int
        Origins per block of the numeric evaluation (0: one graph).

    Raises
    ------
    ValueError
        ``kind`` is unknown, the record (or one of ``lengths``) is too short for the
        order and ``loss_horizon``, ``lengths`` do not add up to the rows or come
        with a ``stride``, ``free`` is not increasing, or ``block`` is negative.

    Notes
    -----
    The CasADi Functions above are always graphs of the whole record (IPOPT's exact
    Hessian and symbolic calls need them); they are built on first use, so a blocked
    record that trains with BFGS never builds them.
    """

    def __init__(self, net, X, U, residual, n_pixels, kind="joint", loss_horizon=1, w_fixed=None, free=None,
                 X_input=None, stride=1, block=None, lengths=None):
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        n, s = net.order, int(stride)
        N = X.shape[0]
        if s < 1 or N % s:
            raise ValueError(f"stride must be a positive divisor of the N={N} rows, got {stride!r}")
        if lengths is not None:
            lengths = tuple(int(T) for T in lengths)
            if s != 1:
                raise ValueError(f"lengths (records end to end) cannot be combined with stride={stride}")
            if sum(lengths) != N or min(lengths) < 1:
                raise ValueError(f"lengths must be positive and add up to the N={N} rows, got {list(lengths)}")
        #: the records' lengths in time steps and their first rows
        self._lengths = (N // s,) if lengths is None else lengths
        self._starts = tuple(int(a) for a in np.cumsum((0,) + self._lengths[:-1]))
        for T in self._lengths:
            if T <= n + loss_horizon - 1:
                raise ValueError(f"a record of N={T} is too short for order={n} and loss_horizon={loss_horizon}")
        free = np.arange(net.n_params) if free is None else np.asarray(free, dtype=int)
        self.free = free
        self.w_fixed = np.zeros(net.n_params) if w_fixed is None else np.array(w_fixed, dtype=float)
        self._x = ca.MX.sym("x", len(free))
        self._P = net.layout.unpack(_assemble(self.w_fixed, free, self._x))
        self._net, self._kind, self._horizon, self._order, self._stride = net, kind, int(loss_horizon), n, s
        self._N, self._n_pixels = N, n_pixels
        rows = {"X": X} if X_input is None else {"X": X, "X_input": X_input}
        if U is not None:
            rows["U"] = U
        r = np.asarray(residual, dtype=float)
        k = self._horizon
        # the constant residuals of the costs' sums (the graph of the whole record adds
        # exactly these numbers, as it always has), and the number of terms of each sum:
        # frames, one-step and 1..k-step predictions (V_F's too)
        parts = [r[a * s : (a + T) * s] for a, T in zip(self._starts, self._lengths)]
        self._r = {"R": r.sum(), "P1": sum(p[n * s :].sum() for p in parts),
                   "Pk": sum(p[(n - 1 + j) * s :].sum() for j in range(1, k + 1) for p in parts)}
        self._count = {
            "R": sum(T * s for T in self._lengths), "P1": sum((T - n) * s for T in self._lengths),
            "Pk": sum(sum(T - n - j + 1 for j in range(1, k + 1)) * s for T in self._lengths)}
        if block is None:
            block = 0 if N <= BLOCKED_ABOVE else max(BLOCK_SAMPLES // s, 1)
        self.block = check_int(block, "block", 0)
        # several records are blocks of their own (their windows lie within them)
        self._layout = [(a + first, a + stop, own, origins) for a, T in zip(self._starts, self._lengths)
                        for first, stop, own, origins in _block_layout(T, n, k, self.block)
                        ] if self.block else []
        if len(self._layout) < 2:
            self.block, self._layout = 0, []
        # own read-only copies (the compiled graphs may keep derived arrays of them): the
        # blocks read windows of the rows, time first; the whole-record graph is fed
        # the record time along columns (built here, or on first use for a blocked one)
        if self.block:
            self._rows = _read_only({k: np.array(v, dtype=float, order="C") for k, v in rows.items()})
        else:
            self.data = self._whole_data(rows)

    def _whole_data(self, rows):
        n, s, k = self._order, self._stride, self._horizon
        data = {name: v.T for name, v in rows.items()}
        if k > 1 and self._kind in ("joint", "prediction") and len(self._lengths) == 1:
            # the 1..k-step targets side by side: the error of every horizon is one
            # subtraction and one reduction (docs/performance.md); the other costs do
            # not use them
            X = data["X"]
            data["targets"] = np.hstack([X[:, (n - 1 + j) * s :] for j in range(1, k + 1)])
        return _read_only({name: np.array(v, dtype=float, order="C") for name, v in data.items()})

    @cached_property
    def data(self):
        """The record as the whole-record graph is fed it: name -> read-only array, time along columns.

        A blocked record builds it only when a CasADi Function of the whole record is asked for.
        """
        return self._whole_data(self._rows)

    @cached_property
    def _whole(self):
        """The graph of the whole record: the record's symbols and ``{"J", "V_P", "V_R"}``."""
        net, P, n, s, horizon, N = self._net, self._P, self._order, self._stride, self._horizon, self._N
        syms = {k: ca.MX.sym(k, *v.shape) for k, v in self.data.items()}
        if len(self._lengths) > 1:
            return list(syms.values()), self._costs(self._records_sums(syms), ca.log)[0]
        w = _window(net, P, syms["X"], syms.get("X_input"), syms.get("U"), n, horizon, s)
        sums = {"R": w["R"], "P1": w["P1"]}
        if "targets" in syms:
            sums["Pk"] = ca.sumsqr(syms["targets"] - w["dec"])
        if self._kind == "features":
            Zc = w["Zc"]
            Zt = ca.horzcat(*[Zc[:, (n - 1 + j) * s :] for j in range(1, horizon + 1)])
            sums["F"] = ca.sumsqr(Zt - ca.horzcat(*w["preds"]))
            sums["C"] = ca.sumsqr(Zc - ca.repmat(ca.sum2(Zc) / N, 1, N))
        return list(syms.values()), self._costs(sums, ca.log)[0]

    def _records_sums(self, syms):
        """The sums of squares of several records (symbols of all, time along columns), each rolled out on its own."""
        sums, Zc = {}, []
        for a, T in zip(self._starts, self._lengths):
            part, z = self._window_sums({name: v[:, a : a + T] for name, v in syms.items()})
            for name, value in part.items():
                sums[name] = sums[name] + value if name in sums else value
            Zc.append(z)
        if self._kind == "features":
            Zc = ca.horzcat(*Zc)
            sums["C"] = ca.sumsqr(Zc - ca.repmat(ca.sum2(Zc) / self._N, 1, self._N))
        return sums

    def _window_sums(self, syms, own=None, origins=None):
        """The sums of squares of one window of a record (symbols, time along columns): ``(sums, Zc)``.

        ``own``, ``origins``: as :func:`_window` (None: the whole record). Without V_F's
        spread about the mean, which needs every frame (the caller adds it).
        """
        n, s, k = self._order, self._stride, self._horizon
        w = _window(self._net, self._P, syms["X"], syms.get("X_input"), syms.get("U"), n, k, s, own, origins)
        preds, dec = w["preds"], w["dec"]
        cols = np.cumsum([0] + [p.shape[1] for p in preds])

        def ahead(M, j):
            # what the window's j-step predictions are scored against: a view of the
            # window (the errors are summed horizon by horizon, no stacked copy)
            return M[:, (n - 1 + j) * s : (n - 1 + j) * s + preds[j - 1].shape[1]]

        sums = {"R": w["R"], "P1": w["P1"]}
        if k > 1:
            sums["Pk"] = w["P1"] + sum(ca.sumsqr(ahead(syms["X"], j) - dec[:, cols[j - 1] : cols[j]])
                                       for j in range(2, k + 1))
        if self._kind == "features":
            sums["F"] = sum(ca.sumsqr(ahead(w["Zc"], j) - preds[j - 1]) for j in range(1, k + 1))
        return sums, w["Zc"]

    # the Functions are built on first use: a validation graph needs no gradient, and
    # building one costs about 50 ms of the setup of a pendulum run
    _OUTPUTS = {
        "cost": ["J"], "terms": ["V_P", "V_R"], "cost_grad": ["J", "grad"],
        "cost_grad_terms": ["J", "grad", "V_P", "V_R"], "cost_terms": ["J", "V_P"],
    }

    @cached_property
    def _grad(self):
        return ca.gradient(self._whole[1]["J"], self._x)

    def _function(self, name):
        """``(x, *data) -> outputs``: the graph of the whole record, the record as inputs."""
        key = f"_fn_{name}"
        if key not in self.__dict__:
            syms, nodes = self._whole
            outs = self._OUTPUTS[name]
            exprs = [self._grad if o == "grad" else nodes[o] for o in outs]
            self.__dict__[key] = ca.Function(f"{name}_graph", [self._x, *syms], exprs, ["x", *self.data], outs)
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
            ``f(x)`` returning the outputs as a tuple of 2-D float64 arrays. The graph
            is compiled once for numpy (:class:`sysid_deep.numpy_eval.NumpyFunction`):
            the whole record's, with the record bound as its constants, or, with
            ``block``, one graph per shape of block (``_block_shapes``), fed each
            block's window at every call. What the compiler cannot take is evaluated by CasADi, as its
            Function of ``x`` alone. ``f.function`` is that Function (the record
            embedded; built on first use).
        """
        key = f"_ev_{name}"
        if key not in self.__dict__:
            function = lambda: getattr(self, name)  # noqa: E731
            try:
                if self.block:
                    ev = _Blocked(self, self._OUTPUTS[name], function)
                else:
                    bound = {i + 1: v for i, v in enumerate(self.data.values())}
                    ev = _Fed(NumpyFunction(self._function(name), bound=bound), function)
            except UnsupportedOperation:
                # CasADi evaluates what the compiler cannot: its graph of x alone, the
                # record embedded once (not converted to DM at every call)
                ev = CasadiFunction(function())
            self.__dict__[key] = ev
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

    # -- the record in blocks ------------------------------------------------------

    def _block_shapes(self):
        """Each block's shape ``(window, own, origins)``; blocks of one shape share a graph.

        One record has two (every block but the last, and the last); several records
        add their last blocks' shapes.
        """
        return [(stop - first, own, origins) for first, stop, own, origins in self._layout]

    def _block_graph(self, shape):
        """The sums of the window of a block of ``shape`` (:meth:`_block_shapes`), symbolic: ``(symbols, {name: sum})``."""
        key = f"_block_{shape}"
        if key in self.__dict__:
            return self.__dict__[key]
        window, own, origins = shape
        W = window * self._stride
        syms = {name: ca.MX.sym(name, v.shape[1], W) for name, v in self._rows.items()}
        if self._kind == "features":
            syms["mu"] = ca.MX.sym("mu", self._net.latent_dim, 1)
        sums, Zc = self._window_sums(syms, own, origins)
        s = self._stride
        if self._kind == "features":
            # V_F's spread about the record's mean, fed: at the mean the sum's derivative
            # in it is zero, so its gradient at a fixed mean is the exact one
            sums["C"] = ca.sumsqr(Zc[:, : own * s] - ca.repmat(syms["mu"], 1, own * s))
            sums["Zsum"] = ca.sum2(Zc[:, : own * s])
        self.__dict__[key] = (list(syms.values()), sums)
        return self.__dict__[key]

    @cached_property
    def _block_data(self):
        """Per block, the window's views of the record: ``(d, columns)`` arrays, time along columns."""
        s = self._stride
        return [tuple(v[first * s : stop * s].T for v in self._rows.values()) for first, stop, _, _ in self._layout]

    def _cost_sums(self):
        """The sums (names of ``_block_graph``'s) whose logarithms make the training cost."""
        pk = "Pk" if self._horizon > 1 else "P1"
        return {"joint": ["R", pk], "reconstruction": ["R"], "prediction": [pk], "features": ["F", "C"]}[self._kind]

    def _costs(self, sums, log):
        """The costs from the record's sums of squares: ``({"J", "V_P", "V_R"}, totals)``.

        ``sums`` holds CasADi expressions (the whole-record graph) or numbers (the
        blocks' totals), ``log`` the logarithm for them; a cost whose sums are missing
        is None. ``totals`` are the sums with their constant residuals.
        """
        M, count = self._n_pixels, self._count
        # each of the paper's costs is the log of a mean over the record: its sum plus
        # its constant residual over the number of terms
        total = {t: sums[t] + self._r[t] for t in ("R", "P1", "Pk") if t in sums}
        logs = {t: log(v / (2.0 * count[t] * M)) for t, v in total.items()}
        terms = self._cost_sums()
        J = None
        if self._kind == "features" and "F" in sums:
            J = log(sums["F"] / count["Pk"] / (sums["C"] / count["R"]))
        elif self._kind != "features" and all(t in logs for t in terms):
            J = logs[terms[0]] if len(terms) == 1 else logs[terms[0]] + logs[terms[1]]
        return {"J": J, "V_P": logs.get("P1"), "V_R": logs.get("R")}, total

    def _combine(self, sums, outputs, grads=None):
        """The outputs of one Function from the record's sums (and their gradients)."""
        out, total = self._costs(sums, np.log)
        if grads is not None:
            # the gradient of the log of a sum is the sum's gradient over the sum
            terms = self._cost_sums()
            inv = {"F": 1.0 / sums["F"], "C": -1.0 / sums["C"]} if self._kind == "features" else \
                {t: 1.0 / total[t] for t in terms}
            out["grad"] = sum(grads[t] * inv[t] for t in terms)
        return tuple(np.asarray(out[o], dtype=float).reshape(-1, 1) for o in outputs)


class _Blocked:
    """A Function of a :class:`CostGraph` evaluated a block of the record at a time.

    Each block's graph returns its sums of squared errors (and their gradients); the
    record's are their totals, and the costs, logarithms of those, are formed here.
    Only two graphs are compiled for a record (every block but the last has one
    shape; several records add their last blocks' shapes), so their size and the
    activations held at once are a block's, whatever the record's length.
    """

    def __init__(self, graph, outputs, function):
        self._graph, self._outputs, self._function = graph, outputs, function
        of = {"J": graph._cost_sums(), "V_P": ["P1"], "V_R": ["R"], "grad": []}
        self._sums = sorted({t for o in outputs for t in of[o]})
        self._grads = graph._cost_sums() if "grad" in outputs else []
        # V_F's mean, fed to the blocks (from the features' sums over the blocks' own frames)
        self._fed_mean = graph._kind == "features" and "J" in outputs
        # one graph per shape of block, compiled in the order the blocks first show them
        self._shapes = graph._block_shapes()
        self._compiled = {shape: self._compile(shape) for shape in dict.fromkeys(self._shapes)}
        if self._fed_mean:
            self._mean = {shape: self._compile(shape, mean=True) for shape in dict.fromkeys(self._shapes)}
        n_x = graph._x.shape[0]
        self.n_out = len(outputs)
        self.shapes_in = [(n_x, 1)]
        self.shapes_out = [(n_x, 1) if o == "grad" else (1, 1) for o in outputs]

    def _compile(self, shape, mean=False):
        g = self._graph
        syms, sums = g._block_graph(shape)
        x = g._x
        if mean or not self._fed_mean:
            syms = [v for v in syms if v.name() != "mu"]
        if mean:
            exprs = [sums["Zsum"]]
        else:
            exprs = [ca.vertcat(*[sums[t] for t in self._sums])]
            if self._grads:
                exprs.append(ca.horzcat(*[ca.gradient(sums[t], x) for t in self._grads]))
        return NumpyFunction(ca.Function("block_mean" if mean else "block_sums", [x, *syms], exprs))

    @property
    def function(self):
        """The CasADi Function of ``x`` alone (the whole record embedded; built on first use)."""
        return self._function()

    def __call__(self, x):
        g = self._graph
        data = g._block_data
        fns = [self._compiled[shape] for shape in self._shapes]
        extra = ()
        if self._fed_mean:
            means = [self._mean[shape] for shape in self._shapes]
            extra = (sum(f(x, *d)[0] for f, d in zip(means, data)) / g._N,)
        values, grads = 0.0, 0.0
        for f, d in zip(fns, data):
            out = f(x, *d, *extra)
            values = values + out[0]
            if self._grads:
                grads = grads + out[1]
        values = dict(zip(self._sums, values[:, 0]))
        if self._grads:
            grads = {t: grads[:, i : i + 1] for i, t in enumerate(self._grads)}
        return g._combine(values, self._outputs, grads if self._grads else None)


class _Fed:
    """A graph compiled with the record bound, called as a function of ``x`` alone."""

    def __init__(self, compiled, function):
        self._compiled, self._function = compiled, function
        self.n_out = compiled.n_out
        self.shapes_in, self.shapes_out = compiled.shapes_in, compiled.shapes_out

    @property
    def function(self):
        """The CasADi Function of ``x`` alone (the record embedded; built on first use)."""
        return self._function()

    def __call__(self, x):
        return self._compiled(x)


def _read_only(arrays):
    for v in arrays.values():
        v.setflags(write=False)
    return arrays


def _block_layout(T, n, k, B):
    """The blocks of a record of ``T`` time steps: ``(first, stop, own, origins)`` of each.

    A block takes ``B`` consecutive rollout origins; its window holds the ``n - 1`` lags
    before them and the ``k`` targets after them (frames shared with its neighbours,
    whose encodings it recomputes), and it owns the frames from its window's start up
    to the next block's (the reconstruction error and V_F's spread count every frame
    once). The last block runs to the record's end and keeps at least ``k`` origins
    (fewer than ``B + k``), so every other block's targets lie in the record.
    """
    full = max((T - n - k) // B, 0)  # the last block's origins: k to k + B - 1
    blocks = [(b * B, b * B + B + n - 1 + k, B, B) for b in range(full)]
    blocks.append((full * B, T, T - full * B, None))
    return blocks


def _window(net, P, X, X_input, U, order, horizon, stride, own=None, origins=None):
    """The auto-encoder and the rollouts on one window of a record, and its sums of squares.

    ``own``: the window's first frames (time steps) whose reconstruction counts (None:
    all); ``origins``: the rollout origins kept at every horizon (None: all the window
    has). Returns the clean encodings ``Zc``, the rollouts ``preds`` and their
    decoding ``dec``, the reconstruction error ``R`` and the one-step error ``P1``
    (sums of squares).
    """
    n, s = order, stride
    Z = net.encoder(P, X if X_input is None else X_input)
    Xo, Zo = (X, Z) if own is None else (X[:, : own * s], Z[:, : own * s])
    R = ca.sumsqr(Xo - net.decoder(P, Zo))
    preds = rollout(lambda Phi: net.step(P, Phi), Z, U, n, horizon, s)
    if origins is not None:
        preds = [p[:, : origins * s] if p.shape[1] > origins * s else p for p in preds]
    # one decoder call and one error sum for every horizon: one product per layer
    # and one reduction instead of k (docs/performance.md)
    dec = net.decoder(P, ca.horzcat(*preds))
    K1 = preds[0].shape[1]
    target = X[:, n * s :] if origins is None else X[:, n * s : n * s + K1]
    P1 = ca.sumsqr(target - dec[:, :K1])
    # the clean features, what V_F scores against (a denoising encoder's rollouts start
    # from its corrupted features)
    Zc = Z if X_input is None else net.encoder(P, X)
    return {"Zc": Zc, "preds": preds, "dec": dec, "R": R, "P1": P1}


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
