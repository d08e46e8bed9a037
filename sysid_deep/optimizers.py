"""Prediction-error minimisation: one front door, ``minimize(problem, solver=...)``.

``solver="bfgs"``
    limited-memory BFGS (scipy's L-BFGS-B) driven by the exact gradient of the CasADi
    graph, evaluated through :mod:`sysid_deep.numpy_eval` (the graph's own instruction
    list run with numpy/BLAS), since training needs thousands of evaluations;
``solver="ipopt"``
    CasADi ``nlpsol`` with IPOPT. With ``hessian="limited-memory"`` (default) IPOPT
    gets the same fast objective and gradient through a ``casadi.Callback``; with
    ``hessian="exact"`` it works on the MX graph itself (small networks only).

Both return a :class:`TrainingResult` (scipy's ``OptimizeResult`` fields plus the
history), keep the best parameters seen on validation data when a monitor is given,
stop early when validation stops improving, and return the best point so far on
Ctrl-C with a warning instead of losing the run.
"""

import ctypes
import ctypes.util
import os
import platform
import re
import time
from bisect import bisect_right
from contextlib import contextmanager
from functools import cached_property

import casadi as ca
import numpy as np
from scipy.optimize import OptimizeResult
from scipy.optimize import minimize as _scipy_minimize
from threadpoolctl import threadpool_limits

from .checks import check_choice, check_int, check_positive
from .exceptions import ConvergenceWarning, TrainingError, warn_external
from .numpy_eval import numpy_or_casadi

__all__ = ["minimize", "TrainingResult", "Problem", "PlateauRule", "SOLVERS", "HESSIANS"]

#: Accepted values of ``solver``: L-BFGS-B (scipy) or IPOPT.
SOLVERS = ("bfgs", "ipopt")
#: Accepted values of IPOPT's ``hessian``.
HESSIANS = ("limited-memory", "exact")


class TrainingResult(OptimizeResult):
    """Result of a training run.

    Attributes
    ----------
    x : ndarray
        The returned free parameters (the best on validation data when a validation
        monitor was used, else the last iterate).
    fun : float
        Training cost at ``x``.
    success : bool
    status : int or str
        Solver status (scipy's code for bfgs, IPOPT's return status for ipopt).
    message : str
    nit, nfev : int
        Iterations and cost evaluations.
    history : dict of lists
        ``iteration``, ``cost``, ``V_P``, ``V_R``, ``validation`` (cost) and
        ``validation_fit1`` (NaN when not monitored), every ``record_every`` iterations.
    wall_time : float
        Seconds spent.
    solver : str
    stopped_early, interrupted, recovered : bool
    validation_cost : float
        Validation cost at ``x`` (NaN without a validation monitor).
    stage : TrainingStage
        The stage this result trained (:mod:`sysid_deep.stages`); set by the deep
        model on each of its results, absent from a bare :func:`minimize` result.
    warnings : list of str
        What went wrong short of an error (not converged, interrupted, stepped back
        from a non-finite cost); each is also a ``ConvergenceWarning`` unless
        ``minimize`` was called with ``warn=False``.
    """


