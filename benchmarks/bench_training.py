"""Training speed of the deep dynamical model: objective+gradient and time to a fixed quality.

In one run, on the same data (the paper's pendulum: 400 frames of 51 x 51 pixels,
torque input; validation on a second record) and from the same initialisation
(the model's own PCA pre-training and NARX initialisation, taken from
``DeepDynamicalModel(max_iter=0).fit``), this script prints:

1. the time of one evaluation of the joint objective ``V_R + V_P`` and its gradient
   (3444 parameters) by our ``NumpyFunction`` path, the raw CasADi Function (DM in
   and out), a hand-written numpy back-propagation (``_reference_numpy.py``) and
   PyTorch autograd in fp32 and fp64 (``_reference_torch.py``), after checking that
   all of them agree with our objective and gradient;
2. the time to reach a fixed validation quality -- the FIT_1 and FIT_8 of the
   default ``identify(train, method="joint", validation_data=val, random_state=0)``
   minus ``--margin`` -- for ``solver="bfgs"``, ``solver="ipopt"`` and
   ``torch.optim.LBFGS`` (strong Wolfe line search) from the same initialisation;
3. the time of ``solver="ipopt"`` and ``solver="bfgs"`` (and torch) to the same
   training objective.

Quality checks (FIT_1 and FIT_8 on the validation record, every 10 iterations) run
with the clock stopped; the validation monitoring ``identify`` itself does (the
validation cost and V_P every 10 iterations) is timed, as it is part of training.
Everything runs on one BLAS thread (and ``torch.set_num_threads(1)``). Prints
figures; asserts only the agreement of the objectives.

Run with ``python benchmarks/bench_training.py`` (``--help`` for options). torch is
optional (the ``bench`` extra); without it the torch rows are skipped.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.optimize  # noqa: E402, F401  (load scipy's BLAS before pinning threads)
import sklearn  # noqa: E402, F401
from threadpoolctl import threadpool_limits  # noqa: E402

import sysid_deep as sd  # noqa: E402

from sysid_deep.objectives import CostGraph  # noqa: E402
from sysid_deep.optimizers import Problem, minimize  # noqa: E402

from _machine import machine  # noqa: E402
from _reference_numpy import JointObjective  # noqa: E402

try:
    import torch
except ImportError:  # pragma: no cover - torch is optional
    torch = None
else:
    torch.set_num_threads(1)
    from _reference_torch import TorchJointObjective

_LIMITS = threadpool_limits(limits=1)

HORIZONS = (1, 8)


# -- data ---------------------------------------------------------------------------
def load_data(n_frames, seed_train, seed_val):
    from sysid_deep.experiments import pendulum

    return "pendulum", pendulum(n_frames=n_frames, seed=seed_train), pendulum(n_frames=n_frames, seed=seed_val)


# -- timing helpers -----------------------------------------------------------------
class Clock:
    """Wall and process-CPU clocks that can be paused (quality checks are not training time).

    Everything here runs in one thread (one BLAS thread, ``torch.set_num_threads(1)``,
    CPU autograd in the calling thread), so CPU time is the time the work took, and is
    robust to other processes on a shared machine; wall time is what a user waits.
    """

    def __init__(self):
        self.t0 = self.c0 = None
        self.paused = self.cpaused = 0.0
        self._p = self._cp = None

    def start(self):
        self.t0, self.c0 = time.perf_counter(), time.process_time()
        self.paused = self.cpaused = 0.0
        self._p = self._cp = None
        return self

    def pause(self):
        self._p, self._cp = time.perf_counter(), time.process_time()

    def resume(self):
        self.paused += time.perf_counter() - self._p
        self.cpaused += time.process_time() - self._cp
        self._p = self._cp = None

    def __call__(self):
        now = self._p if self._p is not None else time.perf_counter()
        return now - self.t0 - self.paused

    def cpu(self):
        now = self._cp if self._cp is not None else time.process_time()
        return now - self.c0 - self.cpaused

    def both(self):
        return self(), self.cpu()


def time_calls(fns, number, rounds):
    """Interleaved timing: per round, ``number`` calls of each function in turn.

    Returns ``{name: (median wall ms, median thread-CPU ms)}`` over the rounds.
    """
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(rounds):
        for k, fn in fns.items():
            c0, t0 = time.thread_time(), time.perf_counter()
            for _ in range(number):
                fn()
            t1, c1 = time.perf_counter(), time.thread_time()
            wall[k].append((t1 - t0) / number * 1e3)
            cpu[k].append((c1 - c0) / number * 1e3)
    return {k: (statistics.median(wall[k]), statistics.median(cpu[k])) for k in fns}


# -- the problem ----------------------------------------------------------------------
class Setup:
    """Data, initial parameters and graphs, from DeepDynamicalModel's own code path."""

    def __init__(self, train, val, random_state=0):
        self.random_state = random_state
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.model = sd.DeepDynamicalModel(max_iter=0, random_state=random_state, verbose=0).fit(
                train, validation_data=val)
        self.t_fit0 = time.perf_counter() - t0
        m = self.model
        self.net, self.M = m.net_, m.n_outputs_
        self.w0 = m.params_.copy()
        self.X, self.U, self.r = m._to_features(train), m._scale_u(train.u), m._residual(train)
        self.Xv, self.Uv_raw, self.rv = m._to_features(val), val.u, m._residual(val)
        self.Uv = m._scale_u(val.u)
        self.k = int(m.loss_horizon)
        t0 = time.perf_counter()
        # the training and validation objectives exactly as DeepDynamicalModel builds them
        self.g = m._graph(self.X, self.U, self.r, m.stages_[0])
        self.gv = m._graph(self.Xv, self.Uv, self.rv, m.stages_[0])
        self.t_graphs = time.perf_counter() - t0
        # the paper's joint objective (one-step V_P)
        self.g1 = CostGraph(self.net, self.X, self.U, self.r, self.M, "joint", loss_horizon=1)
        self.val = val
        self.t0 = max(m.first_defined(p) for p in HORIZONS)

    def quality(self, x):
        """(FIT_1, FIT_8) on the validation record, as ``sysid_deep.compare`` scores them.

        Computed on PCA scores plus the truncation residual (exact: the PCA basis is
        orthonormal), with the model's own predictor.
        """
        m = self.model
        m.params_ = np.asarray(x, dtype=float).ravel()
        t0 = self.t0
        out = []
        for p in HORIZONS:
            Xh = m._predict_features(self.Xv, self.Uv_raw, p)
            e = self.Xv[t0:] - Xh[t0:]
            sse = float(np.vdot(e, e)) + float(self.rv[t0:].sum())
            out.append(100.0 * (1.0 - np.sqrt(sse / (e.shape[0] * self.M))))
        return tuple(out)

    def validation_monitor(self):
        """What DeepDynamicalModel hands minimize() as its validation callback."""
        vfun = self.gv.evaluator("cost_terms")

        def validation(x):
            J, vp = vfun(x)
            return float(J.ravel()[0]), float(vp.ravel()[0])

        return validation


