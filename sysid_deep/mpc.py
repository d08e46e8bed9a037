"""Control from pixels: model predictive control on identified models, and LQR.

One optimal control problem serves every model. Over a horizon of ``H`` steps it
minimises

.. math::

    \\sum_{k=1}^{H} w_k \\|h(x_k) - r_k\\|_Q^2 + \\sum_{k=0}^{H-1} \\left(\\|u_k\\|_R^2
    + \\|u_k - u_{k-1}\\|_S^2\\right) \\; [+\\; \\rho \\sum_{k=1}^{H} w_k
    \\overline{(d(x_k) - y^*_k)^2}]

subject to ``x_0`` the current state, ``x_{k+1} = f(x_k, u_k)`` (multiple shooting: the
states are decision variables, tied by equality constraints), ``lo <= u_k <= hi`` and
``|u_k - u_{k-1}| <= rate_limit`` (``u_{-1}`` the input applied last), with ``w_H``
the terminal weight and ``w_k = 1`` otherwise. It is built once as a CasADi
``nlpsol`` with the state, the last input and the references as parameters, and
solved by IPOPT at every step, warm started from the previous solution shifted by one
step (``method="rti"``: a fixed number of Gauss-Newton SQP steps instead, the
real-time iteration). The solver status is checked after every solve: a failed solve applies the
next input of the previous plan and warns (:class:`FallbackWarning`).

What ``f``, ``h`` and the state are depends on the model:

- :class:`MPC` on a :class:`~sysid_deep.DeepDynamicalModel`: the NARX predictor with
  its lags as the state, ``x_t = [z_t; ...; z_{t-n+1}; u_{t-1}; ...; u_{t-n+1}]``
  (the state of :meth:`~sysid_deep.DeepDynamicalModel.linearize`), ``h(x) = z_t``;
  built on the model's own ``casadi_functions()``. The state comes from the frames
  through the encoder. ``d`` is the decoder (the optional pixel-space cost).
- :class:`MPC` on an :class:`~sysid_deep.baselines.n4sid.N4SID` model: ``f(x, u) = A x
  + B u``, ``h(x) = C x`` (the PCA scores of the frame), the state from the steady
  Kalman filter of the identified innovation form.
- :class:`StateMPC`: any known model as CasADi Functions, with the state measured (an
  oracle with the plant's true state).

:class:`LQR` is the linear alternative: ``control.dlqr`` on
:meth:`~sysid_deep.DeepDynamicalModel.linearize` at the target frame.

Controllers are callables ``controller(observation, info) -> u`` with ``reset()``, as
:func:`sysid_deep.closedloop.closed_loop` runs them.
"""

import time

import casadi as ca
import numpy as np

from .checks import check_bounds, check_choice, check_flag, check_int, check_positive, check_unit_interval
from .data import IdData, MultiExperiment
from .exceptions import ConvergenceWarning, DataError, warn_external
from .registry import is_deep as _is_deep

__all__ = ["MPC", "StateMPC", "LQR", "Controller", "MPCStep", "FallbackWarning", "PixelModel", "pendulum_oracle",
           "gym_pendulum_oracle"]

#: ``MPCStep.status`` of a step the LQR took (``handover``): no problem was solved.
HANDOVER_STATUS = "LQR_Handover"

#: IPOPT statuses taken as solved
_SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


class FallbackWarning(ConvergenceWarning):
    """An MPC solve failed and the controller applied its previous plan instead.

    Parameters
    ----------
    message : str
        What failed.
    status : str, optional
        The solver's return status.

    Attributes
    ----------
    status : str or None
        The solver's return status.
    """


class MPCStep:
    """What one MPC solve returned.

    Each parameter is stored as the attribute of the same name.

    Parameters
    ----------
    u : ndarray, shape (nu,)
        The input applied.
    u_plan : ndarray, shape (H, nu)
        The planned inputs (the previous plan shifted, after a fallback).
    x_plan : ndarray, shape (H + 1, nx)
        The predicted states.
    status : str
        The solver's return status (IPOPT's, or ``"QP_Failed (...)"`` for ``method="rti"``);
        ``"LQR_Handover"`` on a step the LQR took (``handover``), where no problem is
        solved, ``x_plan``/``u_plan`` are the shifted previous plan and ``cost`` is the
        LQR's cost-to-go ``e' P e``.
    success : bool
        Whether the solve succeeded (``status`` in ``Solve_Succeeded``,
        ``Solved_To_Acceptable_Level`` and a finite solution).
    fallback : bool
        Whether the previous plan was applied.
    iterations : int
        The solver's iterations (IPOPT's, or Gauss-Newton steps).
    solve_time : float
        Wall-clock seconds of the solver calls (with the steady-state target's, in
        offset-free MPC).
    cpu_time : float
        CPU seconds of the process during those calls (on a loaded machine the wall
        clock also counts time the process waited for a core).
    cost : float
        The optimal cost (nan after a fallback).
    """

    def __init__(self, u, u_plan, x_plan, status, success, fallback, iterations, solve_time, cpu_time, cost):
        self.u, self.u_plan, self.x_plan = u, u_plan, x_plan
        self.status, self.success, self.fallback = status, success, fallback
        self.iterations, self.solve_time, self.cpu_time, self.cost = iterations, solve_time, cpu_time, cost

    def __repr__(self):
        return (f"MPCStep(u={np.round(self.u, 4).tolist()}, status={self.status!r}, "
                f"iterations={self.iterations}, solve_time={1e3 * self.solve_time:.2f} ms)")


# -- argument checks -------------------------------------------------------------------
def _training_record(data):
    """``data=`` of the controllers as one record: what they read of it (the inputs' range,
    the features' spread) does not depend on the order of the samples."""
    if data is None or isinstance(data, IdData):
        return data
    if isinstance(data, MultiExperiment):
        return data.joined()
    raise TypeError(f"data must be the training IdData or MultiExperiment (or None), got {type(data).__name__}")


def _check_bounds(bounds, nu, data):
    if bounds is None:
        if data is None or data.u is None:
            raise ValueError("bounds=None takes the training inputs' range from data: pass data=<the training "
                             "IdData> or bounds=(lo, hi)")
        bounds = data.u.min(axis=0), data.u.max(axis=0)
    return check_bounds(bounds, nu)


def _check_rate(rate_limit, nu):
    if rate_limit is None:
        return None
    r = np.broadcast_to(np.asarray(rate_limit, dtype=float), (nu,)).copy()
    if not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ValueError(f"rate_limit must be None or positive and finite, got {rate_limit!r}")
    return r


def _check_weight(W, n, name):
    W = np.asarray(W, dtype=float)
    if W.ndim == 0:
        W = W * np.eye(n)
    elif W.shape == (n,):
        W = np.diag(W)
    if W.shape != (n, n) or not np.all(np.isfinite(W)):
        raise ValueError(f"{name} must be a number, a vector of {n} or a ({n}, {n}) matrix, got shape {W.shape}")
    if np.any(np.linalg.eigvalsh(0.5 * (W + W.T)) < -1e-12):
        raise ValueError(f"{name} must be positive semidefinite")
    return W