class Problem:
    """A smooth cost over free parameters, built from a CasADi graph.

    Parameters
    ----------
    cost : casadi.Function or evaluator
        ``x -> J`` (the graph; IPOPT's exact-Hessian path uses it directly).
    cost_grad : casadi.Function or evaluator
        ``x -> (J, dJ/dx)`` of the same graph, or ``x -> (J, dJ/dx, V_P, V_R)``
        (then ``terms`` is evaluated only for points never evaluated).
    terms : casadi.Function or evaluator, optional
        ``x -> (V_P, V_R)`` for the progress display and history.

        A CasADi Function is compiled for numpy (:func:`sysid_deep.numpy_eval.numpy_or_casadi`);
        an evaluator (:meth:`sysid_deep.objectives.CostGraph.evaluator`: numpy arrays
        in and out, ``n_out``, ``shapes_in`` and its CasADi Function as ``function``)
        is used as it is.
    validation : callable, optional
        ``x -> (cost, V_P)`` on validation data: the cost (lower is better) enables
        keeping the best point and early stopping; ``V_P`` gives the validation
        one-step fit, ``FIT_1 = 100 (1 - sqrt(2 exp(V_P)))``.

    Attributes
    ----------
    n : int
        Number of free parameters.
    nfev : int
        Cost evaluations so far.
    """

    def __init__(self, cost, cost_grad, terms=None, validation=None):
        self._cost, self._terms_f = cost, terms
        self.n = cost.size1_in(0) if isinstance(cost, ca.Function) else cost.shapes_in[0][0]
        self._fg = _numeric(cost_grad)
        # a cost_grad with the outputs (J, grad, V_P, V_R) gives the terms of every
        # evaluated point; the history asks for them at the last one
        self._with_terms = self._fg.n_out == 4
        self._last = None
        self.validation = validation
        self.nfev = 0

    @cached_property
    def cost(self):
        """The cost as a ``casadi.Function`` of ``x`` (what IPOPT's exact Hessian works on)."""
        return self._cost if isinstance(self._cost, ca.Function) else self._cost.function

    @cached_property
    def _f(self):
        return _numeric(self._cost)

    @cached_property
    def _terms(self):
        return None if self._terms_f is None else _numeric(self._terms_f)

    def fun(self, x):
        """Evaluate the cost alone (line searches need no gradient).

        Parameters
        ----------
        x : ndarray, shape (n,)
            Free parameters.

        Returns
        -------
        float
            The cost ``J(x)``.
        """
        self.nfev += 1
        return float(self._f(x)[0].ravel()[0])

    def fun_grad(self, x):
        """Evaluate the cost and its gradient.

        Parameters
        ----------
        x : ndarray, shape (n,)
            Free parameters.

        Returns
        -------
        J : float
            The cost.
        grad : ndarray, shape (n,)
            Its exact gradient.
        """
        self.nfev += 1
        out = self._fg(x)
        if self._with_terms:
            self._last = (np.array(x, dtype=float), float(out[2].ravel()[0]), float(out[3].ravel()[0]))
        return float(out[0].ravel()[0]), out[1].ravel()

    def terms(self, x):
        """Evaluate the paper's costs for the progress display and history.

        Parameters
        ----------
        x : ndarray, shape (n,)
            Free parameters.

        Returns
        -------
        V_P : float
            The one-step prediction cost (NaN without ``terms``).
        V_R : float
            The reconstruction cost (NaN without ``terms``).
        """
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1], self._last[2]
        if self._terms is None:
            return np.nan, np.nan
        vp, vr = self._terms(x)
        return float(vp.ravel()[0]), float(vr.ravel()[0])


def _numeric(f):
    """A numpy callable for a CasADi Function (compiled once), or the evaluator given."""
    return numpy_or_casadi(f) if isinstance(f, ca.Function) else f


class PlateauRule:
    """The stopping rule at the plateau: the best cost fell by less than ``tol`` over ``window`` iterations.

    The costs are logarithms of mean squared errors, so ``tol`` is a relative
    decrease of the error (0.001: a tenth of a percent) and does not depend on the
    data's scale. The decision at iteration ``it`` compares the best cost so far with
    the best cost at the last record at least ``window`` iterations earlier.
    :func:`minimize` applies it every ``record_every`` iterations (its ``plateau``);
    subsequence training applies it at the end of each round.

    Parameters
    ----------
    window : int
        Iterations over which the decrease is measured.
    tol : float
        Smallest decrease of the best cost over ``window`` that counts as progress.

    Attributes
    ----------
    its, best : list
        The iterations recorded and the best cost at each.
    """

    def __init__(self, window, tol):
        self.window, self.tol = int(window), float(tol)
        self.its, self.best = [], []

    def update(self, it, cost):
        """Record the cost at iteration ``it``.

        Parameters
        ----------
        it : int
            The iteration (increasing from call to call).
        cost : float
            The cost there; a non-finite cost counts as no progress.

        Returns
        -------
        bool
            True when the run is on the plateau.
        """
        cost = float(cost) if np.isfinite(cost) else np.inf
        best = min(cost, self.best[-1]) if self.best else cost
        self.its.append(it)
        self.best.append(best)
        k = bisect_right(self.its, it - self.window) - 1
        return k >= 0 and self.best[k] - best < self.tol