class _Reached(KeyboardInterrupt):
    """Raised from a quality check to stop a solver (minimize() treats it as Ctrl-C)."""


class LoggedProblem(Problem):
    """A Problem that records (time, cost) of every evaluation."""

    def __init__(self, *args, clock, **kwargs):
        super().__init__(*args, **kwargs)
        self.clock = clock
        self.log = []

    def fun_grad(self, x):
        J, g = super().fun_grad(x)
        self.log.append((*self.clock.both(), J))
        return J, g


def first_time(log, level, cpu=False):
    """First logged (wall or CPU) time at which the cost is at most ``level`` (None if never)."""
    for t, c, J in log:
        if J <= level:
            return c if cpu else t
    return None


# -- 1. objective + gradient --------------------------------------------------------------
def bench_eval(S, number, rounds):
    print("\n## Objective and gradient\n")
    objectives = [(1, S.g1)] + ([(S.k, S.g)] if S.k != 1 else [])
    out = {}
    for k, g in objectives:
        out[k] = _bench_eval_one(S, g, k, number, rounds)
    return out


def _bench_eval_one(S, g, k, number, rounds):
    w0 = S.w0
    nf = g.evaluator("cost_grad")  # what training calls: the compiled graph fed the record
    ref = JointObjective(S.net, S.X, S.U, S.r, S.M, loss_horizon=k)
    wdm = ca.DM(w0)
    rng = np.random.default_rng(1)
    points = [w0, w0 + 0.05 * rng.standard_normal(w0.size)]
    what = "the paper's V_R + V_P (one-step)" if k == 1 else f"V_R + V_P over 1..{k}-step rollouts (loss_horizon={k})"
    default = " -- DeepDynamicalModel's default" if k == S.k else ""
    print(f"### {what}{default}\n")
    print(f"{S.X.shape[0]} frames, {S.X.shape[1]} PCA scores, {S.net.n_params} parameters")
    print("agreement with our NumpyFunction (max |dJ|, max |d grad| / max |grad|) at w0 and at w0 + noise:")

    def agree(name, fg, tol):
        worst = 0.0
        for x in points:
            J0, g0 = nf(x)
            J, gr = fg(x)
            dJ = abs(float(np.ravel(J)[0]) - float(J0[0, 0]))
            dg = float(np.max(np.abs(np.ravel(gr) - g0.ravel())) / np.max(np.abs(g0)))
            worst = max(worst, dJ, dg)
            print(f"  {name:28s} |dJ| {dJ:.1e}   grad {dg:.1e}")
        if tol is not None and worst > tol:
            raise AssertionError(f"{name} disagrees with the objective: {worst:.3g} > {tol:g}")

    agree("CasADi Function (DM)", lambda x: tuple(np.array(v) for v in g.cost_grad(ca.DM(x))), 1e-10)
    agree("hand-written numpy", ref, 1e-10)
    fns = {
        "ours: NumpyFunction": lambda: nf(w0),
        "CasADi Function (DM in/out)": lambda: g.cost_grad(wdm),
        "hand-written numpy": lambda: ref(w0),
    }
    if torch is not None:
        for dt, label in ((torch.float32, "PyTorch fp32"), (torch.float64, "PyTorch fp64")):
            obj = TorchJointObjective(S.net, S.X, S.U, S.r, S.M, loss_horizon=k, dtype=dt)
            agree(label, obj.fun_grad, 1e-10 if dt == torch.float64 else None)
            p = obj.parameters(w0)

            def step(obj=obj, p=p):
                p.grad = None
                obj.cost(p).backward()

            fns[label] = step
    res = time_calls(fns, number, rounds)
    base_w, base_c = res["ours: NumpyFunction"]
    print(f"\nmedian of {rounds} interleaved rounds of {number} calls (wall; thread CPU in brackets):")
    print(f"{'implementation':30s} {'ms / eval':>10s} {'(CPU)':>8s} {'vs ours':>8s} {'(CPU)':>7s}")
    for name, (tw, tc) in res.items():
        print(f"{name:30s} {tw:10.3f} {tc:8.3f} {tw / base_w:7.2f}x {tc / base_c:6.2f}x")
    hw, hc = res["hand-written numpy"]
    print(f"  ours / hand-written numpy: {base_w / hw:.2f} wall, {base_c / hc:.2f} CPU (target <= 1.5)")
    if torch is not None:
        for lab in ("PyTorch fp64", "PyTorch fp32"):
            tw, tc = res[lab]
            print(f"  {lab} / ours: {tw / base_w:.2f} wall, {tc / base_c:.2f} CPU"
                  + (" (target >= 2)" if lab.endswith("64") else ""))
    print()
    return res