# -- the optimal control problem ---------------------------------------------------------
class _ShootingProblem:
    """The multiple-shooting NLP, built once; ``solve`` warm starts from the shifted last solution."""

    def __init__(self, f, h, nx, nu, ny, horizon, lo, hi, rate, Q, R, S, terminal_weight,
                 decoder=None, pixel_weight=0.0, solver_options=None, state_terminal=False, method="ipopt",
                 max_iter=None):
        H = horizon
        self.f, self.nx, self.nu, self.ny, self.H = f, nx, nu, ny, H
        self.lo, self.hi = lo, hi
        pixel = decoder is not None and pixel_weight > 0
        npx = decoder.size1_out(0) if pixel else 0
        self.npx = npx
        # SX is several times faster to differentiate and evaluate; the decoder's
        # pixel map is a dense (pixels x components) product, cheaper kept as MX
        Sym = ca.MX if pixel else ca.SX
        if not pixel:
            f, h = _expand(f), _expand(h)
        X, U = Sym.sym("X", nx, H + 1), Sym.sym("U", nu, H)
        x0, u_prev, r = Sym.sym("x0", nx), Sym.sym("u_prev", nu), Sym.sym("r", ny, H)
        # the input the target steady state needs (offset-free MPC); 0 otherwise
        u_ref = Sym.sym("u_ref", nu)
        # a third input of f is a disturbance held over the horizon (offset-free MPC)
        self.nd = nd = f.size1_in(2) if f.n_in() == 3 else 0
        d = Sym.sym("d", nd)
        step = (lambda x, u: f(x, u, d)) if nd else f
        rp = Sym.sym("r_pixels", npx, H)
        Qd, Rd, Sd = ca.DM(Q), ca.DM(R), ca.DM(S)
        P = ca.DM(terminal_weight * Q if np.ndim(terminal_weight) == 0 else terminal_weight)
        # the cost is a sum of weighted squares e' W e, kept as terms: its Gauss-Newton Hessian
        terms, g = [], [X[:, 0] - x0]
        lbg, ubg = [np.zeros(nx)], [np.zeros(nx)]
        up = u_prev
        for k in range(H):
            g.append(X[:, k + 1] - step(X[:, k], U[:, k]))
            lbg.append(np.zeros(nx))
            ubg.append(np.zeros(nx))
            terms += [(P if k == H - 1 else Qd, h(X[:, k + 1]) - r[:, k]), (Rd, U[:, k] - u_ref), (Sd, U[:, k] - up)]
            du = U[:, k] - up
            if pixel:
                w = 1.0 if k < H - 1 or np.ndim(terminal_weight) else float(terminal_weight)
                terms.append((w * pixel_weight / npx, decoder(h(X[:, k + 1])) - rp[:, k]))
            if rate is not None:
                g.append(du)
                lbg.append(-rate)
                ubg.append(rate)
            up = U[:, k]
        # a terminal cost on the whole state, (x_H - x_ref)' P (x_H - x_ref), both parameters
        # (the LQR's Riccati solution at the target, set with the target)
        self.state_terminal = bool(state_terminal)
        x_ref, P_state = Sym.sym("x_ref", nx if state_terminal else 0), Sym.sym("P", nx, nx if state_terminal else 0)
        if state_terminal:
            terms.append((P_state, X[:, H] - x_ref))
        self.x_ref, self.P_state = np.zeros(x_ref.numel()), np.zeros(P_state.numel())
        wvar = ca.vertcat(ca.vec(X), ca.vec(U))
        p = ca.vertcat(x0, u_prev, ca.vec(r), ca.vec(rp), d, u_ref, x_ref, ca.vec(P_state))
        self.method, self.max_iter = method, max_iter
        self.solver = _least_squares_nlpsol("mpc", wvar, p, terms, ca.vertcat(*g), method, max_iter, 1e-8,
                                            solver_options)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.lbx = np.r_[np.full(nx * (H + 1), -np.inf), np.tile(lo, H)]
        self.ubx = np.r_[np.full(nx * (H + 1), np.inf), np.tile(hi, H)]
        self.f_num = f
        self.d = np.zeros(nd)
        self.u_ref = np.zeros(nu)
        # the warm start is the primal plan only: IPOPT started from the shifted
        # multipliers too (warm_start_init_point) kept Pendulum-v1's oracle at the
        # stationary point of hanging at rest (0 % swing-up against 70 % without)
        self.last = None  # (X, U) of the last plan

    def _split(self, w):
        nX = self.nx * (self.H + 1)
        return (w[:nX].reshape(self.H + 1, self.nx), w[nX:].reshape(self.H, self.nu))

    def shifted(self):
        """The last plan advanced by one step (its last input held), or None."""
        if self.last is None:
            return None
        X, U = self.last
        xn = np.array(self.f_num(X[-1], U[-1], *([self.d] if self.nd else []))).ravel()
        return np.vstack([X[1:], xn]), np.vstack([U[1:], U[-1:]])

    def initial_guess(self, x0, u_prev, warm):
        guess = self.shifted() if warm else None
        if guess is None:
            u0 = np.clip(u_prev, self.lo, self.hi)
            X, U = np.tile(x0, (self.H + 1, 1)), np.tile(u0, (self.H, 1))
        else:
            X, U = guess
            X = X.copy()
            X[0] = x0  # the measured state, not the prediction of it
        return np.r_[X.ravel(), U.ravel()]

    def solve(self, x0, u_prev, refs, pixel_refs=None, warm=True):
        p = np.r_[x0, u_prev, refs.ravel()]
        if self.npx:
            p = np.r_[p, pixel_refs.ravel()]
        p = np.r_[p, self.d, self.u_ref, self.x_ref, self.P_state]
        w0 = self.initial_guess(x0, u_prev, warm)
        t, c = time.perf_counter(), time.process_time()
        sol = self.solver(x0=w0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        elapsed, cpu = time.perf_counter() - t, time.process_time() - c
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        w = np.array(sol["x"]).ravel()
        X, U = self._split(w)
        success = status in _SOLVED and bool(np.all(np.isfinite(w)))
        iters = int(stats.get("iter_count", -1))
        if success:
            # IPOPT relaxes bounds by a relative 1e-8 (bound_relax_factor): the input applied is inside them
            U = np.clip(U, self.lo, self.hi)
            self.last = (X, U)
            return MPCStep(U[0].copy(), U, X, status, True, False, iters, elapsed, cpu, float(sol["f"]))
        guess = self.shifted()
        if guess is None:  # nothing planned yet: hold the last input, within the bounds
            Xs, Us = np.tile(x0, (self.H + 1, 1)), np.tile(np.clip(u_prev, self.lo, self.hi), (self.H, 1))
        else:
            Xs, Us = guess
        self.last = (Xs, Us)
        warn_external(FallbackWarning(f"MPC solve failed ({status}); applying the previous plan's next input",
                                      status))
        return MPCStep(Us[0].copy(), Us, Xs, status, False, True, iters, elapsed, cpu, float("nan"))


class _SteadyTarget:
    """The steady state nearest a reference under a disturbance: the target of offset-free MPC.

    ``min rho ||x_s - f(x_s, u_s, d)||^2 + ||h(x_s) - r||_Q^2 + eps ||u_s||^2`` within the
    input bounds. The steady-state equation is a heavy penalty rather than a
    constraint, so a learnt model without an exact equilibrium near ``r`` still gives
    its nearest one; where an exact steady state at ``r`` exists, both terms vanish
    there and it is found exactly. ``eps`` (tiny) picks the smallest input among equal fits.
    """

    def __init__(self, f, h, nx, nu, ny, nd, lo, hi, Q, method="ipopt", max_iter=None):
        f, h = _expand(f), _expand(h)
        x, u, r, d = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("r", ny), ca.SX.sym("d", nd)
        rho = 1e4 * max(float(np.max(np.linalg.eigvalsh(Q))), 1e-12)
        terms = [(rho, x - f(x, u, d)), (ca.DM(Q), h(x) - r), (1e-9, u)]
        self.method = method
        self.solver = _least_squares_nlpsol("steady_target", ca.vertcat(x, u), ca.vertcat(r, d), terms, None,
                                            method, max_iter if method == "rti" else 100, 1e-10, None)
        self.nx, self.lbx = nx, np.r_[np.full(nx, -np.inf), lo]
        self.ubx = np.r_[np.full(nx, np.inf), hi]
        self.last = None

    def solve(self, x, r, d, u_ref):
        """The steady state and input ``(x_s, u_s)`` for reference ``r`` and disturbance ``d``.

        Started from the last solution (else from ``x`` and ``u_ref``); None, with a
        warning, when the solve fails (the caller keeps its last target).
        """
        w0 = self.last if self.last is not None else np.r_[x, u_ref]
        sol = self.solver(x0=w0, p=np.r_[r, d], lbx=self.lbx, ubx=self.ubx)
        status = str(self.solver.stats().get("return_status", "unknown"))
        w = np.array(sol["x"]).ravel()
        if status not in _SOLVED or not np.all(np.isfinite(w)):
            warn_external(FallbackWarning(f"steady-state target failed ({status}); keeping the last one", status))
            return None
        self.last = w
        return w[:self.nx], np.clip(w[self.nx:], self.lbx[self.nx:], self.ubx[self.nx:])


def _weight(W):
    """A weight of the cost's terms as a float (a number) or a casadi matrix (anything else).

    A casadi matrix is never a number here, even 1 x 1 (``np.ndim`` on one warns:
    casadi's numpy dispatch); a numpy array or matrix of any shape but 0-d becomes a
    ``DM``, so ``e' W e`` is a quadratic form and not ``W`` times ``e' e``.
    """
    if isinstance(W, (ca.DM, ca.SX, ca.MX)):
        return W
    return float(W) if np.ndim(W) == 0 else ca.DM(np.asarray(W, dtype=float))


def _least_squares_nlpsol(name, w, p, terms, g, method, max_iter, tol, options):
    """A solver of ``min sum e' W e`` over ``w`` (parameters ``p``) subject to ``g``, bounds given at the call.

    ``method="ipopt"``: a CasADi ``nlpsol`` (IPOPT, exact Hessian, to ``tol``).
    ``method="rti"``: :class:`_GaussNewtonRTI`, ``max_iter`` Gauss-Newton SQP steps.
    Both are called as ``solver(x0=, p=, lbx=, ubx=, lbg=, ubg=)`` with ``stats()``.
    """
    terms = [(_weight(W), e) for W, e in terms]
    J = sum(W * ca.sumsqr(e) if isinstance(W, float) else ca.bilin(W, e, e) for W, e in terms)
    if method == "rti":
        return _GaussNewtonRTI(name, w, p, J, terms, g, max_iter, options)
    nlp = {"x": w, "p": p, "f": J}
    if g is not None:
        nlp["g"] = g
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": tol,
            "ipopt.max_iter": 200 if max_iter is None else max_iter}
    opts.update(options or {})
    return ca.nlpsol(name, "ipopt", nlp, opts)