class _Monitor:
    """Bookkeeping shared by both solvers: history, progress, best point, early stop."""

    def __init__(self, problem, x0, verbose, record_every, patience, label, max_iter=None, plateau=None):
        self.p = problem
        self.verbose = int(verbose)
        # verbose=1: a progress bar when tqdm is installed, else a line every 10 records;
        # verbose>=2: the lines (next to the solver's own output)
        self.bar = None
        if self.verbose == 1:
            try:
                from tqdm.auto import tqdm
            except ImportError:  # pragma: no cover - tqdm is an optional extra
                pass
            else:
                self.bar = tqdm(total=max_iter, desc=label, unit="it", leave=True, mininterval=0.5)
        self.every = max(int(record_every), 1)
        self.patience = patience
        self.plateau = None if plateau is None else PlateauRule(*plateau)
        self.stop_message = ""
        self.label = label
        self.history = {k: [] for k in ("iteration", "cost", "V_P", "V_R", "validation", "validation_fit1")}
        self.best_x = np.array(x0, dtype=float)
        self.best_val = np.inf
        self.best_it = 0
        self.last_finite = self.best_x.copy()
        self.nit = 0
        self.stop = False
        self.interrupted = False

    def __call__(self, x, cost):
        self.nit += 1
        it = self.nit
        if self.bar is not None:
            self.bar.update(1)
        if np.isfinite(cost):
            self.last_finite = np.array(x, dtype=float)
        if it % self.every and not self._is_first(it):
            return
        vp, vr = self.p.terms(x)
        val = fit1 = np.nan
        if self.p.validation is not None:
            val, vp_val = self.p.validation(x)
            fit1 = 100.0 * (1.0 - np.sqrt(2.0 * np.exp(vp_val)))
            if val < self.best_val:
                self.best_val, self.best_x, self.best_it = val, np.array(x, dtype=float), it
            elif self.patience is not None and it - self.best_it >= self.patience:
                self.stop = True
                self.stop_message = f"stopped early: validation cost not improved for {self.patience} iterations"
        if self.plateau is not None and not self.stop:
            on_validation = self.p.validation is not None
            if self.plateau.update(it, val if on_validation else cost):
                self.stop = True
                what = "validation" if on_validation else "training"
                self.stop_message = (f"stopped at the plateau: {what} cost fell by less than {self.plateau.tol:g} "
                                     f"in {self.plateau.window} iterations")
        for k, v in zip(self.history, (it, cost, vp, vr, val, fit1)):
            self.history[k].append(float(v))
        if self.bar is not None:
            post = {"cost": f"{cost:.4f}", "V_P": f"{vp:.3f}", "V_R": f"{vr:.3f}"}
            if not np.isnan(val):
                post["val FIT_1"] = f"{fit1:.2f}%"
            self.bar.set_postfix(post, refresh=False)
        elif self.verbose and (it % (self.every * 10) == 0 or self._is_first(it)):
            extra = "" if np.isnan(val) else f"  val cost {val: .4f}  val FIT_1 {fit1:.2f}%"
            print(f"[{self.label}] iter {it:6d}  cost {cost: .5f}  V_P {vp: .4f}  V_R {vr: .4f}{extra}", flush=True)

    def start(self, f0):
        """Score the starting point on validation data: it is a candidate too, so what is
        returned is never worse there than what was given. ``f0`` is its training cost."""
        if self.p.validation is not None:
            val = float(self.p.validation(self.best_x)[0])
            if np.isfinite(val):
                self.best_val = val
        if self.plateau is not None:
            self.plateau.update(0, self.best_val if self.p.validation is not None else f0)

    def close(self):
        if self.bar is not None:
            self.bar.close()

    @staticmethod
    def _is_first(it):
        return it == 1