# -- 2. time to a fixed validation quality ----------------------------------------------------
def run_ours(S, solver, targets, max_iter, check_every=10, memory=20, stop=True):
    """minimize() as DeepDynamicalModel calls it, stopped when the quality is reached."""
    clock = Clock()
    state = {"reached": None, "checks": 0, "best": (-np.inf, -np.inf)}
    monitor = S.validation_monitor()

    def validation(x):
        out = monitor(x)
        if state["reached"] is None:
            clock.pause()
            q = S.quality(x)
            state["checks"] += 1
            state["best"] = max(state["best"], q)
            hit = q[0] >= targets[0] and q[1] >= targets[1]
            if hit:
                state["reached"] = (*clock.both(), q)
            clock.resume()
            if hit and stop:
                raise _Reached
        return out

    t0 = time.perf_counter()
    problem = LoggedProblem(*(S.g.evaluator(f) for f in ("cost", "cost_grad_terms", "terms")), validation, clock=clock)
    t_build = time.perf_counter() - t0  # compiling the graphs: setup, reported separately
    clock.start()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = minimize(problem, S.w0, solver, max_iter=max_iter, tol=1e-10, verbose=0, patience=500,
                           record_every=check_every, memory=memory)
        except _Reached:  # raised again by minimize's final validation
            res = None
    total = clock.both()
    nit = res.nit if res is not None else np.nan
    return {"reached": state["reached"], "total": total, "nit": nit, "nfev": problem.nfev, "log": problem.log,
            "build": t_build, "best": state["best"]}