class _GaussNewtonRTI:
    """A fixed number of full Gauss-Newton SQP steps: the real-time iteration (Diehl et al. 2005).

    For ``min sum e' W e`` the Gauss-Newton Hessian ``2 sum J_e' W J_e`` is positive
    semidefinite by construction, so every QP is convex; on a linear model with this
    quadratic cost it is the exact Hessian and one step reaches the optimum. Each
    step solves the QP of the constraints linearised at the current point with
    ProxQP (through ``casadi.conic``, to 1e-10) and takes the full step (no line search: the
    warm start from the shifted plan is close, which is what the scheme relies on).
    Steps stop early once the step is below ``1e-10`` in the max norm. The QP's own
    status is checked after every step: a failed QP ends the solve with its status.
    """

    def __init__(self, name, w, p, J, terms, g, max_iter, options):
        self.max_iter = 1 if max_iter is None else max_iter
        Sym = type(w)
        Hgn = 0
        for W, e in terms:
            Je = ca.jacobian(e, w)
            Hgn += 2 * (W * ca.mtimes(Je.T, Je) if isinstance(W, float) else ca.mtimes([Je.T, W, Je]))
        Hgn = Sym(Hgn)  # a structural zero stays a matrix of the right size
        if Hgn.shape != (w.numel(), w.numel()):
            Hgn = Sym.zeros(w.numel(), w.numel()) + Hgn
        g = Sym.zeros(0, 1) if g is None else g
        A = ca.jacobian(g, w)
        self.ng = g.numel()
        self.local = ca.Function(f"{name}_gauss_newton_qp", [w, p], [J, ca.gradient(J, w), Hgn, g, A],
                                 ["w", "p"], ["f", "grad", "H", "g", "A"])
        # the cost at the final point alone: the QP's matrices there are not needed
        self.cost = ca.Function(f"{name}_cost", [w, p], [J], ["w", "p"], ["f"])
        # proxqp, not CasADi's own qrqp: qrqp failed ("Failed to calculate search
        # direction") on a linear plant whose bound and rate limit were active together
        # the user's options add to these (a "proxqp" dict of theirs to the tolerance)
        options = dict(options or {})
        opts = {"error_on_fail": False, **options, "proxqp": {"eps_abs": 1e-10, **options.get("proxqp", {})}}
        self.qp = ca.conic(f"{name}_qp", "proxqp", {"h": Hgn.sparsity(), "a": A.sparsity()}, opts)
        self._stats = {}

    def __call__(self, x0, p, lbx, ubx, lbg=None, ubg=None):
        w = np.array(x0, dtype=float).ravel()
        lbg = np.zeros(0) if lbg is None else lbg
        ubg = np.zeros(0) if ubg is None else ubg
        status, k = "Solve_Succeeded", 0
        for k in range(1, self.max_iter + 1):
            _, grad, H, gv, A = self.local(w, p)
            gv = np.array(gv).ravel()
            sol = self.qp(h=H, g=grad, a=A, lba=lbg - gv, uba=ubg - gv, lbx=lbx - w, ubx=ubx - w)
            qs = self.qp.stats()
            if not qs.get("success", False):
                status = f"QP_Failed ({qs.get('return_status', 'unknown')})"
                break
            dw = np.array(sol["x"]).ravel()
            w = w + dw
            if np.max(np.abs(dw), initial=0.0) <= 1e-10:
                break
        self._stats = {"return_status": status, "iter_count": k, "success": status == "Solve_Succeeded"}
        return {"x": ca.DM(w), "f": self.cost(w, p)}

    def stats(self):
        return dict(self._stats)


def _expand(fun):
    try:
        return fun.expand()
    except RuntimeError:  # a Function CasADi cannot expand to SX stays as it is
        return fun