def minimize(problem, x0, solver="bfgs", *, max_iter=3000, tol=1e-10, verbose=1,
             record_every=10, patience=None, plateau=None, hessian="limited-memory", memory=20, label="train", warn=True):
    """Minimise ``problem`` from ``x0``.

    Parameters
    ----------
    problem : Problem
        The cost and its gradient.
    x0 : ndarray
        Initial free parameters.
    solver : {"bfgs", "ipopt"}
        L-BFGS-B (scipy) or IPOPT.
    max_iter : int
        Iteration limit.
    tol : float
        Convergence tolerance (relative cost decrease for bfgs, IPOPT's ``tol``).
    verbose : int
        0 silent; 1 a progress bar (tqdm, when installed; else a line every
        ``10 * record_every`` iterations) with the cost, V_P, V_R and validation FIT_1;
        2 progress lines and the solver's own output.
    record_every : int
        History (and validation) period in iterations.
    patience : int, optional
        Stop when validation has not improved for this many iterations.
    plateau : (int, float), optional
        ``(window, tol)``: stop when the best cost (on validation when the problem has
        a validation monitor, else the training cost) fell by less than ``tol`` over
        the last ``window`` iterations; checked every ``record_every`` iterations.
        The costs are log mean squared errors, so ``tol`` is a relative decrease.
    hessian : {"limited-memory", "exact"}
        IPOPT's Hessian.
    memory : int
        Number of correction pairs of the limited-memory Hessian.
    label : str
        Shown in progress lines.
    warn : bool
        Issue a ``ConvergenceWarning`` (at the caller's line) for each entry of the
        result's ``warnings``; estimators that run ``minimize`` several times pass False
        and warn once for the whole fit.

    Returns
    -------
    TrainingResult
        The parameters returned and how the run went.

    Raises
    ------
    ValueError, TypeError
        ``solver``, ``hessian`` or ``max_iter`` is not valid.
    TrainingError
        The cost is not finite at ``x0``, or the point returned costs more than ``x0``.

    Warns
    -----
    ConvergenceWarning
        The solver stopped without converging, was interrupted (Ctrl-C), or the cost
        became non-finite and the last finite iterate was returned.
    """
    check_choice(solver, "solver", SOLVERS)
    check_choice(hessian, "hessian", HESSIANS)
    max_iter = check_int(max_iter, "max_iter", 0)
    x0 = np.array(x0, dtype=float)
    f0, _ = problem.fun_grad(x0)
    if not np.isfinite(f0):
        raise TrainingError(f"the training cost is {f0} at the initial parameters; check the data scale")
    if plateau is not None:
        plateau = (check_int(plateau[0], "plateau window", 1), check_positive(plateau[1], "plateau tol", allow_zero=True))
    mon = _Monitor(problem, x0, verbose, record_every, patience, label, max_iter, plateau)
    t0 = time.perf_counter()
    # one BLAS thread: at these matrix sizes threads only contend; large arrays reused
    # from one evaluation to the next instead of page-faulted in again (docs/performance.md)
    interrupted = False
    notes = []
    try:
        with threadpool_limits(limits=1, user_api="blas"), _large_arrays_reused():
            mon.start(f0)
            if solver == "bfgs":
                x, success, status, message = _run_bfgs(problem, x0, mon, max_iter, tol, memory)
            else:
                x, success, status, message = _run_ipopt(problem, x0, mon, max_iter, tol, memory, verbose, hessian)
    except KeyboardInterrupt:
        interrupted = True
        x, success, status, message = mon.last_finite, False, "interrupted", "interrupted by the user (Ctrl-C)"
        notes.append(f"training interrupted at iteration {mon.nit}: returning the best parameters so far")
    finally:
        mon.close()
    wall = time.perf_counter() - t0
    # bfgs stops at the first non-finite trial cost and returns the last finite iterate
    recovered = status == "nonfinite"
    warned = False
    f, _ = problem.fun_grad(x)
    if not np.isfinite(f):
        # step back to the last point with a finite cost instead of returning garbage
        x, recovered, warned = mon.last_finite, True, True
        f, _ = problem.fun_grad(x)
        message = f"{message}; the cost became non-finite, stepped back to the last finite iterate"
        notes.append(message)
    stopped_early = mon.stop
    vcost = np.nan
    if problem.validation is not None and mon.best_val < np.inf:
        vcost = problem.validation(x)[0]
        if not np.isfinite(vcost) or mon.best_val < vcost:
            x, vcost = mon.best_x, mon.best_val
            f, _ = problem.fun_grad(x)
    # judged on the point returned (the best on validation data when there is one)
    if f > f0 + 1e-9 * max(1.0, abs(f0)):
        raise TrainingError(f"training diverged: cost rose from {f0:.6g} to {f:.6g} ({solver}, status {status})")
    if not success and not interrupted and not stopped_early and not warned:
        notes.append(f"{solver} did not converge: {message} (status {status}) after {mon.nit} iterations")
    for note in notes if warn else ():
        warn_external(ConvergenceWarning(note, status))
    if verbose and not notes:
        # a run that warns has said it; this line is for the runs that end well
        print(f"[{label}] {solver}: {message} — cost {f:.5f} after {mon.nit} iterations, {wall:.2f} s", flush=True)
    return TrainingResult(
        x=x, fun=f, success=bool(success or stopped_early), status=status, message=message,
        nit=mon.nit, nfev=problem.nfev, history=mon.history, wall_time=wall, solver=solver,
        stopped_early=stopped_early, interrupted=interrupted, recovered=recovered,
        validation_cost=float(vcost), warnings=notes,
    )