def run_torch(S, targets, max_iter, dtype, check_every=10, history=20, stop=True):
    """torch.optim.LBFGS (strong Wolfe) from the same initialisation, checked every 10 iterations."""
    obj = TorchJointObjective(S.net, S.X, S.U, S.r, S.M, loss_horizon=S.k, dtype=dtype)
    p = obj.parameters(S.w0)
    opt = torch.optim.LBFGS([p], lr=1.0, max_iter=check_every, max_eval=25 * check_every, tolerance_grad=1e-12,
                            tolerance_change=1e-14, history_size=history, line_search_fn="strong_wolfe")
    clock = Clock()
    log = []
    state = {"first": False, "nfev": 0}

    def closure():
        # step() starts by re-evaluating the current point, which an uninterrupted run
        # would not need: chunking is ours (to check the quality), so that call is untimed
        redundant = state["first"]
        if redundant:
            clock.pause()
        opt.zero_grad()
        J = obj.cost(p)
        J.backward()
        if redundant:
            clock.resume()
            state["first"] = False
        else:
            state["nfev"] += 1
            log.append((*clock.both(), float(J.detach())))
        return J

    reached, best = None, (-np.inf, -np.inf)
    clock.start()
    n_chunks = max_iter // check_every
    for chunk in range(n_chunks):
        state["first"] = chunk > 0
        opt.step(closure)
        clock.pause()
        x = p.detach().numpy().astype(np.float64)
        q = S.quality(x) if np.all(np.isfinite(x)) else (-np.inf, -np.inf)
        best = max(best, q)
        hit = reached is None and q[0] >= targets[0] and q[1] >= targets[1]
        if hit:
            reached = (*clock.both(), q)
        clock.resume()
        if (hit and stop) or not np.isfinite(log[-1][2]):
            break
    total = clock.both()
    return {"reached": reached, "total": total, "nit": opt.state[p].get("n_iter", 0), "nfev": state["nfev"],
            "log": log, "best": best}