# -- controllers -------------------------------------------------------------------------
class Controller:
    """Base of the controllers: ``reset()``, ``controller(observation, info) -> u``, and a log.

    Attributes
    ----------
    steps_ : list of MPCStep
        One entry per call since ``reset`` (MPC controllers).
    t_ : int
        Calls since ``reset``.
    """

    #: frames the controller expects, or None (checked by ``closed_loop``)
    frame_shape = None

    def reset(self):
        """Forget the past: the state estimate, the warm start and the log."""
        self.t_ = 0
        self.steps_ = []
        self.u_prev_ = np.zeros(self.nu)
        problem = getattr(self, "problem_", None)
        if problem is not None:
            problem.last = None
            problem.d = np.zeros_like(problem.d)
            problem.u_ref = np.zeros_like(problem.u_ref)
        if getattr(self, "steady_", None) is not None:
            self.steady_.last = None
        self._pred = None
        self._reset_observer()

    @property
    def disturbance_(self):
        """The disturbance estimate of offset-free MPC, ndarray.

        The size of what is measured (the features for :class:`MPC`, the state for
        :class:`StateMPC`) when ``disturbance_gain > 0``; empty (size 0) when the
        controller estimates none (``disturbance_gain=0``, N4SID, :class:`LQR`), so
        that ``size == 0`` says "no disturbance model" for every controller.
        """
        if not getattr(self, "disturbance_gain", 0.0):
            return np.zeros(0)
        # a copy: the estimate is the controller's state, changed only by its steps
        return self.problem_.d.copy()

    def _reset_observer(self):
        pass

    # -- offset-free MPC: a constant disturbance estimated from the one-step errors --
    def _setup_disturbance(self, gain, f_pred, nd, steady_target):
        """Estimate a disturbance of size ``nd`` with ``gain``; ``f_pred(x, u)`` predicts what is measured next."""
        self.disturbance_gain = check_unit_interval(gain, "disturbance_gain")
        self.steady_target = check_flag(steady_target, "steady_target")
        self._f_pred = f_pred
        p = self.problem_
        self.steady_ = (_SteadyTarget(p.f_num, self._h_num, self.nx, self.nu, self.ny, nd, *self.bounds_, self.Q_,
                                      self.method, self.max_iter)
                        if self.disturbance_gain and self.steady_target else None)

    def _predict_measured(self, x, u):
        if getattr(self, "disturbance_gain", 0.0):
            self._pred = np.array(self._f_pred(x, u)).ravel()

    def _estimate_disturbance(self, measured):
        # the one-step error of the model, low-passed: a constant disturbance that the
        # predictions carry over the horizon (an integrating disturbance model)
        if getattr(self, "disturbance_gain", 0.0) and self._pred is not None:
            d = self.problem_.d
            self.problem_.d = d + self.disturbance_gain * (measured - self._pred - d)

    def __call__(self, observation, info=None):
        """The input to apply after seeing ``observation``.

        Parameters
        ----------
        observation : ndarray
            The plant's observation (a frame, for the pixel models).
        info : dict, optional
            The plant's info (``StateMPC`` reads the state from it).

        Returns
        -------
        ndarray, shape (nu,)
        """
        x = self._observe(observation, info)
        u = self._act(x)
        self._advance_observer(u)
        self.u_prev_ = u
        self.t_ += 1
        return u

    def _advance_observer(self, u):
        pass

    # -- the MPC part shared by MPC and StateMPC --
    def _setup_mpc(self, f, h, nx, ny, horizon, bounds, rate_limit, Q, R, S, terminal_weight, data,
                   decoder=None, pixel_weight=0.0, solver_options=None, warm_start=True, lqr_terminal=None,
                   method="ipopt", max_iter=None, handover=0.0):
        """Check the settings and build the problem; ``lqr_terminal`` says where ``"lqr"`` and a handover
        are refused and why."""
        self.horizon = check_int(horizon, "horizon", 1)
        self.bounds_ = _check_bounds(bounds, self.nu, data)
        self.rate_limit_ = _check_rate(rate_limit, self.nu)
        self.Q_ = _check_weight(Q, ny, "Q")
        self.R_ = _check_weight(R, self.nu, "R")
        self.S_ = _check_weight(S, self.nu, "S")
        if isinstance(terminal_weight, ca.DM):  # np.ndim on a DM warns (casadi's numpy dispatch)
            terminal_weight = terminal_weight.full()
        # "lqr": a terminal cost on the whole state, set with the target (_set_terminal)
        state_terminal = isinstance(terminal_weight, str)
        if state_terminal and (terminal_weight != "lqr" or lqr_terminal is not None):
            raise ValueError(f"terminal_weight must be a number, a matrix or 'lqr'"
                             f"{f' ({lqr_terminal})' if lqr_terminal else ''}, got {terminal_weight!r}")
        self.terminal_weight = ("lqr" if state_terminal
                                else check_positive(terminal_weight, "terminal_weight", allow_zero=True)
                                if np.ndim(terminal_weight) == 0
                                else _check_weight(terminal_weight, ny, "terminal_weight"))
        self.handover = check_positive(handover, "handover", allow_zero=True)
        if self.handover and lqr_terminal is not None:
            raise ValueError(f"handover must be 0 ({lqr_terminal}), got {handover!r}")
        if self.handover and self.rate_limit_ is not None:
            # the LQR's law and its ellipsoid know the bounds only: a rate limit would be dropped
            raise ValueError(f"handover must be 0 with a rate_limit (the LQR's law does not keep a rate "
                             f"limit), got handover={handover!r}")
        self.pixel_weight = check_positive(pixel_weight, "pixel_weight", allow_zero=True)
        self.warm_start = check_flag(warm_start, "warm_start")
        self.method = check_choice(method, "method", ("ipopt", "rti"))
        self.max_iter = check_int(max_iter, "max_iter", 1, allow_none=True)
        self.nx, self.ny = nx, ny
        self.problem_ = _ShootingProblem(f, h, nx, self.nu, ny, self.horizon, *self.bounds_, self.rate_limit_,
                                         self.Q_, self.R_, self.S_, 0.0 if state_terminal else self.terminal_weight,
                                         decoder,
                                         self.pixel_weight, solver_options, state_terminal, self.method,
                                         self.max_iter)
        self._lqr = None  # (x*, u*, K, P, level) of the LQR at the target: the terminal cost and the handover
        if state_terminal or self.handover:
            x, u, d = ca.MX.sym("x", nx), ca.MX.sym("u", self.nu), ca.MX.sym("d", self.problem_.nd)
            nxt = f(x, u, d) if self.problem_.nd else f(x, u)
            self._linearised = ca.Function("linearised", [x, u, d],
                                           [ca.jacobian(nxt, x), ca.jacobian(nxt, u), ca.jacobian(h(x), x)])

    def _rest_state(self, x, u):
        """The state of rest that the steady state ``(x, u)`` stands for (itself here)."""
        return x

    def _set_terminal(self, xs, us, d):
        """The LQR at the steady state ``(xs, us)`` under disturbance ``d``: terminal cost and handover.

        The model is linearised there and ``P`` solves its Riccati equation with the
        stage weights ``C' Q C`` and ``R``, so ``(x_H - xs)' P (x_H - xs)`` is the
        LQR's cost-to-go in deviations from that steady state (the input cost is
        measured from ``us`` too), and ``u = us - K (x - xs)`` its law. The handover
        level is the largest ``c`` for which that law stays within the bounds on
        the whole ellipsoid ``(x - xs)' P (x - xs) <= c``: ``min_i m_i^2 / (K_i P^+ K_i')``
        over the inputs, ``m_i`` the distance of ``us_i`` to its nearer bound (the
        ellipsoid's largest ``K_i e`` is ``sqrt(c K_i P^+ K_i')``). Where the DARE has no
        solution the last LQR is kept, with a warning.
        """
        import control

        A, B, C = (np.array(M) for M in self._linearised(xs, us, np.broadcast_to(d, (self.problem_.nd,))))
        try:
            K, P, _ = control.dlqr(A, B, C.T @ self.Q_ @ C, self.R_)
        except (ValueError, np.linalg.LinAlgError) as err:
            warn_external(FallbackWarning(f"no LQR at the steady state ({err}); keeping the last one",
                                          "dlqr failed"))
            return
        xs, us, K, P = np.asarray(xs, dtype=float).copy(), np.asarray(us, dtype=float).copy(), np.asarray(K), \
            np.asarray(P)
        lo, hi = self.bounds_
        margin = np.maximum(np.minimum(hi - us, us - lo), 0.0)
        spread = np.einsum("ij,jk,ik->i", K, np.linalg.pinv(P), K)
        level = float(np.min(np.where(spread > 0, margin**2 / np.where(spread > 0, spread, 1.0), np.inf)))
        self._lqr = (xs, us, K, P, level)
        if self.problem_.state_terminal:
            self.problem_.x_ref = xs
            self.problem_.P_state = P.ravel(order="F")

    def _handed_over(self, x, t, c):
        """The LQR's step where ``x`` is inside the handover ellipsoid (see :meth:`_set_terminal`), else None."""
        if not self.handover or self._lqr is None:
            return None
        xs, us, K, P, level = self._lqr
        e = x - xs
        v = float(e @ P @ e)
        if v > self.handover * level:
            return None
        u = np.clip(us - K @ e, *self.bounds_)
        p = self.problem_
        # the plan keeps moving with time, so that a return to the MPC starts from it
        p.last = p.shifted()
        X, U = p.last if p.last is not None else (np.tile(x, (p.H + 1, 1)), np.tile(u, (p.H, 1)))
        return MPCStep(u, U, X, HANDOVER_STATUS, True, False, 0, time.perf_counter() - t, time.process_time() - c, v)

    def _references(self):
        """References ``r_{t+1} .. r_{t+H}`` from the target trajectory (its last entry held)."""
        idx = np.minimum(self.t_ + 1 + np.arange(self.horizon), len(self.target_) - 1)
        pix = self.target_pixels_[idx] if self.target_pixels_ is not None else None
        return self.target_[idx], pix

    def _act(self, x):
        refs, pix = self._references()
        t, c = time.perf_counter(), time.process_time()
        if getattr(self, "steady_", None) is not None:
            # the input cost is measured from the input that holds the final reference
            # under the current disturbance estimate, so R leaves no offset either
            steady = self.steady_.solve(x, refs[-1], self.disturbance_, self.problem_.u_ref)
            if steady is not None:
                self.problem_.u_ref = steady[1]
                if self.problem_.state_terminal or self.handover:
                    # and the LQR is built at that steady state, not at rest under zero input
                    self._set_terminal(self._rest_state(*steady), steady[1], self.disturbance_)
        step = self._handed_over(x, t, c)
        if step is None:
            t, c = time.perf_counter() - t, time.process_time() - c
            step = self.problem_.solve(x, self.u_prev_, refs, pix, warm=self.warm_start)
            step.solve_time, step.cpu_time = step.solve_time + t, step.cpu_time + c  # a step's time includes the target
        self.steps_.append(step)
        return step.u

    def plan(self):
        """The last plan: predicted outputs ``h(x_1..x_H)`` and inputs.

        Returns
        -------
        outputs : ndarray, shape (H, ny)
            The predicted outputs of the plan.
        inputs : ndarray, shape (H, nu)
            The planned inputs.

        Raises
        ------
        RuntimeError
            Before the first step.
        """
        if not getattr(self, "steps_", None):
            raise RuntimeError("no plan yet: call the controller on an observation first")
        s = self.steps_[-1]
        h = self._h_num
        return np.array([np.array(h(x)).ravel() for x in s.x_plan[1:]]), s.u_plan

    @property
    def solve_times_(self):
        """Wall-clock seconds of every solve since ``reset``, ndarray (the LQR's handover steps, which solve nothing, left out)."""
        return np.array([s.solve_time for s in self._solves()])

    @property
    def cpu_times_(self):
        """CPU seconds of every solve since ``reset``, ndarray (handover steps left out)."""
        return np.array([s.cpu_time for s in self._solves()])

    def _solves(self):
        # a handover step's time is the LQR's law: counting it would flatter the solver's median
        return [s for s in getattr(self, "steps_", []) if s.status != HANDOVER_STATUS]