class _Stop(Exception):
    pass


# glibc's mallopt parameters (malloc.h), and the thresholds its dynamic rule settles at
# in a process that has freed large arrays: mmap 32 MB (its cap), trim twice that
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_GLIBC_SETTLED_MMAP, _GLIBC_SETTLED_TRIM = 32 << 20, 64 << 20
# where a process's own thresholds come from: the tunable, else its legacy variable
_MALLOC_ENV = {_M_MMAP_THRESHOLD: ("glibc.malloc.mmap_threshold", "MALLOC_MMAP_THRESHOLD_"),
               _M_TRIM_THRESHOLD: ("glibc.malloc.trim_threshold", "MALLOC_TRIM_THRESHOLD_")}


# the numbers glibc's tunables reader takes (checked against glibc 2.36's malloc):
# Python's int(value, 0) refuses octal "010", which glibc reads as 8
_GLIBC_NUMBER = re.compile(r"[ \t]*\+?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")


def _malloc_thresholds_set(environ=None):
    """The malloc thresholds the environment sets, ``{mallopt parameter: bytes}``.

    glibc reads them at start-up from ``GLIBC_TUNABLES`` (``glibc.malloc.mmap_threshold``,
    ``glibc.malloc.trim_threshold``) or, failing that, from ``MALLOC_MMAP_THRESHOLD_``
    and ``MALLOC_TRIM_THRESHOLD_``, both through its ``strtoul``-like reader: leading
    blanks and a ``+`` allowed, ``0x`` hexadecimal, a leading ``0`` octal (``010`` is
    8), else decimal. A value that is not one such number is left out (glibc 2.36 reads
    its leading digits, or 0; it is an error in the environment, not a threshold).
    """
    environ = os.environ if environ is None else environ
    tunables = dict(item.split("=", 1) for item in environ.get("GLIBC_TUNABLES", "").split(":") if "=" in item)
    found = {}
    for param, (tunable, legacy) in _MALLOC_ENV.items():
        match = _GLIBC_NUMBER.fullmatch(tunables.get(tunable, environ.get(legacy)) or "")
        if match:
            digits = match.group(1)
            found[param] = int(digits, 16 if digits[:2] in ("0x", "0X") else 8 if digits[0] == "0" else 10)
    return found


@contextmanager
def _large_arrays_reused():
    """Keep freed large arrays in the heap for the next evaluation (glibc only).

    glibc serves an allocation above its mmap threshold (at most 32 MB however it
    adapts) by a fresh ``mmap`` and returns it to the system when freed, so every
    evaluation of a long record (activations of 50 x 4N float64 values, 41 MB at
    25600 frames) pays page faults again: 6-12 thousand per evaluation, and half of
    its time in the kernel (docs/performance.md). Within a training run the
    thresholds are raised, so freed arrays are reused; afterwards each is set back to
    the process's own value: the one its environment gives (``GLIBC_TUNABLES`` or
    ``MALLOC_*_THRESHOLD_``), else where glibc's dynamic rule settles in a process
    that has freed large arrays (setting a threshold turns that rule off, so it
    cannot be handed back); the memory kept is returned to the system. Elsewhere
    this does nothing.
    """
    mallopt = trim = None
    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c"))
            mallopt, trim = libc.mallopt, libc.malloc_trim
        except (OSError, AttributeError):  # pragma: no cover - an unusual libc
            pass
    own = {_M_MMAP_THRESHOLD: _GLIBC_SETTLED_MMAP, _M_TRIM_THRESHOLD: _GLIBC_SETTLED_TRIM,
           **_malloc_thresholds_set()}
    # each threshold that was raised is set back, also when the other one was refused
    raised = [] if mallopt is None else [
        (param, own[param]) for param in (_M_MMAP_THRESHOLD, _M_TRIM_THRESHOLD) if mallopt(param, 1 << 30)]
    try:
        yield
    finally:
        for param, value in raised:
            mallopt(param, value)
        if raised:
            trim(0)