def lean_lbfgs(fg, x0, memory=10, max_iter=3000, callback=None, ftol=1e-10):
    """A minimal numpy L-BFGS: compact form (Byrd, Nocedal and Schnabel 1994), MINPACK line search.

    Not part of the library: a what-if for ``optimizers.py`` (``--what-if``), to
    measure how much of an iteration scipy's L-BFGS-B driver costs on top of the
    objective. The inverse-Hessian product ``H g = gamma g + S p - gamma Y t`` takes
    four BLAS-2 products on the stacked memory ``[S; Y]`` per iteration; the line
    search is scipy's DCSRCH with L-BFGS-B's constants (ftol 1e-3, gtol 0.9, xtol 0.1)
    and the same first step ``1 / ||g||``, so the iterates are those of L-BFGS-B
    without bounds (up to rounding).
    """
    from scipy.optimize._linesearch import DCSRCH

    x = np.array(x0, dtype=float)
    n, m = x.size, int(memory)
    f, g = fg(x)
    W = np.zeros((2 * m, n))  # rows 0..m-1: s_i, rows m..2m-1: y_i, circular
    SY = np.zeros((m, m))  # SY[i, j] = s_i . y_j (circular indices)
    YY = np.zeros((m, m))
    order = []  # circular slots, oldest first
    search = DCSRCH(None, None, 1e-3, 0.9, 0.1, 0.0, 1e10)
    for it in range(max_iter):
        k = len(order)
        if k:
            o = np.array(order)
            newest = order[-1]
            gamma = SY[newest, newest] / YY[newest, newest]
            ab = W @ g
            a, b = ab[:m][o], ab[m:][o]
            sy = SY[o][:, o]
            R = np.triu(sy)
            t = np.linalg.solve(R, a)
            p = np.linalg.solve(R.T, sy.diagonal() * t + gamma * (YY[o][:, o] @ t) - gamma * b)
            coef = np.zeros(2 * m)
            coef[o] = p
            coef[m + o] = -gamma * t
            d = -(gamma * g + coef @ W)
        else:
            d = -g / np.linalg.norm(g)
        gd = float(np.dot(g, d))
        if gd >= 0:  # not a descent direction: forget the memory
            order = []
            d = -g / np.linalg.norm(g)
            gd = float(np.dot(g, d))
        cache = {}

        def at(alpha):
            if alpha not in cache:
                cache[alpha] = fg(x + alpha * d)
            return cache[alpha]

        search.phi = lambda al: at(al)[0]
        search.derphi = lambda al: float(np.dot(at(al)[1], d))
        stp, f1, _, task = search(1.0, phi0=f, derphi0=gd, maxiter=20)
        if stp is None or not np.isfinite(f1):
            return x, f, it, "line search failed"
        f1, g1 = at(stp)
        s_ = stp * d
        y_ = g1 - g
        sy_ = float(np.dot(s_, y_))
        if sy_ > 1e-10 * float(np.dot(y_, y_)):
            slot = order.pop(0) if len(order) == m else len(order)
            W[slot], W[m + slot] = s_, y_
            Wy = W @ y_
            SY[:, slot] = Wy[:m]  # s_i . y_new
            SY[slot, :] = W[m:] @ s_  # s_new . y_j
            SY[slot, slot] = sy_
            YY[:, slot] = YY[slot, :] = Wy[m:]
            order.append(slot)
        x = x + s_
        done = (f - f1) <= ftol * max(abs(f), abs(f1), 1.0)
        f, g = f1, g1
        if callback is not None and callback(x, f):
            return x, f, it + 1, "stopped"
        if done:
            return x, f, it + 1, "converged"
    return x, f, max_iter, "max_iter"


def run_lean(S, targets, max_iter, memory=10, check_every=10, stop=True):
    """lean_lbfgs with the same objective, history terms and validation monitor as minimize()."""
    clock = Clock()
    problem = LoggedProblem(*(S.g.evaluator(f) for f in ("cost", "cost_grad", "terms")), S.validation_monitor(),
                            clock=clock)
    state = {"reached": None, "best": (-np.inf, -np.inf), "it": 0}

    def callback(x, f):
        state["it"] += 1
        if state["it"] % check_every and state["it"] != 1:
            return False
        problem.terms(x)
        problem.validation(x)
        clock.pause()
        q = S.quality(x)
        state["best"] = max(state["best"], q)
        hit = state["reached"] is None and q[0] >= targets[0] and q[1] >= targets[1]
        if hit:
            state["reached"] = (*clock.both(), q)
        clock.resume()
        return hit and stop

    clock.start()
    _, _, nit, _ = lean_lbfgs(problem.fun_grad, S.w0, memory=memory, max_iter=max_iter, callback=callback)
    return {"reached": state["reached"], "total": clock.both(), "nit": nit, "nfev": problem.nfev, "log": problem.log,
            "best": state["best"]}