def _is_n4sid(model):
    from .baselines.n4sid import N4SID

    return isinstance(model, N4SID)


def _check_pixel_model(model):
    from sklearn.utils.validation import check_is_fitted

    if not (_is_deep(model) or _is_n4sid(model)):
        raise TypeError(f"model must be a fitted DeepDynamicalModel or N4SID, got {type(model).__name__}")
    check_is_fitted(model)
    if model.n_inputs_ == 0:
        raise DataError("model has no inputs (it was identified from a time series): there is nothing to control")
    return model


class PixelModel:
    """A fitted pixel model as a controller sees it: state, dynamics, output and encoder.

    The one place that turns a :class:`~sysid_deep.DeepDynamicalModel` or an
    :class:`~sysid_deep.baselines.n4sid.N4SID` model into CasADi Functions of a state
    ``x`` (what :class:`MPC` and :class:`LQR` control) and frames into features.

    Parameters
    ----------
    model : DeepDynamicalModel or N4SID
        Fitted on frames with inputs.

    Attributes
    ----------
    f : casadi.Function
        ``(x, u, d) -> x_next`` for the deep model (``d`` a feature disturbance added
        to the predicted features), ``(x, u) -> x_next`` for N4SID.
    h : casadi.Function
        ``x -> y``: the features (deep) or the PCA scores (N4SID).
    predict_z : casadi.Function
        ``(x, u) -> z_next``, the predicted features without disturbance (deep only).
    decoder : casadi.Function or None
        Features to flattened pixels.
    nx, ny, nu : int
        Sizes of the state, the features and the inputs.
    order : int
        The NARX order (deep only).
    frame_shape : tuple of int
        The model's frame shape.

    Raises
    ------
    DataError
        An N4SID model with a feedthrough term.

    Notes
    -----
    The deep model's state is ``[z_t; ...; z_{t-n+1}; u_{t-1}; ...; u_{t-n+1}]``, the
    state of :meth:`~sysid_deep.DeepDynamicalModel.linearize`.
    """

    def __init__(self, model):
        self.model = model
        self.nu = model.n_inputs_
        self.frame_shape = tuple(model.output_shape_)
        self.n_pixels = int(np.prod(self.frame_shape))
        if _is_deep(model):
            self._init_deep(model)
        else:
            self._init_n4sid(model)

    def _init_deep(self, model):
        fun = model.casadi_functions()
        n, m, nu = model.net_.order, model.net_.latent_dim, self.nu
        self.order, self.ny, self.nx = n, m, n * m + (n - 1) * nu
        x, u = ca.MX.sym("x", self.nx), ca.MX.sym("u", nu)
        z_next = fun["predictor"](x[: n * m], ca.vertcat(u, x[n * m:]))
        d = ca.MX.sym("d", m)
        x_next = ca.vertcat(z_next + d, *_shift_lags(x, u, n, m, nu))
        self.f = ca.Function("narx_state_step", [x, u, d], [x_next], ["x", "u", "d"], ["x_next"])
        self.predict_z = ca.Function("narx_one_step", [x, u], [z_next], ["x", "u"], ["z_next"])
        self.h = ca.Function("features", [x], [x[:m]], ["x"], ["z"])
        self.decoder = fun["decoder"]
        self._encoder = _expand(fun["encoder"])

    def _init_n4sid(self, model):
        if model.D_.size and np.any(model.D_ != 0):
            raise DataError("model has a feedthrough term D != 0; the MPC needs a strictly proper N4SID model "
                            "(feedthrough=False, the default)")
        A, B, C = model.A_, model.B_, model.C_
        self.nx, self.ny = A.shape[0], C.shape[0]
        x, u = ca.MX.sym("x", self.nx), ca.MX.sym("u", self.nu)
        self.f = ca.Function("ss_step", [x, u], [ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u)],
                             ["x", "u"], ["x_next"])
        self.h = ca.Function("ss_output", [x], [ca.mtimes(ca.DM(C), x)], ["x"], ["y"])
        if model.pca_ is not None:
            V, mu = ca.DM(model.pca_.components_), ca.DM(model.pca_.mean_)
            y = ca.MX.sym("y", self.ny)
            self.decoder = ca.Function("scores_to_pixels", [y], [ca.mtimes(V.T, y) + mu], ["y"], ["pixels"])
        else:
            self.decoder = None

    def features(self, frames):
        """The model's features of frames: the encoder's ``z``, or N4SID's PCA scores.

        Parameters
        ----------
        frames : array_like, shape (K, H, W)
            Frames of the model's shape.

        Returns
        -------
        ndarray, shape (K, ny)
            One row of features per frame.
        """
        Y = np.asarray(frames, dtype=float).reshape(len(frames), -1)
        if _is_deep(self.model):
            return np.array(self._encoder(Y.T)).T
        return self.model.pca_.transform(Y) if self.model.pca_ is not None else Y

    def feature_weight(self, data):
        """The default weight ``Q``: one over the features' mean variance on ``data``.

        Parameters
        ----------
        data : IdData or None
            The training data; None gives 1.

        Returns
        -------
        float
            The weight.
        """
        if data is None:
            return 1.0
        Z = self.features(data.frames if data.is_image else data.Y)
        return 1.0 / max(float(np.mean(np.var(Z, axis=0))), 1e-12)

    def check_frames(self, target, name):
        """An image of ``frame_shape`` or a trajectory of them, as ``(K, H, W)``.

        Parameters
        ----------
        target : array_like
            One image or a stack of images.
        name : str
            The argument's name in error messages.

        Returns
        -------
        ndarray, shape (K, H, W)
            The images as floats.

        Raises
        ------
        DataError
            The wrong shape, or NaN or inf values.
        """
        a = np.asarray(target, dtype=float)
        if a.shape == self.frame_shape:
            a = a[None]
        if a.ndim != len(self.frame_shape) + 1 or a.shape[1:] != self.frame_shape or a.shape[0] < 1:
            raise DataError(f"{name} must be an image of shape {self.frame_shape} or a trajectory of them "
                            f"(K, {', '.join(map(str, self.frame_shape))}), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise DataError(f"{name} contains NaN or inf values")
        return a


def _shift_lags(x, u, n, m, nu):
    """The lags of the NARX state after a step, without the new feature: ``[z_t..; u_t, u_{t-1}..]``."""
    if n == 1:
        return [x[:0]]
    return [x[: (n - 1) * m], u, x[n * m: n * m + (n - 2) * nu]]


class MPC(Controller):
    """Model predictive control from pixels on an identified model (deep or N4SID).

    Parameters
    ----------
    model : DeepDynamicalModel or N4SID
        Fitted on frames with inputs.
    target : array_like, optional
        An image of the model's frame shape, or a trajectory of them ``(K, H, W)``
        (followed from the first step, its last image held); encoded to features.
        Or use ``target_features``. Can be changed later with :meth:`set_target`.
    horizon : int, default 10
        Prediction horizon ``H`` in samples.
    bounds : (lo, hi), optional
        Input bounds (scalars or one per input); they must contain 0. Default: the
        range of the inputs in ``data``.
    rate_limit : float or array_like, optional
        Bound on ``|u_k - u_{k-1}|`` per sample.
    Q : float, vector or matrix, optional
        Weight of the feature error. Default: the identity divided by the mean
        variance of the features over ``data`` (identity without data), so errors are
        measured relative to the spread of the training features.
    R : float, vector or matrix, default 1e-3
        Weight of ``u' R u`` (physical units of the inputs).
    S : float, vector or matrix, default 0
        Weight of the input change ``(u_k - u_{k-1})' S (u_k - u_{k-1})``.
    terminal_weight : float, matrix or "lqr", default 1.0
        The weight of the error at the end of the horizon: a number times ``Q``, or a
        ``(ny, ny)`` matrix (a Riccati solution makes the MPC the LQR where no bound
        is active). ``"lqr"`` (deep model): the terminal cost is the LQR's on the whole
        state, ``(x_H - x*)' P (x_H - x*)`` with ``P`` the Riccati solution of the model
        linearised at rest at the (final) target under zero input, recomputed with the
        target; near the target the MPC is then the :class:`LQR`, far from it it plans
        on the nonlinear model. With the steady target on (``disturbance_gain > 0``
        and ``steady_target``), ``x*`` is instead the steady state that target
        computes at every step (lags at rest, past inputs at its steady input
        ``u_s``) and ``P`` is the Riccati solution of the model linearised there
        (at ``x*``, ``u_s`` and the disturbance estimate), in deviations from
        ``(x*, u_s)``: the terminal cost vanishes at that steady state.
    handover : float, default 0
        Dual-mode control (deep model): where the state is inside the ellipsoid
        ``(x - x*)' P (x - x*) <= handover * c`` of the LQR at the target (``x*``,
        ``P`` and the gain ``K`` as for ``terminal_weight="lqr"``, with or without
        the steady target), the LQR's law ``u = u_s - K (x - x*)`` (clipped to the
        bounds) is applied instead of solving the MPC; ``c`` is the largest level
        on which that law stays within the bounds, so ``handover=1`` hands over
        where the LQR needs no clipping, larger values sooner. The plan is shifted
        on through LQR steps (``MPCStep.status`` ``"LQR_Handover"``), so the MPC takes
        over again from it if the state leaves the ellipsoid. 0 switches it off.
        The ellipsoid is where the linearised law is unclipped, worked out at each
        step's target and disturbance estimate: it is not an invariant terminal set
        of the nonlinear model (there is no terminal constraint), so the state may
        leave it; values below 1 keep the handover nearer the target. Refused with a
        ``rate_limit``, which the LQR's law does not keep.
    pixel_weight : float, default 0
        Adds ``pixel_weight`` times the mean squared pixel error of the decoded
        predictions against the target images (through the decoder).
    target_features : array_like, optional
        The target as features ``(ny,)`` or a trajectory ``(K, ny)`` (the deep model's
        ``z``, N4SID's PCA scores); excludes ``target`` and the pixel cost.
    disturbance_gain : float in [0, 1], default 0
        Offset-free MPC (deep model only): the model's one-step feature error,
        low-passed with this gain, is added to every predicted step as a constant
        disturbance, so a model that drifts where the real system rests leaves no
        steady-state offset. 0 switches it off.
    steady_target : bool, default True
        With ``disturbance_gain > 0``: measure the input cost from the steady-state
        input that holds the (final) target under the disturbance estimate, recomputed
        at every step, instead of from 0, so that ``R`` leaves no offset either.
    data : IdData or MultiExperiment, optional
        The training data: the default bounds and feature scale.
    solver_options : dict, optional
        Passed to ``casadi.nlpsol`` (e.g. ``{"ipopt.tol": 1e-6}``), or with
        ``method="rti"`` to the QP solver (``casadi.conic`` with ProxQP; a
        ``"proxqp"`` dict adds to its tolerance ``eps_abs=1e-10``, which it may override).
    warm_start : bool, default True
        Start each solve from the previous solution shifted by one step.
    method : {"ipopt", "rti"}, default "ipopt"
        ``"ipopt"``: every step is solved to convergence by IPOPT (exact Hessian,
        tol 1e-8). ``"rti"``: the real-time iteration, ``max_iter`` full
        Gauss-Newton SQP steps per sample from the shifted plan (the cost is a sum
        of squares, so its Gauss-Newton Hessian is positive semidefinite and every
        QP convex); the steady target too. It is exact in one step on a linear model
        with this cost, and on a nonlinear one its fixed point is IPOPT's solution;
        a step that does not converge is applied as it is (that is the scheme), a
        QP that fails falls back as a failed IPOPT solve does. The steps are full
        steps (no line search): they need a start near the solution, which the
        shifted plan gives in closed loop; from a cold start on a strongly
        nonlinear model they need not converge.
    max_iter : int, optional
        IPOPT's iteration limit for the control problem (default 200; reaching it
        is a failed solve), or the Gauss-Newton steps per sample of ``"rti"``
        (default 1; fewer when a step is below 1e-10). With ``"ipopt"`` the steady
        target's own solve keeps its limit of 100 iterations whatever this is; with
        ``"rti"`` it takes the same number of steps.

    Attributes
    ----------
    bounds_ : (ndarray, ndarray)
    Q_, R_, S_ : ndarray
    nx, ny, nu : int
        Sizes of the state, the features and the inputs.
    steps_ : list of MPCStep
        Every solve since ``reset``.

    Raises
    ------
    DataError
        A model without inputs, a target of the wrong shape.
    TypeError
        ``bounds`` not a pair of numbers.
    ValueError
        A horizon < 1, bounds inverted or excluding 0, bad weights.

    Notes
    -----
    The deep model's state is filled at the first frame as if the system had rested
    there (every lag the first frame's features, past inputs zero). N4SID's Kalman
    filter starts from the zero state.
    """

    def __init__(self, model, target=None, horizon=10, *, bounds=None, rate_limit=None, Q=None, R=1e-3, S=0.0,
                 terminal_weight=1.0, handover=0.0, pixel_weight=0.0, target_features=None, disturbance_gain=0.0,
                 steady_target=True, data=None, solver_options=None, warm_start=True, method="ipopt", max_iter=None):
        self.model = _check_pixel_model(model)
        self.pm_ = pm = PixelModel(model)
        self.nu, self.frame_shape = pm.nu, pm.frame_shape
        data = _training_record(data)
        if disturbance_gain and not _is_deep(model):
            raise ValueError(f"disturbance_gain must be 0 for N4SID (its Kalman filter does the work), "
                             f"got {disturbance_gain!r}")
        if Q is None:
            Q = pm.feature_weight(data)
        self._setup_mpc(pm.f, pm.h, pm.nx, pm.ny, horizon, bounds, rate_limit, Q, R, S, terminal_weight, data,
                        pm.decoder, pixel_weight, solver_options, warm_start,
                        lqr_terminal=None if _is_deep(model) else "deep model only", method=method,
                        max_iter=max_iter, handover=handover)
        self._h_num = pm.h
        self._setup_disturbance(disturbance_gain, getattr(pm, "predict_z", None), pm.ny, steady_target)
        self.set_target(target, target_features)
        self.reset()

    def set_target(self, target=None, target_features=None):
        """Set the target: images (encoded) or features.

        Parameters
        ----------
        target : array_like, optional
            An image ``frame_shape`` or a trajectory ``(K,) + frame_shape``.
        target_features : array_like, optional
            ``(ny,)`` or ``(K, ny)``.

        Raises
        ------
        DataError
            Wrong shapes, non-finite values, neither or both given, or
            ``target_features`` with a pixel cost.
        """
        if (target is None) == (target_features is None):
            raise DataError("give the target as an image (target) or as features (target_features), exactly one")
        if target is not None:
            imgs = self.pm_.check_frames(target, "target")
            self.target_ = self.pm_.features(imgs)
            self.target_pixels_ = imgs.reshape(len(imgs), -1) if self.problem_.npx else None
        else:
            if self.problem_.npx:
                raise DataError("a pixel cost (pixel_weight > 0) needs the target as images, not target_features")
            z = np.asarray(target_features, dtype=float)
            if z.shape == (self.ny,):
                z = z[None]
            if z.ndim != 2 or z.shape[1] != self.ny or len(z) < 1 or not np.all(np.isfinite(z)):
                raise DataError(f"target_features must have shape ({self.ny},) or (K, {self.ny}) and be finite, "
                                f"got shape {np.shape(target_features)}")
            self.target_, self.target_pixels_ = z, None
        if self.problem_.state_terminal or self.handover:
            # at rest at the (final) target under zero input; with the steady target on,
            # every step replaces it with the steady state that target computes
            u0 = np.zeros(self.nu)
            self._set_terminal(self._rest_state(np.tile(self.target_[-1], self.pm_.order), u0), u0, 0.0)

    def _rest_state(self, x, u):
        """The lags at rest: every feature lag ``x``'s newest, every past input ``u``."""
        n = self.pm_.order
        return np.r_[np.tile(x[:self.ny], n), np.tile(u, n - 1)]

    def _reset_observer(self):
        self._x = None  # the state (deep: lags) or the predicted Kalman state

    def _observe(self, frame, info):
        frame = np.asarray(frame, dtype=float)
        if frame.shape != self.frame_shape:
            raise DataError(f"observation must be a frame of shape {self.frame_shape}, got {frame.shape}")
        y = self.pm_.features(frame[None])[0]
        if _is_deep(self.model):
            n, m = self.pm_.order, self.ny
            if self._x is None:
                self._x = np.r_[np.tile(y, n), np.zeros((n - 1) * self.nu)]
            else:
                self._x[:m] = y
                self._estimate_disturbance(y)
            return self._x.copy()
        mdl = self.model
        if self._x is None:
            self._x = np.zeros(self.nx)
        self._innovation = y - mdl.C_ @ self._x
        return self._x + mdl.Kf_ @ self._innovation  # filtered x(t|t)

    def _advance_observer(self, u):
        if _is_deep(self.model):
            n, m, nu = self.pm_.order, self.ny, self.nu
            self._predict_measured(self._x, u)
            # shift the lags: z_t becomes z_{t-1}, u_t the newest past input; z_{t+1} comes with the next frame
            self._x = np.concatenate([self._x[:m], *_shift_lags(self._x, u, n, m, nu)])
        else:
            mdl = self.model
            self._x = mdl.A_ @ self._x + mdl.B_ @ u + mdl.K_ @ self._innovation


class StateMPC(Controller):
    """MPC on a known model with a measured state (an oracle with the plant's true state).

    Parameters
    ----------
    dynamics : casadi.Function
        ``(x, u) -> x_next``.
    output : casadi.Function
        ``x -> y``, the quantity the target refers to.
    target : array_like
        ``(ny,)`` or a trajectory ``(K, ny)``.
    horizon : int, default 10
        Prediction horizon ``H`` in samples.
    bounds : (lo, hi)
        Input bounds; they must contain 0.
    rate_limit : float or array_like, optional
        As in :class:`MPC`.
    Q : float, vector or matrix, default 1.0
        Weight of the output error (the identity by default).
    R, S : float, vector or matrix
        As in :class:`MPC`.
    terminal_weight : float, matrix or "lqr", default 1.0
        As in :class:`MPC`; ``"lqr"`` needs the steady target (``disturbance_gain > 0``
        and ``steady_target``): ``(x_H - x_s)' P (x_H - x_s)`` with ``(x_s, u_s)`` the
        steady state of every step and ``P`` the Riccati solution of the dynamics
        linearised there.
    handover : float, default 0
        As in :class:`MPC`; like ``"lqr"`` it needs the steady target.
    state : callable, optional
        ``state(observation, info) -> x``; default ``info["state"]``.
    disturbance_gain : float in [0, 1], default 0
        Offset-free MPC: the one-step error of the model's state prediction,
        low-passed with this gain, is added to every predicted step as a constant
        state disturbance (the model becomes ``f(x, u) + d``). 0 switches it off.
    steady_target : bool, default True
        As in :class:`MPC`.
    solver_options : dict, optional
        As in :class:`MPC`.
    warm_start : bool, default True
        As in :class:`MPC`.
    method : {"ipopt", "rti"}, default "ipopt"
        As in :class:`MPC`.
    max_iter : int, optional
        As in :class:`MPC`.

    Raises
    ------
    ValueError
        Bad sizes, horizon, bounds or weights.
    """

    def __init__(self, dynamics, output, target, horizon=10, *, bounds, rate_limit=None, Q=1.0, R=1e-3, S=0.0,
                 terminal_weight=1.0, handover=0.0, state=None, disturbance_gain=0.0, steady_target=True,
                 solver_options=None, warm_start=True, method="ipopt", max_iter=None):
        for f, name in ((dynamics, "dynamics"), (output, "output")):
            if not isinstance(f, ca.Function):
                raise TypeError(f"{name} must be a casadi.Function, got {type(f).__name__}")
        if dynamics.n_in() != 2 or dynamics.n_out() != 1 or output.n_in() != 1:
            raise ValueError("dynamics must map (x, u) -> x_next and output x -> y")
        nx, self.nu = dynamics.size1_in(0), dynamics.size1_in(1)
        if dynamics.size1_out(0) != nx or output.size1_in(0) != nx:
            raise ValueError(f"dynamics must return a state of size {nx} and output take one")
        if self.nu == 0:
            raise DataError("dynamics has no inputs: there is nothing to control")
        ny = output.size1_out(0)
        self.state = state if state is not None else (lambda obs, info: info["state"])
        f = dynamics
        if disturbance_gain:
            x, u, d = ca.MX.sym("x", nx), ca.MX.sym("u", self.nu), ca.MX.sym("d", nx)
            f = ca.Function("disturbed", [x, u, d], [dynamics(x, u) + d], ["x", "u", "d"], ["x_next"])
        needs = None if disturbance_gain and steady_target else \
            "with disturbance_gain > 0 and steady_target, whose steady state it is built at"
        self._setup_mpc(f, output, nx, ny, horizon, bounds, rate_limit, Q, R, S, terminal_weight, None,
                        solver_options=solver_options, warm_start=warm_start, lqr_terminal=needs,
                        method=method, max_iter=max_iter, handover=handover)
        self._h_num = output
        self._setup_disturbance(disturbance_gain, dynamics, nx, steady_target)
        r = np.asarray(target, dtype=float)
        r = r[None] if r.shape == (ny,) else r
        if r.ndim != 2 or r.shape[1] != ny or not np.all(np.isfinite(r)):
            raise DataError(f"target must have shape ({ny},) or (K, {ny}), got shape {np.shape(target)}")
        self.target_, self.target_pixels_ = r, None
        self.reset()

    def _observe(self, observation, info):
        x = np.asarray(self.state(observation, info), dtype=float).ravel()
        if x.size != self.nx:
            raise DataError(f"the state must have {self.nx} values, got {x.size}")
        self._estimate_disturbance(x)
        self._x = x
        return x

    def _advance_observer(self, u):
        self._predict_measured(self._x, u)


class LQR(Controller):
    """Discrete LQR (``control.dlqr``) on the deep model linearised at a target frame.

    The NARX predictor is linearised (:meth:`~sysid_deep.DeepDynamicalModel.linearize`)
    where the system rests at the target with zero input; the state is the stacked
    lags, estimated from the frames as :class:`MPC` does, and the law is
    ``u = -K (x - x*)``, clipped to the bounds.

    Parameters
    ----------
    model : DeepDynamicalModel
        Fitted on frames with inputs.
    target : array_like
        The target image.
    Q : float, vector or matrix, optional
        Weight of the feature error (default as in :class:`MPC`).
    R : float, vector or matrix, default 1e-3
        Weight of ``u' R u``.
    bounds : (lo, hi), optional
        Clipping of the input (default: the range of the inputs in ``data``).
    data : IdData or MultiExperiment, optional
        The training data: the default bounds and feature scale.

    Attributes
    ----------
    K_ : ndarray, shape (nu, nx)
        The gain.
    ss_ : control.StateSpace
        The linearised model.
    poles_ : ndarray
        Closed-loop poles of the linearised model.

    Raises
    ------
    DataError
        A model without inputs, a target of the wrong shape.
    """

    def __init__(self, model, target, *, Q=None, R=1e-3, bounds=None, data=None):
        import control

        if not _is_deep(model):
            raise TypeError(f"model must be a fitted DeepDynamicalModel, got {type(model).__name__}")
        self.model = _check_pixel_model(model)
        self.pm_ = pm = PixelModel(model)
        self.nu, self.frame_shape, self.nx, self.ny = pm.nu, pm.frame_shape, pm.nx, pm.ny
        data = _training_record(data)
        self.bounds_ = _check_bounds(bounds, self.nu, data)
        img = pm.check_frames(target, "target")
        if len(img) != 1:
            raise DataError(f"target must be one image of shape {self.frame_shape} for the LQR, got {len(img)}")
        z = pm.features(img)[0]
        Qz = _check_weight(pm.feature_weight(data) if Q is None else Q, self.ny, "Q")
        self.R_ = _check_weight(R, self.nu, "R")
        self.ss_ = ss = model.linearize(z, u0=np.zeros(self.nu))
        C = np.asarray(ss.C)
        self.K_, _, self.poles_ = control.dlqr(ss.A, ss.B, C.T @ Qz @ C, self.R_)
        n = pm.order
        self.x_target_ = np.r_[np.tile(z, n), np.zeros((n - 1) * self.nu)]
        self.reset()

    _reset_observer = MPC._reset_observer
    _observe = MPC._observe
    _advance_observer = MPC._advance_observer

    def _act(self, x):
        u = -np.asarray(self.K_) @ (x - self.x_target_)
        return np.clip(u, *self.bounds_)


# -- oracles for the plants ----------------------------------------------------------------
def pendulum_oracle(plant, target_angle, start_angle, horizon=10, *, bounds=None, **options):
    """:class:`StateMPC` on the true ``(theta, omega)`` model of a :class:`~sysid_deep.plants.PendulumPlant`.

    Parameters
    ----------
    plant : PendulumPlant
        The plant whose dynamics are used.
    target_angle : float
        Radians; the reference is the branch nearest ``start_angle`` (the short way).
    start_angle : float
        The arm's angle at the start, radians.
    horizon : int, default 10
        Prediction horizon in samples.
    bounds : (lo, hi), optional
        Default the plant's action space.
    **options
        Further settings of :class:`StateMPC` (``Q`` weighs the angle error in rad^2).

    Returns
    -------
    StateMPC
        The oracle controller.
    """
    from .readout import wrap_angle

    A, B = plant.A, plant.B
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    f = ca.Function("pendulum_zoh", [x, u], [ca.mtimes(ca.DM(A), x) + ca.DM(B) * u], ["x", "u"], ["x_next"])
    h = ca.Function("angle", [x], [x[0]], ["x"], ["theta"])
    ref = float(start_angle) + float(wrap_angle(float(target_angle) - float(start_angle)))
    if bounds is None:
        bounds = (plant.action_space.low, plant.action_space.high)
    return StateMPC(f, h, [ref], horizon, bounds=bounds, **options)


def gym_pendulum_oracle(plant, horizon=30, *, Q=(1.0, 1.0, 0.0), R=1e-3, **options):
    """NMPC on Gymnasium's own Pendulum-v1 equations, for a :class:`~sysid_deep.plants.GymPendulumPlant`.

    The output is ``(cos theta, sin theta, theta_dot)`` with target ``(1, 0, 0)``
    (upright at rest); Gymnasium's speed clip at 8 rad/s is left out (a swing-up
    with ``|u| <= 2`` stays below it).

    Parameters
    ----------
    plant : GymPendulumPlant
        The plant whose environment's constants are used.
    horizon : int, default 30
        Prediction horizon in samples.
    Q : sequence of float, default ``(1, 1, 0)``
        Weights of the output ``(cos theta, sin theta, theta_dot)``.
    R : float, default 1e-3
        Weight of the input.
    **options
        Further settings of :class:`StateMPC`.

    Returns
    -------
    StateMPC
        The oracle controller.
    """
    env = plant.env
    g, m, l, dt = env.g, env.m, env.l, env.dt
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    thdot = x[1] + (3 * g / (2 * l) * ca.sin(x[0]) + 3.0 / (m * l**2) * u) * dt
    f = ca.Function("gym_pendulum", [x, u], [ca.vertcat(x[0] + thdot * dt, thdot)], ["x", "u"], ["x_next"])
    h = ca.Function("upright", [x], [ca.vertcat(ca.cos(x[0]), ca.sin(x[0]), x[1])], ["x"], ["y"])
    bounds = options.pop("bounds", (plant.action_space.low, plant.action_space.high))
    return StateMPC(f, h, [1.0, 0.0, 0.0], horizon, bounds=bounds, Q=Q, R=R, **options)