def _run_bfgs(problem, x0, mon, max_iter, tol, memory):
    last = {"f": np.nan}

    def fg(x):
        f, g = problem.fun_grad(x)
        last["f"] = f
        if not np.isfinite(f):
            raise _Stop("non-finite cost")
        return f, g

    def callback(intermediate_result):
        mon(intermediate_result.x, float(intermediate_result.fun))
        if mon.stop:
            raise StopIteration

    if max_iter == 0:
        return x0, True, 0, "max_iter=0: no iterations"
    try:
        res = _scipy_minimize(
            fg, x0, jac=True, method="L-BFGS-B", callback=callback,
            options={"maxiter": int(max_iter), "maxfun": 4 * int(max_iter), "ftol": tol, "gtol": 1e-12,
                     "maxcor": int(memory)},
        )
    except _Stop:
        return (mon.last_finite, False, "nonfinite",
                f"the cost became non-finite ({last['f']}); stepped back to the last finite iterate")
    if mon.stop:
        return res.x, True, res.status, mon.stop_message
    return res.x, bool(res.success), int(res.status), str(res.message)


class _FastCost(ca.Callback):
    """The cost as a CasADi Callback whose value and gradient come from the numpy path.

    IPOPT with a limited-memory Hessian needs only ``f`` and ``grad f``; this gives it
    the same graph's values at the speed of the bfgs path.
    """

    def __init__(self, problem, mon):
        ca.Callback.__init__(self)
        self.problem, self.mon = problem, mon
        self._jac = None
        self.construct("fast_cost", {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.problem.n, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, arg):
        try:
            f = self.problem.fun(np.asarray(arg[0]).ravel())
        except KeyboardInterrupt:
            # CasADi turns exceptions in callbacks into a solver failure; remember the
            # Ctrl-C so the run is reported as interrupted, not as failed
            self.mon.interrupted = True
            raise
        return [f]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _FastGrad(self.problem, name, opts, self.mon)
        return self._jac


class _FastGrad(ca.Callback):
    def __init__(self, problem, name, opts, mon):
        ca.Callback.__init__(self)
        self.problem, self.mon = problem, mon
        self.construct(name, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.problem.n, 1) if i == 0 else ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, self.problem.n)

    def eval(self, arg):
        try:
            _, g = self.problem.fun_grad(np.asarray(arg[0]).ravel())
        except KeyboardInterrupt:
            self.mon.interrupted = True
            raise
        return [g[None, :]]


class _IterationCallback(ca.Callback):
    """IPOPT iteration hook: history, progress, early stopping and Ctrl-C."""

    def __init__(self, n, mon):
        ca.Callback.__init__(self)
        self.n, self.mon = n, mon
        self.interrupted = False
        self.construct("iteration", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.n, 1)
        if name == "f":
            return ca.Sparsity.dense(1, 1)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        try:
            self.mon(np.asarray(arg[0]).ravel(), float(arg[ca.nlpsol_out().index("f")]))
        except KeyboardInterrupt:
            self.interrupted = True
            return [1]
        return [1 if self.mon.stop else 0]


def _run_ipopt(problem, x0, mon, max_iter, tol, memory, verbose, hessian):
    x = ca.MX.sym("x", problem.n)
    if hessian == "exact":
        f = problem.cost(x)
    else:
        fast = _FastCost(problem, mon)
        f = fast(x)
    itcb = _IterationCallback(problem.n, mon)
    opts = {
        "ipopt.max_iter": int(max_iter),
        "ipopt.tol": float(tol),
        "ipopt.print_level": 5 if verbose >= 2 else 0,
        "print_time": verbose >= 2,
        # IPOPT backtracks from NaN trial points itself; CasADi's note on each is noise
        "show_eval_warnings": verbose >= 2,
        "ipopt.sb": "yes",
        "iteration_callback": itcb,
        "ipopt.hessian_approximation": hessian,
        "ipopt.limited_memory_max_history": int(memory),
    }
    solver = ca.nlpsol("train", "ipopt", {"x": x, "f": f}, opts)
    sol = solver(x0=x0)
    if itcb.interrupted or mon.interrupted:
        raise KeyboardInterrupt
    stats = solver.stats()
    status = stats.get("return_status", "unknown")
    xs = np.asarray(sol["x"]).ravel()
    if mon.stop:
        return xs, True, status, mon.stop_message
    ok = bool(stats.get("success", False)) or status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    return xs, ok, status, f"IPOPT: {status}"