def fmt_reached(r):
    """'wall (CPU)  FIT_1  FIT_8' of the first check that met the target."""
    if r["reached"] is None:
        b = r["best"]
        return (f"{'not reached':>15s}  (best FIT_1 {b[0]:.2f}, FIT_8 {b[1]:.2f} in "
                f"{r['total'][0]:.2f} s ({r['total'][1]:.2f}))")
    t, c, q = r["reached"]
    return f"{t:7.2f} ({c:5.2f})  FIT_1 {q[0]:.2f}  FIT_8 {q[1]:.2f}"


def reference_quality(S, train, val, margin):
    """The default identify() from the same initialisation, and the target derived from it."""
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # the fixed budget of 3000 iterations (patience 500), not the stopping rule: the
        # target is the quality of the long run
        ref = sd.identify(train, method="joint", validation_data=val, random_state=S.random_state, verbose=0,
                          plateau_tol=None)
    t_identify = time.perf_counter() - t0
    cmp = sd.compare(val, ref, horizons=HORIZONS)
    Q = tuple(float(v) for v in cmp.fit[cmp.names[0]])
    q_check = S.quality(ref.params_)
    if max(abs(a - b) for a, b in zip(Q, q_check)) > 1e-8:
        raise AssertionError(f"quality in score space {q_check} differs from compare() {Q}")
    return ref, t_identify, Q, (Q[0] - margin, Q[1] - margin)


def quality_runs(S, targets, args, what_if):
    runs = {"ours bfgs": run_ours(S, "bfgs", targets, args.max_iter)}
    if what_if:
        runs["what-if: bfgs m=10"] = run_ours(S, "bfgs", targets, args.max_iter, memory=10)
        runs["what-if: numpy LBFGS m=20"] = run_lean(S, targets, args.max_iter, memory=20)
    if not args.no_ipopt:
        runs["ours ipopt"] = run_ours(S, "ipopt", targets, args.ipopt_max_iter)
    if torch is not None:
        for h in args.histories:
            runs[f"torch LBFGS fp64 h={h}"] = run_torch(S, targets, args.max_iter, torch.float64, history=h)
        if args.torch_fp32:
            runs["torch LBFGS fp32 h=20"] = run_torch(S, targets, args.max_iter, torch.float32)
    return runs


def bench_quality(S, train, val, args):
    print("\n## Training to a fixed quality\n")
    c0 = time.process_time()
    ref, t_identify, Q, targets = reference_quality(S, train, val, args.margin)
    c_identify = time.process_time() - c0
    tr = ref.training_result_
    print(f"default identify(train, 'joint', validation_data=val, random_state={S.random_state}): "
          f"{t_identify:.2f} s wall, {c_identify:.2f} s CPU ({tr.nit} iterations, {tr.nfev} evaluations, "
          f"stopped early: {tr.stopped_early}); its setup (fit with max_iter=0): {S.t_fit0:.2f} s")
    print(f"  validation FIT_1 {Q[0]:.2f}  FIT_8 {Q[1]:.2f}  (training objective {tr.fun:.4f})")
    print(f"  target: FIT_1 >= {targets[0]:.2f} and FIT_8 >= {targets[1]:.2f} (margin {args.margin})")
    runs = quality_runs(S, targets, args, args.what_if)
    print("\ntime to the target from the same initialisation (quality checked every 10 iterations, untimed):")
    print(f"{'solver':28s} {'wall (CPU) s':>15s}")
    print("(ours bfgs/ipopt: minimize(), as identify() runs it; m / h: L-BFGS memory / torch history_size)")
    for k, r in runs.items():
        print(f"{k:28s} {fmt_reached(r)}   [{r['nit']} it, {r['nfev']} evals, "
              f"{r['total'][0] / max(r['nit'], 1) * 1e3:.2f} ({r['total'][1] / max(r['nit'], 1) * 1e3:.2f}) ms/it]")
    ours = runs["ours bfgs"]
    if ours["reached"] is not None:
        t_ours, c_ours = ours["reached"][:2]
        e2e = S.t_fit0 + S.t_graphs + t_ours
        print(f"  end to end (setup {S.t_fit0:.2f} s + graphs {S.t_graphs:.2f} s + training {t_ours:.2f} s): "
              f"{e2e:.2f} s (target <= 5 s); the whole default identify(): {t_identify:.2f} s")
        for k, r in runs.items():
            if k == "ours bfgs":
                continue
            if r["reached"] is not None:
                print(f"  {k} / ours bfgs: {r['reached'][0] / t_ours:.2f}x wall, {r['reached'][1] / c_ours:.2f}x CPU")
            else:
                print(f"  {k}: did not reach the target in {r['total'][0]:.2f} s "
                      f"(> {r['total'][0] / t_ours:.1f}x ours)")
    return ref, runs, targets


def bench_seeds(train, val, args):
    """The same comparison from other NARX initialisations (random_state), each with its own target."""
    print(f"\n### Other initialisations (random_state {' '.join(map(str, args.seeds))}; "
          f"each target from its own default identify)\n")
    names, rows = None, []
    print("CPU seconds to the target (iterations)")
    for seed in args.seeds:
        S = Setup(train, val, random_state=seed)
        _, t_id, Q, targets = reference_quality(S, train, val, args.margin)
        runs = quality_runs(S, targets, args, args.what_if)
        if names is None:
            names = list(runs)
            print(f"{'seed':>4s} {'FIT_1':>6s} {'FIT_8':>6s} " + " ".join(f"{n:>22s}" for n in names))
        vals = [r["reached"][1] if r["reached"] is not None else np.nan for r in runs.values()]
        its = [r["nit"] for r in runs.values()]
        rows.append(vals)
        print(f"{seed:4d} {Q[0]:6.2f} {Q[1]:6.2f} "
              + " ".join(f"{v:13.2f} ({n:5d}it)" if np.isfinite(v) else f"{'-':>13s} ({n:5d}it)"
                         for v, n in zip(vals, its)))
    rows = np.array(rows)
    base = rows[:, 0]
    print("median CPU time to the target, and median ratio to ours bfgs (seeds where both reached it):")
    for j, n in enumerate(names):
        ok = np.isfinite(rows[:, j]) & np.isfinite(base)
        med = np.nanmedian(rows[:, j]) if np.any(np.isfinite(rows[:, j])) else np.nan
        ratio = np.median(rows[ok, j] / base[ok]) if ok.any() else np.nan
        print(f"  {n:28s} {med:6.2f} s   ratio {ratio:5.2f}x   reached {int(np.isfinite(rows[:, j]).sum())}/{len(rows)}")


# -- 3. time to the same objective -----------------------------------------------------------
def bench_objective(S, ref, args):
    print("\n## IPOPT vs BFGS\n")
    levels = [float(v) for v in args.levels] if args.levels else None
    runs = {}
    configs = [("ours bfgs", "bfgs", args.max_iter, args.memory),
               ("ours ipopt", "ipopt", args.ipopt_max_iter, args.memory)]
    if args.what_if:
        configs.append(("what-if: ipopt m=6", "ipopt", args.ipopt_max_iter, 6))
    for label, solver, it, mem in configs:
        clock = Clock()
        problem = LoggedProblem(*(S.g.evaluator(f) for f in ("cost", "cost_grad", "terms")), None, clock=clock)
        clock.start()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(problem, S.w0, solver, max_iter=it, tol=1e-10, verbose=0, memory=mem)
        runs[label] = {"log": problem.log, "total": clock.both(), "nit": res.nit, "nfev": problem.nfev}
    if torch is not None:
        runs["torch LBFGS fp64 h=20"] = run_torch(S, (np.inf, np.inf), args.max_iter, torch.float64, stop=False)
    if levels is None:
        # the objective IPOPT reaches after 1/8, 1/4, 1/2 and all of its iterations
        best = np.minimum.accumulate([J for _, _, J in runs["ours ipopt"]["log"]])
        levels = sorted({np.ceil(float(best[int(f * (len(best) - 1))]) * 100) / 100
                         for f in (0.125, 0.25, 0.5, 1.0)}, reverse=True)
    J0 = runs["ours bfgs"]["log"][0][2]
    print(f"CPU seconds to the training objective J (lowest evaluated so far) from the same w0 (J = {J0:.4f});")
    print(f"max_iter bfgs and torch {args.max_iter}, ipopt {args.ipopt_max_iter}; memory {args.memory}")
    head = f"{'solver':26s} {'iters':>6s} {'evals':>6s} {'CPU s':>7s} {'ms/it':>7s} {'wall s':>7s}" + "".join(
        f" {'J<=' + format(v, '.2f'):>9s}" for v in levels)
    print(head)
    for k, r in runs.items():
        nit = max(r["nit"], 1)
        row = f"{k:26s} {r['nit']:6d} {r['nfev']:6d} {r['total'][1]:7.2f} {r['total'][1] / nit * 1e3:7.2f} {r['total'][0]:7.2f}"
        for v in levels:
            t = first_time(r["log"], v, cpu=True)
            row += f" {'-' if t is None else format(t, '.2f'):>9s}"
        print(row)
    tb = runs["ours bfgs"]
    for name in [k for k in runs if "ipopt" in k]:
        ti = runs[name]
        print(f"ratio {name} / bfgs in CPU time to each level (target <= 3); "
              f"{ti['nfev'] / max(ti['nit'], 1):.1f} evaluations per IPOPT iteration:")
        for v in levels:
            a, b = first_time(ti["log"], v, cpu=True), first_time(tb["log"], v, cpu=True)
            if a is not None and b is not None:
                print(f"  J <= {v:.2f}: {a / b:6.1f}x  ({a:.2f} s vs {b:.2f} s)")
            else:
                print(f"  J <= {v:.2f}: ipopt {'-' if a is None else format(a, '.2f')} s, "
                      f"bfgs {'-' if b is None else format(b, '.2f')} s")
    return runs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--seed-train", type=int, default=0)
    ap.add_argument("--seed-val", type=int, default=1)
    ap.add_argument("--number", type=int, default=100, help="calls per timing round")
    ap.add_argument("--rounds", type=int, default=15, help="interleaved timing rounds")
    ap.add_argument("--margin", type=float, default=0.5, help="FIT points below the default identify's")
    ap.add_argument("--max-iter", type=int, default=3000)
    ap.add_argument("--ipopt-max-iter", type=int, default=400)
    ap.add_argument("--memory", type=int, default=20, help="L-BFGS memory for the objective comparison")
    ap.add_argument("--levels", nargs="*", help="objective levels for the IPOPT vs BFGS table")
    ap.add_argument("--torch-fp32", action="store_true", help="also run torch.optim.LBFGS in fp32")
    ap.add_argument("--histories", type=int, nargs="*", default=[20, 100],
                    help="torch.optim.LBFGS history sizes to run (torch's default is 100; ours 20)")
    ap.add_argument("--what-if", action="store_true",
                    help="also run candidate changes to optimizers.py (bfgs memory=10, a numpy L-BFGS)")
    ap.add_argument("--seeds", type=int, nargs="*", default=[],
                    help="repeat the time-to-quality comparison from these NARX initialisations")
    ap.add_argument("--no-ipopt", action="store_true", help="skip IPOPT in the time-to-quality runs")
    ap.add_argument("--skip", nargs="*", default=(), choices=("eval", "quality", "objective"))
    args = ap.parse_args(argv)
    print(machine(torch))
    name, train, val = load_data(args.frames, args.seed_train, args.seed_val)
    print(f"data: {name}, train seed {args.seed_train}, validation seed {args.seed_val}: {train}")
    S = Setup(train, val)
    ref = None
    if "eval" not in args.skip:
        bench_eval(S, args.number, args.rounds)
    if "quality" not in args.skip:
        ref, _, _ = bench_quality(S, train, val, args)
    if args.seeds:
        bench_seeds(train, val, args)
    if "objective" not in args.skip:
        bench_objective(S, ref, args)


if __name__ == "__main__":
    main()
