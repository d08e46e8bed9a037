"""Control from pixels: plants, MPC, LQR and closed loops (issue 11)."""

import re
import warnings

import casadi as ca
import control
import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.closedloop import closed_loop, learn_to_control
from sysid_deep.experiments import moving_tile, pendulum, render_pendulum
from sysid_deep.mpc import LQR, MPC, FallbackWarning, StateMPC, pendulum_oracle
from sysid_deep.plants import PendulumPlant, TilePlant, to_gymnasium
from sysid_deep.readout import wrap_angle


# -- plants ---------------------------------------------------------------------------------
def replay(inputs):
    it = iter(inputs)
    return lambda obs, info: next(it)


def test_pendulum_plant_steps_the_simulator_exactly():
    data, state = pendulum(60, seed=3, return_state=True)
    plant = PendulumPlant(max_torque=100.0)  # wide enough not to clip the record's torques
    rec, info = closed_loop(plant, replay(data.u), 60, options={"state": state[0]}, return_info=True)
    np.testing.assert_array_equal(rec.frames, data.frames)
    np.testing.assert_array_equal(info["state"], state)
    np.testing.assert_array_equal(rec.u, data.u)
    assert rec.Ts == data.Ts


def test_tile_plant_steps_the_simulator_exactly():
    data, pos = moving_tile(40, seed=2, return_state=True)
    rec, info = closed_loop(TilePlant(max_step=100.0), replay(data.u), 40, options={"state": pos[0]},
                            return_info=True)
    np.testing.assert_allclose(info["state"], pos, atol=1e-12)
    np.testing.assert_allclose(rec.frames, data.frames, atol=1e-12)


def test_plant_env_api_and_clipping():
    plant = PendulumPlant(max_torque=2.0, max_episode_steps=3)
    with pytest.raises(RuntimeError, match="reset"):
        plant.step([0.0])
    obs, info = plant.reset(seed=0)
    assert obs.shape == plant.observation_space.shape == (51, 51) and plant.observation_space.contains(obs)
    out = plant.step([5.0])
    assert len(out) == 5 and out[4]["u"][0] == 2.0  # clipped to the action space
    assert out[3] is False and plant.step([0.0])[3] is False and plant.step([0.0])[3] is True  # time limit
    with pytest.raises(ValueError, match="action must have 1 values"):
        plant.step([1.0, 2.0])
    with pytest.raises(ValueError, match="unknown keys"):
        plant.reset(options={"angle": 1.0})
    # the same seed, the same start
    a, b = PendulumPlant().reset(seed=5)[1]["state"], PendulumPlant().reset(seed=5)[1]["state"]
    np.testing.assert_array_equal(a, b)


def test_to_gymnasium_passes_the_env_checker():
    pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        check_env(to_gymnasium(PendulumPlant(max_episode_steps=20)), skip_render_check=True)
        check_env(to_gymnasium(TilePlant(max_episode_steps=20)), skip_render_check=True)


def test_gym_plant_frames_are_from_gymnasiums():
    pytest.importorskip("pygame")
    gymnasium = pytest.importorskip("gymnasium")
    from sysid_deep.plants import GymPendulumPlant
    from sysid_deep.sources import from_gymnasium

    acts = np.linspace(-2, 2, 12)[:, None]
    env = gymnasium.make("Pendulum-v1", render_mode="rgb_array")
    ref = from_gymnasium(env, policy=acts, n_steps=12, seed=4)
    plant = GymPendulumPlant()
    rec = closed_loop(plant, replay(acts), 12, seed=4)
    plant.close()
    np.testing.assert_array_equal(rec.frames, ref.frames)
    np.testing.assert_allclose(rec.u, ref.u, rtol=1e-7)  # from_gymnasium's actions are float32
    assert rec.Ts == ref.Ts == 0.05


@pytest.mark.parametrize("kwargs, exc, pattern", [
    (dict(size=0), sd.DataError, "size must be positive"),
    (dict(size=(51, 51, 3)), TypeError, "size must be None, an int or a pair"),
    (dict(size=(51.0, 51)), TypeError, "size must be None, an int or a pair"),
    (dict(crop=(0, 0, 100)), TypeError, "crop must be None or four ints"),
    (dict(crop=(-1, 0, 100, 100)), sd.DataError, "crop must have top, left >= 0"),
    (dict(crop=5), TypeError, "crop must be None or"),
])
def test_gym_plant_refuses_bad_frame_settings_before_building_the_environment(kwargs, exc, pattern, monkeypatch):
    gymnasium = pytest.importorskip("gymnasium")
    from sysid_deep.plants import GymPendulumPlant

    def no_env(*args, **kw):
        raise AssertionError("the environment was built before the settings were checked")

    monkeypatch.setattr(gymnasium, "make", no_env)
    with pytest.raises(exc, match=pattern):
        GymPendulumPlant(**kwargs)


def test_gym_plant_refuses_a_crop_outside_the_rendering():
    pytest.importorskip("pygame")
    pytest.importorskip("gymnasium")
    from sysid_deep.plants import GymPendulumPlant

    with pytest.raises(sd.DataError, match=r"crop=\(0, 0, 600, 600\) .* does not fit in frames of 500 x 500"):
        GymPendulumPlant(crop=(0, 0, 600, 600))
    plant = GymPendulumPlant(size=7, crop=[50, 50, 400, 400])  # normal forms, as from_gymnasium's
    assert (plant.size, plant.crop, plant.observation_space.shape) == ((7, 7), (50, 50, 400, 400), (7, 7))
    plant.close()


# -- MPC on known models ------------------------------------------------------------------------
A2 = np.array([[1.0, 0.1], [0.0, 0.9]])
B2 = np.array([[0.005], [0.1]])


def linear_functions(A=A2, B=B2):
    x, u = ca.MX.sym("x", A.shape[0]), ca.MX.sym("u", B.shape[1])
    f = ca.Function("f", [x, u], [ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u)])
    return f, ca.Function("h", [x], [x])


@pytest.mark.parametrize("horizon", [1, 4, 12])
def test_mpc_with_riccati_terminal_weight_is_the_lqr(horizon):
    """With the DARE solution as terminal weight and no active bound, the MPC law is u = -K x exactly."""
    Q, R = np.diag([1.0, 0.1]), np.array([[0.01]])
    K, P, _ = control.dlqr(A2, B2, Q, R)
    f, h = linear_functions()
    mpc = StateMPC(f, h, [0.0, 0.0], horizon, bounds=(-1e3, 1e3), Q=Q, R=R, terminal_weight=P)
    for x0 in np.random.default_rng(0).standard_normal((5, 2)):
        np.testing.assert_allclose(mpc(None, {"state": x0}), -K @ x0, rtol=1e-6, atol=1e-8)


def test_long_horizon_mpc_approaches_the_lqr():
    """Without the terminal weight the difference decays with the horizon (as the closed-loop modes)."""
    Q, R = np.diag([1.0, 0.1]), np.array([[0.01]])
    K, _, poles = control.dlqr(A2, B2, Q, R)
    f, h = linear_functions()
    x0 = np.array([1.0, -0.5])
    err = [np.abs(StateMPC(f, h, [0, 0], H, bounds=(-1e3, 1e3), Q=Q, R=R)(None, {"state": x0}) + K @ x0)[0]
           for H in (5, 20, 60)]
    assert err[0] > err[1] > err[2] and err[2] < 1e-6 * np.abs(K @ x0)[0] + 1e-9


def test_bounds_and_rate_limits_hold_in_the_plan():
    f, h = linear_functions()
    mpc = StateMPC(f, h, [0.0, 0.0], 10, bounds=(-0.5, 0.8), rate_limit=0.3, Q=np.diag([1.0, 0.1]), R=1e-4)
    rec = closed_loop(_Linear(), mpc, 25, options={"state": [3.0, 0.0]})
    du = np.diff(np.r_[0.0, rec.u[:, 0]])
    assert rec.u.min() >= -0.5 - 1e-7 and rec.u.max() <= 0.8 + 1e-7
    assert np.abs(du).max() <= 0.3 + 1e-7
    assert rec.u.min() < -0.49  # the bound is active: the test checks something


def test_warm_starts_change_no_result():
    f, h = linear_functions()
    runs = []
    for warm in (True, False):
        mpc = StateMPC(f, h, [0.0, 0.0], 8, bounds=(-0.5, 0.5), rate_limit=0.2, Q=np.diag([1.0, 0.1]), R=1e-3,
                       warm_start=warm)
        runs.append(closed_loop(_Linear(), mpc, 30, options={"state": [2.0, 0.0]}).u)
    np.testing.assert_allclose(runs[0], runs[1], atol=1e-6)
    assert runs[0].min() < -0.49  # the inputs hit the bound: the comparison is not of zeros


def test_failed_solve_falls_back_to_the_shifted_plan():
    f, h = linear_functions()
    mpc = StateMPC(f, h, [0.0, 0.0], 6, bounds=(-1, 1), Q=np.diag([1.0, 0.1]), R=1e-3)
    mpc(None, {"state": np.array([1.0, 0.0])})
    plan = mpc.steps_[-1].u_plan.copy()

    class Failing:
        def __call__(self, **kw):
            return {"x": ca.DM.nan(kw["x0"].size), "f": ca.DM.nan(1)}

        def stats(self):
            return {"return_status": "Infeasible_Problem_Detected", "iter_count": 3}

    mpc.problem_.solver = Failing()
    with pytest.warns(FallbackWarning, match="Infeasible_Problem_Detected"):
        u = mpc(None, {"state": np.array([0.9, -0.1])})
    np.testing.assert_array_equal(u, plan[1])
    assert mpc.steps_[-1].fallback and not mpc.steps_[-1].success


def test_real_time_iteration_reaches_the_full_solution_on_a_linear_plant():
    """On a linear model with a quadratic cost the Gauss-Newton Hessian is the exact one.

    So one full SQP step from any start solves the QP that is the whole problem: the
    real-time iteration (``method="rti"``, one step per sample) must give the inputs of
    IPOPT solved to convergence (tol 1e-8) at every step of a closed loop in which the
    bounds and the rate limit are active, and the same optimal cost.
    """
    f, h = linear_functions()
    runs = {}
    for method in ("ipopt", "rti"):
        mpc = StateMPC(f, h, [0.0, 0.0], 8, bounds=(-0.5, 0.5), rate_limit=0.2, Q=np.diag([1.0, 0.1]), R=1e-3,
                       method=method, max_iter=1 if method == "rti" else None)
        rec = closed_loop(_Linear(), mpc, 30, options={"state": [2.0, 0.0]})
        runs[method] = rec.u, np.array([s.cost for s in mpc.steps_])
        assert all(s.success for s in mpc.steps_)
    np.testing.assert_allclose(runs["rti"][0], runs["ipopt"][0], atol=1e-6)
    np.testing.assert_allclose(runs["rti"][1], runs["ipopt"][1], rtol=1e-6, atol=1e-9)
    assert runs["rti"][0].min() < -0.49  # the bound is active
    assert np.abs(np.diff(runs["rti"][0][:, 0])).max() > 0.19  # and the rate limit


def test_real_time_iteration_keeps_its_qp_tolerance_beside_the_users_proxqp_options():
    """``solver_options={"proxqp": {...}}`` adds to the QP's settings: the 1e-10 tolerance
    stays, so the linear plant's closed loop still matches IPOPT's as closely as without
    (ProxQP's own default, 1e-5, would leave the inputs 4e-6 off)."""
    f, h = linear_functions()
    runs = []
    for method, options in (("ipopt", None), ("rti", {"proxqp": {"max_iter": 10000}})):
        mpc = StateMPC(f, h, [0.0, 0.0], 8, bounds=(-0.5, 0.5), rate_limit=0.2, Q=np.diag([1.0, 0.1]), R=1e-3,
                       method=method, solver_options=options)
        runs.append(closed_loop(_Linear(), mpc, 30, options={"state": [2.0, 0.0]}).u)
    np.testing.assert_allclose(runs[1], runs[0], atol=1e-6)


@pytest.mark.parametrize("horizon", [1, 12])
def test_real_time_iteration_with_riccati_terminal_weight_is_the_lqr(horizon):
    Q, R = np.diag([1.0, 0.1]), np.array([[0.01]])
    K, P, _ = control.dlqr(A2, B2, Q, R)
    f, h = linear_functions()
    mpc = StateMPC(f, h, [0.0, 0.0], horizon, bounds=(-1e3, 1e3), Q=Q, R=R, terminal_weight=P, method="rti")
    for x0 in np.random.default_rng(0).standard_normal((5, 2)):
        np.testing.assert_allclose(mpc(None, {"state": x0}), -K @ x0, rtol=1e-6, atol=1e-8)


def test_real_time_iteration_fixed_point_is_the_nlp_solution():
    """On a nonlinear model, repeated Gauss-Newton steps converge to IPOPT's solution.

    Gauss-Newton changes only the Hessian of the QPs, not the gradient or the
    constraints, so a fixed point of its steps is a KKT point of the NLP: from the
    same start (the state at rest, zero input) the iterates end at IPOPT's plan.
    A pendulum with gravity, Euler steps, from hanging 2 rad off the target.
    """
    dt, b = 0.1, 0.5
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[0] + dt * x[1], x[1] + dt * (-ca.sin(x[0]) - b * x[1] + u))])
    h = ca.Function("h", [x], [x[0]])
    plans = {}
    for method, it in (("ipopt", None), ("rti", 100)):
        mpc = StateMPC(f, h, [1.0], 10, bounds=(-3, 3), Q=1.0, R=1e-2, method=method, max_iter=it)
        mpc(None, {"state": [-1.0, 0.0]})
        plans[method] = mpc.steps_[-1]
    assert plans["rti"].iterations < 100  # it stopped on a vanishing step, not at the cap
    np.testing.assert_allclose(plans["rti"].u_plan, plans["ipopt"].u_plan, atol=1e-6)
    np.testing.assert_allclose(plans["rti"].cost, plans["ipopt"].cost, rtol=1e-8)
    one = StateMPC(f, h, [1.0], 10, bounds=(-3, 3), Q=1.0, R=1e-2, method="rti", max_iter=1)
    one(None, {"state": [-1.0, 0.0]})
    # the test is not trivial: one step from rest is far from the solution
    assert one.steps_[-1].iterations == 1 and np.abs(one.steps_[-1].u_plan - plans["ipopt"].u_plan).max() > 1e-2


def test_real_time_iteration_removes_a_constant_input_disturbance():
    """The offset-free MPC of the test above, its MPC and steady target solved by one Gauss-Newton step each."""
    mpc, rec, x_end = _offset_free_run(disturbance_gain=0.5, method="rti")
    np.testing.assert_allclose(mpc.problem_.u_ref, [-_InputDisturbed.w], atol=1e-7)
    np.testing.assert_allclose(x_end, [1.0, 0.0], atol=1e-6)


def test_failed_qp_of_the_real_time_iteration_falls_back():
    f, h = linear_functions()
    mpc = StateMPC(f, h, [0.0, 0.0], 6, bounds=(-1, 1), Q=np.diag([1.0, 0.1]), R=1e-3, method="rti")
    mpc(None, {"state": np.array([1.0, 0.0])})
    plan = mpc.steps_[-1].u_plan.copy()

    class FailingQP:
        def __call__(self, **kw):
            return {"x": ca.DM.zeros(kw["g"].shape[0])}

        def stats(self):
            return {"success": False, "return_status": "Infeasible"}

    mpc.problem_.solver.qp = FailingQP()
    with pytest.warns(FallbackWarning, match=r"QP_Failed \(Infeasible\)"):
        u = mpc(None, {"state": np.array([0.9, -0.1])})
    np.testing.assert_array_equal(u, plan[1])
    assert mpc.steps_[-1].fallback and mpc.steps_[-1].status == "QP_Failed (Infeasible)"


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"method": "sqp"}, ValueError, r"method must be one of \('ipopt', 'rti'\), got 'sqp'"),
    ({"max_iter": 0}, ValueError, r"max_iter must be an int >= 1 or None, got 0"),
    ({"max_iter": 2.0}, TypeError, r"max_iter must be an int >= 1 or None, got 2.0"),
])
def test_mpc_refuses_a_bad_solver_method(kwargs, exc, match):
    f, h = linear_functions()
    with pytest.raises(exc, match=match):
        StateMPC(f, h, [0.0, 0.0], 4, bounds=(-1, 1), **kwargs)


class _Linear(PendulumPlant):
    """A plant of A2, B2 with the pendulum's frames (only the state matters here)."""

    def __init__(self):
        super().__init__(max_torque=10.0)
        self.A, self.B = A2, B2[:, 0]


class _InputDisturbed(_Linear):
    """``_Linear`` with a constant disturbance ``w`` added to the input (a torque offset)."""

    w = 0.3

    def _advance(self, u):
        return super()._advance(np.asarray(u) + self.w)


def _offset_free_run(**kwargs):
    f, h = linear_functions()
    mpc = StateMPC(f, h, [1.0, 0.0], 10, bounds=(-2, 2), Q=np.diag([10.0, 1.0]), R=1e-2, **kwargs)
    rec, info = closed_loop(_InputDisturbed(), mpc, 150, options={"state": [0.0, 0.0]}, return_info=True)
    return mpc, rec, info["state"][-1]


def test_offset_free_mpc_removes_a_constant_input_disturbance():
    """A constant input disturbance w on a known linear plant: offset-free MPC ends at the reference.

    Theory: the one-step error of the state prediction is B w exactly at every step,
    so the low-passed estimate converges to B w; the steady target is then u_s = -w
    (A2 is at rest only if u + w = 0) and the loop's fixed point is the reference
    itself, to the solver's tolerance.
    """
    mpc, rec, x_end = _offset_free_run(disturbance_gain=0.5)
    np.testing.assert_allclose(mpc.disturbance_, B2[:, 0] * _InputDisturbed.w, atol=1e-9)
    np.testing.assert_allclose(mpc.problem_.u_ref, [-_InputDisturbed.w], atol=1e-7)
    np.testing.assert_allclose(x_end, [1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(rec.u[-1], [-_InputDisturbed.w], atol=1e-6)


def test_without_disturbance_estimate_the_offset_is_the_one_theory_predicts():
    """Without the estimate the loop rests where the MPC's linear law gives u = -w: x1 - 1 = w / K_1.

    Unconstrained, the MPC on the undisturbed model is the finite-horizon LQ law
    u = -K (x - r), K from the Riccati recursion of its cost (terminal weight Q); the
    plant rests only at u = -w, so at x = (1 + w / K_1, 0). With the estimate but
    the input cost measured from 0 (``steady_target=False``), R pulls the input
    towards 0 and leaves an offset in between.
    """
    Q, R, P = np.diag([10.0, 1.0]), 1e-2, np.diag([10.0, 1.0])
    for _ in range(10):  # P_H = Q, back to P_1; K_0 from P_1
        K = np.linalg.solve(R + B2.T @ P @ B2, B2.T @ P @ A2)
        P_prev, P = P, Q + A2.T @ P @ (A2 - B2 @ K)
    K0 = np.linalg.solve(R + B2.T @ P_prev @ B2, B2.T @ P_prev @ A2)[0]
    _, _, x_plain = _offset_free_run()
    np.testing.assert_allclose(x_plain, [1.0 + _InputDisturbed.w / K0[0], 0.0], atol=1e-5)
    _, _, x_r = _offset_free_run(disturbance_gain=0.5, steady_target=False)
    assert 1e-6 < abs(x_r[0] - 1.0) < abs(x_plain[0] - 1.0)  # 1e-6: the offset-free tolerance above


class _DelayedDisturbed(_InputDisturbed):
    """``_InputDisturbed`` whose input acts half now and half one sample later."""

    def _reset_state(self, options):
        super()._reset_state(options)
        self.u_last = 0.0

    def _advance(self, u):
        v, self.u_last = 0.5 * (u[0] + self.u_last), u[0]
        return super()._advance(np.array([v]))


# its model: the state carries the past input, as the NARX lags do: x = (position, velocity, u_{t-1})
A3 = np.block([[A2, 0.5 * B2], [np.zeros((1, 3))]])
B3 = np.r_[0.5 * B2, [[1.0]]]


def _lqr_terminal_run(rest_state=None):
    x, u = ca.MX.sym("x", 3), ca.MX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.mtimes(ca.DM(A3), x) + ca.mtimes(ca.DM(B3), u)])
    h = ca.Function("h", [x], [x[:2]])
    mpc = StateMPC(f, h, [1.0, 0.0], 10, bounds=(-2, 2), Q=np.diag([10.0, 1.0]), R=1e-2, terminal_weight="lqr",
                   disturbance_gain=0.5, state=lambda obs, info: np.r_[info["state"], mpc.u_prev_])
    if rest_state is not None:
        mpc._rest_state = rest_state
    rec, info = closed_loop(_DelayedDisturbed(), mpc, 150, options={"state": [0.0, 0.0]}, return_info=True)
    return mpc, rec, info["state"][-1]


def test_lqr_terminal_is_built_at_the_steady_state_under_an_input_disturbance():
    """terminal_weight="lqr" with the steady target ends at the reference under a constant input disturbance.

    The plant is ``_DelayedDisturbed``, its model (A3, B3) exact. Theory: the one-step error is (B w, 0), so the estimate converges to it and the steady
    state is x_s = (1, 0, -w) with u_s = -w (the past input included). The model is linear,
    so P is the DARE solution of (A3, B3, C' Q C, R) wherever it is linearised; at the fixed
    point every error is zero, so the optimal cost vanishes: the terminal cost is zero at
    the steady state. Built at rest under zero input instead (past input 0 in x*), it costs
    w^2 P_33 there and pulls the last inputs off -w: the loop then ends off the reference.
    """
    w = _InputDisturbed.w
    mpc, rec, x_end = _lqr_terminal_run()
    C = np.eye(3)[:2]
    _, P, _ = control.dlqr(A3, B3, C.T @ mpc.Q_ @ C, mpc.R_)
    np.testing.assert_allclose(mpc.problem_.P_state.reshape(3, 3, order="F"), P, rtol=1e-9)
    np.testing.assert_allclose(mpc.problem_.x_ref, [1.0, 0.0, -w], atol=1e-7)
    np.testing.assert_allclose(mpc.problem_.u_ref, [-w], atol=1e-7)
    assert abs(mpc.steps_[-1].cost) < 1e-10
    np.testing.assert_allclose(x_end, [1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(rec.u[-1], [-w], atol=1e-6)
    # the inconsistency this guards against: x* with the past input at 0 costs w^2 P_33 > 0
    # at the steady state, so the loop settles off it (by 2e-5 here, 20 times the tolerance above)
    assert P[2, 2] > 0
    zero, _, x_zero = _lqr_terminal_run(rest_state=lambda x, u: np.r_[x[:2], 0.0])
    assert abs(x_zero[0] - 1.0) > 1e-5 and zero.steps_[-1].cost > 1e-5


def test_lqr_terminal_is_linearised_at_the_steady_state():
    """On a nonlinear model (a pendulum with gravity) P is the DARE solution of the Jacobian at (x_s, u_s).

    Euler step of theta'' = -sin(theta) - b theta' + u: at rest at theta* the steady input
    is sin(theta*) and A = [[1, dt], [-dt cos(theta*), 1 - dt b]] (analytic), which differs
    from the Jacobian at rest under zero input (theta = 0) by dt (1 - cos(theta*)).
    """
    dt, b, th = 0.1, 0.5, 2.0
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[0] + dt * x[1], x[1] + dt * (-ca.sin(x[0]) - b * x[1] + u))])
    h = ca.Function("h", [x], [x[0]])
    mpc = StateMPC(f, h, [th], 5, bounds=(-2, 2), Q=1.0, R=1e-2, terminal_weight="lqr", disturbance_gain=0.5)
    mpc(None, {"state": [th, 0.0]})
    A = np.array([[1.0, dt], [-dt * np.cos(th), 1.0 - dt * b]])
    B = np.array([[0.0], [dt]])
    _, P, _ = control.dlqr(A, B, np.diag([1.0, 0.0]), mpc.R_)
    np.testing.assert_allclose(mpc.problem_.u_ref, [np.sin(th)], atol=1e-7)
    np.testing.assert_allclose(mpc.problem_.x_ref, [th, 0.0], atol=1e-7)
    np.testing.assert_allclose(mpc.problem_.P_state.reshape(2, 2, order="F"), P, rtol=1e-6)
    with pytest.raises(ValueError, match="steady_target"):
        StateMPC(f, h, [th], 5, bounds=(-2, 2), terminal_weight="lqr")


def test_handover_level_is_the_largest_ellipsoid_on_which_the_lqr_is_unclipped():
    """The handover level c: on {e' P e <= c} the LQR's input stays in the bounds, and touches one.

    Theory: the largest ``K e`` on the ellipsoid is ``sqrt(c K P^-1 K')``, reached at
    ``e = P^-1 K' t``; with c = m^2 / (K P^-1 K') it is exactly the margin m of the steady
    input to its nearer bound. The model is (A3, B3) under an input disturbance, so
    u_s = -w and the margin is 2 - w (w > 0: the lower bound is nearer).
    """
    w = _InputDisturbed.w
    mpc, _, _ = _lqr_terminal_run()
    mpc.handover = 1.0
    xs, us, K, P, level = mpc._lqr
    C = np.eye(3)[:2]
    K_ref, P_ref, _ = control.dlqr(A3, B3, C.T @ mpc.Q_ @ C, mpc.R_)
    np.testing.assert_allclose(K, K_ref, rtol=1e-9)
    margin = 2.0 - abs(w)
    e = np.linalg.solve(P, K[0])
    e *= np.sqrt(level / (e @ P @ e))  # on the ellipsoid's boundary, in the direction of the largest K e
    np.testing.assert_allclose(abs(us[0] - K[0] @ e), 2.0, rtol=1e-9)
    np.testing.assert_allclose(level, margin**2 / (K[0] @ np.linalg.solve(P, K[0])), rtol=1e-12)
    # inside it (a point just within), the controller applies the LQR's law and solves no NLP
    mpc.problem_.last = None
    x = xs + 0.99 * e
    step = mpc._handed_over(x, 0.0, 0.0)
    assert step.status == "LQR_Handover" and step.iterations == 0
    np.testing.assert_allclose(step.u, us - K @ (x - xs), rtol=1e-12)
    assert abs(step.u[0]) < 2.0
    assert mpc._handed_over(xs + 1.01 * e, 0.0, 0.0) is None  # just outside: the MPC solves
    # independently of the formula: over points sampled on the whole boundary the law never
    # leaves the bounds, and comes within a hair of one
    rng = np.random.default_rng(0)
    L = np.linalg.cholesky(np.linalg.inv(P))  # e = sqrt(level) L v, |v| = 1, is on the boundary
    v = rng.standard_normal((20000, P.shape[0]))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    u = us[0] - (np.sqrt(level) * v @ L.T) @ K[0]
    assert np.all(np.abs(u) <= 2.0 + 1e-9) and np.max(np.abs(u)) > 2.0 - 1e-2


def test_handover_everywhere_is_the_lqr_and_zero_is_the_mpc(small_deep, bar_data, bar_plant):
    """A handover level large enough to take every state makes the MPC the LQR class, input for input.

    Without the steady target and the disturbance estimate both hand over to the same law,
    ``u = -K (x - x*)`` at rest at the target under zero input, clipped; handover=0 solves the
    MPC at every step (the inputs of a plain MPC).
    """
    train = bar_data[0]
    target = train.frames[30]
    runs = {}
    for name, ctrl in {"lqr": LQR(small_deep, target, bounds=(-1, 1), data=train),
                       "all": MPC(small_deep, target, 3, bounds=(-1, 1), data=train, handover=1e12),
                       "none": MPC(small_deep, target, 3, bounds=(-1, 1), data=train, handover=0.0),
                       "mpc": MPC(small_deep, target, 3, bounds=(-1, 1), data=train)}.items():
        runs[name] = closed_loop(bar_plant, ctrl, 8, options={"state": [0.3, 0.0]}).u
        if name == "all":
            assert {s.status for s in ctrl.steps_} == {"LQR_Handover"}
            assert ctrl.solve_times_.size == 0 and ctrl.cpu_times_.size == 0  # no solve to time
    np.testing.assert_allclose(runs["all"], runs["lqr"], atol=1e-12)
    np.testing.assert_array_equal(runs["none"], runs["mpc"])
    assert np.max(np.abs(runs["mpc"] - runs["lqr"])) > 1e-3  # the two laws differ on this run


def test_handover_is_refused_where_there_is_no_lqr_to_hand_over_to(small_deep, bar_data):
    train = bar_data[0]
    n4 = sd.identify(train, method="n4sid", order=4, pca_components=6)
    with pytest.raises(ValueError, match=r"handover must be 0 \(deep model only\), got 1.0"):
        MPC(n4, train.frames[30], 5, bounds=(-1, 1), handover=1.0)
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    f, h = ca.Function("f", [x, u], [x + u]), ca.Function("h", [x], [x[0]])
    with pytest.raises(ValueError, match="handover must be 0 .*steady_target"):
        StateMPC(f, h, [1.0], 5, bounds=(-2, 2), handover=1.0)
    # the LQR's law keeps the bounds, not a rate limit: the pair is refused, not the limit dropped
    with pytest.raises(ValueError, match="handover must be 0 with a rate_limit"):
        MPC(small_deep, train.frames[30], 5, bounds=(-1, 1), rate_limit=0.1, handover=1.0)
    with pytest.raises(ValueError, match="handover must be >= 0"):
        MPC(small_deep, train.frames[30], 3, bounds=(-1, 1), handover=-1.0)


def test_oracle_settles_no_faster_than_physics_allows():
    """The oracle on the true pendulum reaches a 90 degree target and holds it.

    Lower bound from the physics: from rest under |tau| <= 2 the arm turns at most
    2 (t - 1 + exp(-t)) rad in t seconds (J = b = 1), so 90 degrees need t >= 1.82 s.
    """
    plant = PendulumPlant(max_torque=2.0)
    oracle = pendulum_oracle(plant, np.pi / 2, 0.0, 15, Q=1.0, R=1e-3)
    _, info = closed_loop(plant, oracle, 60, options={"state": [0.0, 0.0]}, return_info=True)
    err = np.abs(wrap_angle(info["state"][:, 0] - np.pi / 2))
    settle = np.flatnonzero(err > np.deg2rad(5))[-1] + 1
    t = np.linspace(0, 5, 5001)
    t_min = t[np.argmax(2 * (t - 1 + np.exp(-t)) >= np.pi / 2 - np.deg2rad(5))]
    assert settle * plant.Ts >= t_min
    assert settle * plant.Ts <= 2 * t_min + 1.0  # and not much slower than the bound
    assert err[-10:].max() < np.deg2rad(0.1)


# -- MPC and LQR on identified models -------------------------------------------------------------
@pytest.fixture(scope="module")
def bar_plant():
    return PendulumPlant(size=15, length=6.0, width=1.4, max_torque=2.0)


def test_deep_mpc_plan_is_the_models_own_prediction(small_deep, bar_data):
    """The MPC's predicted frames are ``simulate``'s for its planned inputs (the lags are the NARX's)."""
    train = bar_data[0]
    frame = train.frames[10]
    mpc = MPC(small_deep, train.frames[40], 6, bounds=(-1, 1), data=train)
    mpc(frame)
    z, u = mpc.plan()
    initial = sd.IdData(np.stack([frame, frame]), np.r_[[0.0], u[:1, 0]][:, None], train.Ts)
    sim = small_deep.simulate(np.r_[u[1:], u[-1:]], initial=initial)
    # the shooting constraints hold to IPOPT's tolerance (tol 1e-8), not to rounding
    np.testing.assert_allclose(small_deep.decode(z), sim.frames, atol=1e-7)


def test_pixel_cost_is_the_mean_squared_decoded_error(small_deep, bar_data):
    """With Q = 0 the optimal cost is the decoded plan's pixel error (plus the input cost)."""
    train = bar_data[0]
    target = train.frames[50]
    R = 1e-2
    mpc = MPC(small_deep, target, 4, bounds=(-1, 1), Q=0.0, R=R, pixel_weight=1.0)
    mpc(train.frames[5])
    z, u = mpc.plan()
    expected = np.mean((small_deep.decode(z) - target) ** 2, axis=(1, 2)).sum() + R * np.sum(u ** 2)
    np.testing.assert_allclose(mpc.steps_[-1].cost, expected, rtol=1e-9)
    with pytest.raises(sd.DataError, match="pixel cost"):
        mpc.set_target(target_features=np.zeros(2))


def test_n4sid_mpc_and_lqr_run_on_frames(small_deep, bar_data, bar_plant):
    train = bar_data[0]
    n4 = sd.identify(train, method="n4sid", order=4, pca_components=6)
    target = train.frames[30]
    for ctrl in (MPC(n4, target, 5, bounds=(-1, 1)), LQR(small_deep, target, bounds=(-1, 1), data=train)):
        rec = closed_loop(bar_plant, ctrl, 5, options={"state": [0.3, 0.0]})
        assert rec.N == 5 and np.all(np.abs(rec.u) <= 1.0)
    assert np.all(np.abs(ctrl.poles_) < 1)  # the LQR stabilises its linearised model
    with pytest.raises(ValueError, match=r"'lqr' \(deep model only\), got 'lqr'"):
        MPC(n4, target, 5, bounds=(-1, 1), terminal_weight="lqr")


def test_offset_free_mpc_estimates_the_models_drift(small_deep, bar_data):
    """At rest the estimated disturbance converges to minus the model's drift there."""
    train = bar_data[0]
    frame = train.frames[20]
    mpc = MPC(small_deep, frame, 4, bounds=(-1e-9, 1e-9), data=train, disturbance_gain=1.0, R=1.0)
    for _ in range(3):
        mpc(frame)
    z = mpc.pm_.features(frame[None])[0]
    drift = np.array(mpc.pm_.predict_z(np.r_[z, z, 0.0], [0.0])).ravel() - z
    np.testing.assert_allclose(mpc.disturbance_, -drift, atol=1e-6)
    # the estimate is the controller's state: what a caller does to the array it got
    # does not change it
    seen = mpc.disturbance_
    seen += 1.0
    np.testing.assert_allclose(mpc.disturbance_, -drift, atol=1e-6)


@pytest.mark.parametrize("bounds", [(-1, None), (None, 1)])
def test_bounds_with_a_missing_side_are_not_a_pair_of_numbers(bounds):
    # np.asarray(None, float) is NaN, which would have read "must be finite"
    from sysid_deep.checks import check_bounds
    with pytest.raises(TypeError, match=r"bounds must be a pair \(lo, hi\) of numbers"):
        check_bounds(bounds, 1)


def test_lqr_terminal_is_the_riccati_solution_of_the_linearised_model(small_deep, bar_data):
    """terminal_weight="lqr": P solves the DARE of linearize() at the target, so MPC and LQR agree there."""
    train = bar_data[0]
    frame = train.frames[30]
    mpc = MPC(small_deep, frame, 3, bounds=(-1, 1), data=train, terminal_weight="lqr")
    lqr = LQR(small_deep, frame, data=train, bounds=(-1, 1))
    A, B, C = (np.asarray(M) for M in (lqr.ss_.A, lqr.ss_.B, lqr.ss_.C))
    P = mpc.problem_.P_state.reshape(mpc.nx, mpc.nx, order="F")
    Qx, R = C.T @ mpc.Q_ @ C, mpc.R_
    riccati = A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) + Qx
    np.testing.assert_allclose(P, riccati, rtol=1e-8, atol=1e-10 * np.abs(P).max())
    np.testing.assert_allclose(mpc.problem_.x_ref, lqr.x_target_, atol=1e-12)
    with pytest.raises(ValueError, match="terminal_weight"):
        MPC(small_deep, frame, 3, bounds=(-1, 1), data=train, terminal_weight="riccati")


def test_lqr_terminal_with_the_steady_target_is_linearised_there(small_deep, bar_data):
    """With the steady target, x* is at rest at its steady features with past inputs u_s, and P is
    the DARE solution of ``linearize(z_s, u0=u_s)`` (the model's own linearisation, a separate path)."""
    train = bar_data[0]
    mpc = MPC(small_deep, train.frames[30], 3, bounds=(-1, 1), data=train, terminal_weight="lqr",
              disturbance_gain=0.5)
    for frame in train.frames[5:8]:
        mpc(frame)
    n, m, us = mpc.pm_.order, mpc.ny, mpc.problem_.u_ref
    zs = mpc.steady_.last[:m]
    np.testing.assert_allclose(mpc.problem_.x_ref, np.r_[np.tile(zs, n), np.tile(us, n - 1)], atol=1e-12)
    assert np.any(np.abs(us) > 1e-3)  # a steady input away from 0: the case the fix is about
    ss = small_deep.linearize(zs, u0=us)
    C = np.asarray(ss.C)
    _, P, _ = control.dlqr(ss.A, ss.B, C.T @ mpc.Q_ @ C, mpc.R_)
    np.testing.assert_allclose(mpc.problem_.P_state.reshape(mpc.nx, mpc.nx, order="F"), P, rtol=1e-7,
                               atol=1e-9 * np.abs(P).max())


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(target=np.zeros((5, 5))), sd.DataError, r"target must be an image of shape \(15, 15\)"),
    (dict(target=np.full((15, 15), np.nan)), sd.DataError, "NaN"),
    (dict(target_features=np.zeros(3)), sd.DataError, r"target_features must have shape \(2,\)"),
    (dict(bounds=(1.0, -1.0)), ValueError, "lo < hi"),
    (dict(bounds=(0.5, 1.0)), ValueError, "must contain 0"),
    (dict(bounds=(-1.0, "a")), TypeError, r"bounds must be a pair \(lo, hi\)"),
    (dict(bounds=((-1, -1), (1, 1))), TypeError, r"of 1 numbers each"),
    (dict(bounds=None), ValueError, "pass data="),
    (dict(horizon=0), ValueError, "horizon must be an int >= 1"),
    (dict(rate_limit=-1.0), ValueError, "rate_limit"),
    (dict(R=-1.0), ValueError, "positive semidefinite"),
    (dict(disturbance_gain=2.0), ValueError, "disturbance_gain"),
    (dict(terminal_weight="LQR"), ValueError, r"terminal_weight must be a number, a matrix or 'lqr', got 'LQR'"),
    (dict(terminal_weight=-1.0), ValueError, "terminal_weight must be >= 0"),
    (dict(terminal_weight=np.eye(3)), ValueError, r"terminal_weight must be a number, a vector of 2"),
])
def test_mpc_bad_arguments(small_deep, kwargs, error, match):
    args = dict(target=np.zeros((15, 15)), horizon=3, bounds=(-1, 1))
    args.update(kwargs)
    if "target_features" in kwargs:
        args.pop("target")
    with pytest.raises(error, match=match):
        MPC(small_deep, **args)


@pytest.mark.filterwarnings("ignore:the estimated A:RuntimeWarning")
def test_model_without_inputs_is_refused():
    y = np.sin(0.3 * np.arange(200))[:, None] + 0.01 * np.random.default_rng(0).standard_normal((200, 1))
    ts = sd.identify(sd.IdData(y), method="n4sid", order=2, stable=False)
    with pytest.raises(sd.DataError, match="no inputs"):
        MPC(ts, target_features=[0.0], bounds=(-1, 1))


def test_plant_whose_frames_do_not_match_the_model(small_deep):
    mpc = MPC(small_deep, np.zeros((15, 15)), 3, bounds=(-1, 1))
    with pytest.raises(sd.DataError, match=r"plant gives frames of shape \(51, 51\).*\(15, 15\)"):
        closed_loop(PendulumPlant(), mpc, 3)


# -- the loop keeps its record --------------------------------------------------------------------
def test_closed_loop_records_name_the_inputs_as_the_recorded_data_do():
    # closed_loop's records carried the default name u1, so merge(recorded data, closed-loop
    # record) was refused: the plant names its inputs as the data of the same system do
    from sysid_deep.suite import SYSTEMS

    for plant, data in ((PendulumPlant(), pendulum(20, seed=0)), (TilePlant(), moving_tile(20, seed=0))):
        rec = closed_loop(plant, sd.closedloop.Replay(np.zeros((5, plant.action_space.shape[0]))), 5, seed=0)
        assert rec.u_names == data.u_names
        assert sd.merge(data, rec).Ne == 2
    # Gymnasium's plant frames are from_gymnasium's (test above), whose records carry the default
    # names; the suite's gym-pendulum records invert the frames (another camera) and are named
    # "torque": the plant's records merge with the first and not with the second
    from sysid_deep.plants import GymPendulumPlant
    assert GymPendulumPlant.u_names is None and SYSTEMS["gym-pendulum"].u_names == ("torque",)


def test_closed_loop_keeps_its_record_on_ctrl_c():
    data = pendulum(20, seed=1)
    full = closed_loop(PendulumPlant(max_torque=100.0), replay(data.u), 20, seed=0)

    def interrupting(obs, info, it=iter(data.u), calls=[0]):
        calls[0] += 1
        if calls[0] == 8:
            raise KeyboardInterrupt
        return next(it)

    with pytest.warns(RuntimeWarning, match=r"interrupted \(Ctrl-C\) after 7 steps"):
        part = closed_loop(PendulumPlant(max_torque=100.0), interrupting, 20, seed=0)
    assert part.N == 7
    np.testing.assert_array_equal(part.frames, full.frames[:7])
    np.testing.assert_array_equal(part.u, full.u[:7])


class _NaNAfter(PendulumPlant):
    def __init__(self, k):
        super().__init__()
        self.k = k

    def _render(self):
        frame = super()._render()
        return frame * np.nan if self._steps is not None and self._steps >= self.k else frame


def test_closed_loop_stops_on_a_nan_frame():
    with pytest.warns(RuntimeWarning, match="frame after step 4 contains NaN"):
        rec = closed_loop(_NaNAfter(5), None, 20, seed=0)
    assert rec.N == 5 and np.all(np.isfinite(rec.frames))


def test_learning_loop_keeps_what_it_learnt_on_ctrl_c(bar_plant):
    calls = []

    def make_controller(model, data):
        calls.append(data.lengths)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return MPC(model, render_pendulum([0.0], 15, 6.0)[0], 3, data=data)

    with pytest.warns(RuntimeWarning, match="interrupted"):
        res = learn_to_control(
            bar_plant, make_controller, goal=lambda s: abs(wrap_angle(s[0])) < 0.5, n_episodes=3,
            episode_steps=10, excitation_steps=60, validation_steps=30, excitation_hold=3, verbose=0,
            identify_options=dict(pca_components=6, hidden=(6, 4), max_iter=15))
    assert res.interrupted and len(res.episodes) == 1
    # the second model was identified on the excitation plus episode 1, each a record of its own
    assert calls == [(60,), (60, 10)]
    assert res.data.lengths == (60, 10) and res.episodes[0].n_frames == 90
    np.testing.assert_array_equal(res.data.getexp(1).frames, res.episodes[0].data.frames)
    assert 0.0 <= res.episodes[0].goal_fraction <= 1.0


class _StopsAt:
    """A zero-torque controller that, ``at`` steps into each episode, raises ``KeyboardInterrupt``
    (the user's Ctrl-C) or returns NaN (a fault: ``closed_loop`` stops the episode)."""

    def __init__(self, at, how):
        self.at, self.how, self.t = at, how, 0

    def reset(self):
        self.t = 0

    def __call__(self, obs, info):
        self.t += 1
        if self.t > self.at and self.how == "ctrl-c":
            raise KeyboardInterrupt
        return np.full(1, np.nan) if self.t > self.at else np.zeros(1)


_TINY = dict(pca_components=6, hidden=(6, 4), max_iter=5)


def test_learning_loop_ctrl_c_during_an_episode_returns_every_record(bar_plant):
    # closed_loop swallows the Ctrl-C and returns the 3 samples before it; the loop must
    # stop there, not train on a record shorter than the model needs (order 2 + loss_horizon 4 + 1)
    with pytest.warns(RuntimeWarning, match=r"learning interrupted \(Ctrl-C\) after 1 episodes"):
        res = learn_to_control(bar_plant, lambda m, d: _StopsAt(3, "ctrl-c"), goal=lambda s: True, n_episodes=3,
                               episode_steps=20, excitation_steps=60, validation_steps=30, verbose=0,
                               identify_options=_TINY)
    assert res.interrupted and res.model is not None and len(res.episodes) == 1
    assert res.episodes[0].data.N == 3 and res.episodes[0].states.shape == (3, 2)
    assert res.data.lengths == (60,)  # the records the model was identified on
    assert res.n_interaction == 60 + 30 + 3


def test_closed_loop_ctrl_c_before_the_first_sample_propagates(bar_plant):
    with pytest.raises(KeyboardInterrupt):
        closed_loop(bar_plant, _StopsAt(0, "ctrl-c"), 10, seed=0)
    with pytest.warns(RuntimeWarning, match="interrupted"):
        rec, info = closed_loop(bar_plant, _StopsAt(2, "ctrl-c"), 10, seed=0, return_info=True)
    assert rec.N == 2 and info["interrupted"] and info["stopped"] == "interrupted (Ctrl-C) after 2 steps"
    assert not closed_loop(bar_plant, None, 3, seed=0, return_info=True)[1]["interrupted"]


def test_learning_loop_keeps_a_short_episode_out_of_the_training_data(bar_plant, monkeypatch):
    import sysid_deep.api

    seen, real = [], sysid_deep.api.identify

    def spy(data, **kw):
        seen.append(data.lengths if isinstance(data, sd.MultiExperiment) else (data.N,))
        return real(data, **kw)

    monkeypatch.setattr(sysid_deep.api, "identify", spy)
    with pytest.warns(RuntimeWarning, match=r"episode 1 stopped after 3 samples .*fewer than the 7 the model "
                                            r"needs \(order=2 and loss_horizon=4\): kept in its Episode, not trained on"):
        res = learn_to_control(bar_plant, lambda m, d: _StopsAt(3, "nan"), goal=lambda s: True, n_episodes=2,
                               episode_steps=20, excitation_steps=60, validation_steps=30, verbose=0,
                               identify_options=_TINY)
    assert not res.interrupted and [e.data.N for e in res.episodes] == [3, 3]
    assert seen == [(60,), (60,)] and res.data.lengths == (60,)
    assert res.n_interaction == 60 + 30 + 3 + 3


@pytest.mark.parametrize("method, opts, want", [
    ("joint", dict(order=3, loss_horizon=5, pca_components=4, hidden=(4, 3), max_iter=2), (9, "order=3 and loss_horizon=5")),
    ("naive", {}, (2, "one step of dynamics")),
    ("n4sid", {}, (4, "the automatic block_rows >= 2")),
    ("n4sid", dict(block_rows=10, pca_components=2), (20, "block_rows=10")),
    ("n4sid", dict(order=6, pca_components=3),
     (6, "the automatic block_rows >= 3 for order=6 with pca_components=3")),
    ("n4sid", dict(order=4, pca_components=None), (4, "the automatic block_rows >= 2")),
])
def test_min_record_length_is_what_identify_refuses(method, opts, want, bar_data):
    """A record of ``need - 1`` samples beside long ones is refused by identify, one of ``need`` is not."""
    from sysid_deep.registry import min_record_length

    need, why = min_record_length(method, **opts)
    assert (need, why) == want
    from conftest import rotating_bar

    long, short = bar_data
    if opts.get("pca_components", 10) is None:  # 16 outputs, none reduced
        long, short = rotating_bar(200, size=4, seed=0), rotating_bar(20, size=4, seed=1)
    opts = {**opts, "verbose": 0} if method == "joint" else opts
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(sd.DataError, match=rf"data\[1\] has N={need - 1} samples?"):
            sd.identify(sd.merge(long, short[:need - 1]), method=method, **opts)
        sd.identify(sd.merge(long, short[:need]), method=method, **opts)  # need samples are enough


def test_min_record_length_refuses_unknown_options():
    from sysid_deep.registry import min_record_length

    with pytest.raises(TypeError, match="unknown option"):
        min_record_length("joint", loss_horizn=3)


@pytest.mark.parametrize("kwargs, match", [
    ({"excitation_steps": 205, "excitation_restarts": 100},
     r"excitation_restarts=100 cuts excitation_steps=205 into pieces the last of which has 5 samples; the model "
     r"\(order=2 and loss_horizon=4\) needs records of at least 7"),
    ({"validation_steps": 103, "excitation_restarts": 50}, r"excitation_restarts=50 cuts validation_steps=103"),
    ({"excitation_restarts": 5}, r"excitation_restarts=5 cuts excitation_steps=60 into pieces the last of which has 5"),
    ({"excitation_steps": 6}, r"excitation_steps=6 is too short: the model \(order=2 and loss_horizon=4\) needs "
                              r"records of at least 7 samples"),
    ({"validation_steps": 3, "identify_options": {**_TINY, "order": 1, "loss_horizon": 2}},
     r"validation_steps=3 is too short: the model \(order=1 and loss_horizon=2, and 9 for 8-step "
     r"predictions with order=1\) needs records of at least 9"),
    # long enough to train on (7) but not for compare's horizons 1..8 (order 2 + 8)
    ({"validation_steps": 28, "excitation_restarts": 20},
     r"excitation_restarts=20 cuts validation_steps=28 into pieces the last of which has 8 samples; the model "
     r"\(order=2 and loss_horizon=4, and 10 for 8-step predictions with order=2\) needs records of at least 10"),
    ({"episode_steps": 6}, r"episode_steps=6 is too short to train on"),
    ({"identify_options": {**_TINY, "subsequence_length": 5}},
     r"subsequence_length=5 is too short for order=2 and loss_horizon=4: need at least 7"),
    ({"identify_options": {"loss_horizon": 0}}, r"loss_horizon"),
])
def test_learning_loop_checks_the_record_lengths_before_any_interaction(kwargs, match, bar_plant, monkeypatch):
    import sysid_deep.closedloop

    def no_work(*args, **kw):
        raise AssertionError("learn_to_control ran the plant before checking its arguments")

    monkeypatch.setattr(sysid_deep.closedloop, "closed_loop", no_work)
    args = {"n_episodes": 2, "episode_steps": 20, "excitation_steps": 60, "validation_steps": 30,
            "identify_options": _TINY, **kwargs}
    with pytest.raises(ValueError, match=match):
        learn_to_control(bar_plant, lambda m, d: None, goal=lambda s: True, verbose=0, **args)
    # one episode is never trained on: it may be as short as the user likes
    if kwargs == {"episode_steps": 6}:
        with pytest.raises(AssertionError, match="ran the plant"):
            learn_to_control(bar_plant, lambda m, d: None, goal=lambda s: True, verbose=0, **{**args, "n_episodes": 1})


def test_learning_loop_identifies_on_its_records_merged_never_joined(bar_plant, monkeypatch):
    """Every model of the loop trains on the excitation's pieces and the episodes as records of their own.

    The data reaching ``identify`` must be the MultiExperiment built by hand from the
    loop's records (so no training window spans a restart of the plant), and the
    held-out pieces too; the FIT is scored on every piece on its own.
    """
    import sysid_deep.api
    from sysid_deep.closedloop import Replay, random_excitation

    seen, real = [], sysid_deep.api.identify

    def spy(data, **kw):
        seen.append((data, kw["validation_data"]))
        return real(data, **kw)

    monkeypatch.setattr(sysid_deep.api, "identify", spy)
    res = learn_to_control(
        bar_plant, lambda m, d: MPC(m, render_pendulum([0.0], 15, 6.0)[0], 3, data=d), goal=lambda s: True,
        n_episodes=2, episode_steps=8, excitation_steps=50, validation_steps=40, excitation_restarts=20,
        excitation_hold=3, seed=4, verbose=0, identify_options=dict(pca_components=6, hidden=(6, 4), max_iter=10))
    # by hand: pieces of 20, 20, 10 samples seeded 4, 24, 44 (validation: 10004, 10024)
    pieces = [closed_loop(bar_plant, Replay(random_excitation(bar_plant, n, s, 3)), n, seed=s)
              for n, s in ((20, 4), (20, 24), (10, 44))]
    held = [closed_loop(bar_plant, Replay(random_excitation(bar_plant, 20, s, 3)), 20, seed=s)
            for s in (10004, 10024)]
    hand = [sd.merge(*pieces), sd.merge(*pieces, res.episodes[0].data)]
    assert len(seen) == 2
    for (data, valid), want in zip(seen, hand):
        assert isinstance(data, sd.MultiExperiment) and data.lengths == want.lengths
        for got, rec in zip(data, want):
            np.testing.assert_array_equal(got.frames, rec.frames)
            np.testing.assert_array_equal(got.u, rec.u)
        assert valid.lengths == (20, 20)
        for got, rec in zip(valid, held):
            np.testing.assert_array_equal(got.frames, rec.frames)
    np.testing.assert_allclose(res.episodes[-1].fit, sd.compare(sd.merge(*held), res.model,
                                                                horizons=range(1, 9)).fit["joint"])


def test_learning_loop_starts_excitation_pieces_where_excitation_reset_says(bar_plant):
    from sysid_deep.closedloop import Replay

    starts = {30: {"state": [0.25, 0.0]}}
    ramp = np.linspace(-1.0, 1.0, 30)[:, None]

    def reset(seed):
        return starts.get(seed)

    class Spy:  # the controller of the one episode: its first model is all this test needs
        def reset(self):
            pass

        def __call__(self, obs, info):
            return np.zeros(1)

    res = learn_to_control(bar_plant, lambda m, d: Spy(), goal=lambda s: True, n_episodes=1, episode_steps=5,
                           excitation_steps=60, validation_steps=30, excitation_restarts=30,
                           excitation=lambda plant, n, s: ramp[:n], excitation_reset=reset, seed=0,
                           verbose=0, identify_options=dict(pca_components=6, hidden=(6, 4), max_iter=5))
    at_rest = closed_loop(bar_plant, Replay(ramp), 30, options=starts[30])
    random_start = closed_loop(bar_plant, Replay(ramp), 30, seed=0)
    assert not np.array_equal(at_rest.frames[0], random_start.frames[0])
    np.testing.assert_array_equal(res.data.getexp(1).frames, at_rest.frames)
    np.testing.assert_array_equal(res.data.getexp(0).frames, random_start.frames)
    with pytest.raises(TypeError, match="excitation_reset must be None or a callable"):
        learn_to_control(bar_plant, lambda m, d: Spy(), goal=lambda s: True, excitation_reset={"state": [0, 0]})


def test_near_top_excitation_rests_every_other_piece_near_upright():
    from sysid_deep.closedloop import square_wave_excitation
    from sysid_deep.control_tasks import NearTopExcitation

    plant = PendulumPlant(max_torque=2.0)
    ex = NearTopExcitation(pieces=50, angle=0.4, speed=0.5, torque=1.0, hold=2)
    assert [ex.near_top(s) for s in (0, 50, 100, 150, 10_050)] == [False, True, False, True, True]
    assert ex.reset_options(0) is None
    th, om = ex.reset_options(50)["state"]
    assert abs(th) <= 0.4 and abs(om) <= 0.5
    u = ex(plant, 9, 50)[:, 0]
    assert u.shape == (9,) and np.abs(u).max() <= 1.0
    np.testing.assert_array_equal(u[0:8:2], u[1:9:2])  # held 2 samples
    np.testing.assert_array_equal(ex(plant, 40, 100), square_wave_excitation(plant, 40, 100))


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"angle": -0.1}, ValueError, r"angle must be >= 0 and finite, got -0.1"),
    ({"angle": np.nan}, ValueError, r"angle must be >= 0 and finite, got nan"),
    ({"speed": -1.0}, ValueError, r"speed must be >= 0 and finite"),
    ({"speed": np.inf}, ValueError, r"speed must be >= 0 and finite, got inf"),
    ({"torque": 0.0}, ValueError, r"torque must be > 0 and finite, got 0.0"),
    ({"torque": np.nan}, ValueError, r"torque must be > 0 and finite, got nan"),
    ({"torque": "1"}, TypeError, r"torque must be a real number, got str"),
    ({"pieces": 0}, ValueError, r"pieces must be an int >= 1"),
])
def test_near_top_excitation_refuses_bad_arguments(kwargs, exc, match):
    from sysid_deep.control_tasks import NearTopExcitation

    with pytest.raises(exc, match=match):
        NearTopExcitation(**kwargs)


def _tiny_swing_up(plant, **kw):
    from sysid_deep import control_tasks

    return control_tasks.gym_swing_up(0, horizon=3, n_episodes=1, episode_steps=4, excitation_steps=80,
                                      validation_steps=20, excitation_restarts=20, plant=plant, return_learning=True,
                                      identify_options=dict(_TINY, max_iter=3), verbose=0, **kw)


def test_gym_swing_up_on_a_given_plant_returns_its_learning():
    pytest.importorskip("gymnasium")
    pytest.importorskip("pygame")
    from sysid_deep.control_tasks import swing_up_controller
    from sysid_deep.plants import GymPendulumPlant

    plant = GymPendulumPlant(max_episode_steps=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        summary, res, target = _tiny_swing_up(plant)
    # the target is the frame of the arm upright at rest; the plant given is left open
    np.testing.assert_array_equal(target, plant.reset(options={"state": [0.0, 0.0]})[0])
    assert res.data.lengths == (20, 20, 20, 20) and res.validation.lengths == (20,)
    assert len(res.episodes) == 1 and res.episodes[0].data.N == 4
    assert summary["frames_total"] == res.n_interaction == 80 + 20 + 4
    # 4 steps from hanging at rest cannot bring the arm up: no ratio to the oracle's 0
    assert summary["oracle_goal_fraction"] == 0.0 and np.isnan(summary["last_ratio"])
    assert set(summary["fit_held_out"]) == {"joint", "n4sid", "naive"}
    ctrl = swing_up_controller(res.model, res.data, target, horizon=3, R=0.5, disturbance_gain=0.25)
    assert ctrl.horizon == 3 and ctrl.model is res.model and ctrl.disturbance_gain == 0.25
    np.testing.assert_array_equal(np.ravel(ctrl.bounds_), [-2.0, 2.0])
    np.testing.assert_array_equal(np.ravel(ctrl.R_), [0.5])
    u = ctrl(plant.reset(options={"state": [np.pi, 0.0]})[0], {})
    assert u.shape == (1,) and abs(u[0]) <= 2.0
    # further MPC settings reach the MPC; the swing-up's own are not given twice
    rti = swing_up_controller(res.model, res.data, target, horizon=3, method="rti", max_iter=2)
    assert rti.method == "rti" and rti.max_iter == 2
    with pytest.raises(TypeError, match="bounds"):
        swing_up_controller(res.model, res.data, target, bounds=(-1.0, 1.0))


def test_gym_swing_up_counts_each_frame_once_after_ctrl_c(monkeypatch):
    # Ctrl-C 2 steps into the first of two episodes: the 2 samples count once in frames_total
    pytest.importorskip("gymnasium")
    pytest.importorskip("pygame")
    from sysid_deep import control_tasks
    from sysid_deep.plants import GymPendulumPlant

    monkeypatch.setattr(control_tasks, "swing_up_controller", lambda *a, **k: _StopsAt(2, "ctrl-c"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        summary, res, _ = _tiny_swing_up(GymPendulumPlant(max_episode_steps=None), excitation="near-top")
    assert res.interrupted and [e.data.N for e in res.episodes] == [2]
    assert res.data.lengths == (20, 20, 20, 20) and summary["frames_total"] == 80 + 20 + 2


def test_servo_learning_identifies_on_its_episodes_as_records_of_their_own(small_deep, bar_data, monkeypatch):
    """Each round's data is the MultiExperiment of the first record and every episode, built by hand."""
    import sysid_deep.api
    from sysid_deep import control_tasks

    train = bar_data[0]
    episodes, seen = [], []

    class Stub:
        def reset(self):
            pass

    def fake_loop(plant, ctrl, n, options, return_info):
        k = len(episodes)
        rec = train[k:k + n]  # a different stretch for every episode
        episodes.append(rec)
        return rec, {"state": np.zeros((n, 2)), "interrupted": False}

    def fake_identify(data, **kw):
        seen.append(data)
        return small_deep

    monkeypatch.setattr(control_tasks, "servo_data", lambda n, seed: train)
    monkeypatch.setattr(control_tasks, "MPC", lambda *a, **k: Stub())
    monkeypatch.setattr(control_tasks, "closed_loop", fake_loop)
    monkeypatch.setattr(control_tasks, "torque_step_test", lambda deep: {"median_abs_error_deg": 0.0})
    monkeypatch.setattr(sysid_deep.api, "identify", fake_identify)
    _, out, history = control_tasks.servo_learning(small_deep, train, rounds=2, pairs=3, n_steps=12, verbose=0)
    hand = [sd.merge(train, *episodes[:3]), sd.merge(train, *episodes)]
    assert [h["frames"] for h in history] == [120 + 36, 120 + 72]
    for data, want in zip(seen + [out], hand + hand[-1:]):
        assert isinstance(data, sd.MultiExperiment) and data.lengths == want.lengths
        assert all(a is b for a, b in zip(data, want))  # the records themselves, none joined


def test_servo_learning_error_targets_never_score_a_frame_across_a_join():
    # a model wrong at every frame it predicts: with pairs = every scored frame, the draw
    # is all of them; the first 8 frames of each record have no prediction (they would
    # be scored from the record before had the records been joined)
    from sysid_deep.control_tasks import _round_targets

    rng = np.random.default_rng(5)
    a, b = (sd.IdData(rng.random((n, 15, 15)), rng.random((n, 1)), 0.1) for n in (20, 14))
    calls = []

    class Model:
        def predict(self, data, horizon):
            calls.append(data.N)
            pred = 1.0 - data.frames
            pred[:8] = np.nan
            return pred

    plant = PendulumPlant(size=15, max_torque=2)
    _, _, images = _round_targets("error", Model(), sd.merge(a, b), 12 + 6, np.random.default_rng(0), plant)
    frames = np.concatenate([a.frames, b.frames])
    picked = sorted(int(np.flatnonzero([np.array_equal(im, f) for f in frames])[0]) for im in images)
    assert calls == [20, 14]
    assert picked == list(range(8, 20)) + list(range(28, 34))


def test_mpc_and_lqr_read_merged_training_records_as_their_samples_together(small_deep, bar_data):
    # the default bounds and feature weight do not depend on the order of the samples
    from sysid_deep.mpc import LQR

    a, b = bar_data
    merged, joined = sd.merge(a, b), sd.merge(a, b).joined()
    target = a.frames[40]
    m1, m2 = MPC(small_deep, target, 3, data=merged), MPC(small_deep, target, 3, data=joined)
    np.testing.assert_array_equal(np.asarray(m1.bounds_), np.asarray(m2.bounds_))
    assert float(np.asarray(m1.Q_).ravel()[0]) == float(np.asarray(m2.Q_).ravel()[0])
    assert float(np.asarray(m1.Q_).ravel()[0]) != float(np.asarray(MPC(small_deep, target, 3, data=a).Q_).ravel()[0])
    np.testing.assert_array_equal(LQR(small_deep, target, data=merged).K_, LQR(small_deep, target, data=joined).K_)
    with pytest.raises(TypeError, match="data must be the training IdData or MultiExperiment"):
        MPC(small_deep, target, 3, data=a.frames)


def test_gym_oracle_swings_up_from_hanging_at_rest():
    """Hanging at rest is a stationary point of the swing-up NLP; the warm start must not keep it there.

    Gymnasium's Pendulum-v1 cannot be lifted directly (|u| <= 2 < m g l / 2 = 5), so the
    oracle pumps energy and is upright after about 60-75 of the 200 steps, then holds.
    """
    pytest.importorskip("pygame")
    pytest.importorskip("gymnasium")
    from sysid_deep.mpc import gym_pendulum_oracle
    from sysid_deep.plants import GymPendulumPlant

    plant = GymPendulumPlant(size=(15, 15), max_episode_steps=None)
    _, info = closed_loop(plant, gym_pendulum_oracle(plant, 30), 200, options={"state": [np.pi, 0.0]},
                          return_info=True)
    plant.close()
    upright = np.abs(wrap_angle(info["state"][:, 0])) < np.pi / 6
    assert 0.55 <= upright.mean() <= 0.8 and upright[-50:].all()


def test_square_wave_excitation_alternates_full_amplitude():
    from sysid_deep.closedloop import square_wave_excitation

    u = square_wave_excitation(PendulumPlant(max_torque=2.0), 500, seed=3, half_period=(8, 25))[:, 0]
    assert u.shape == (500,) and set(np.unique(u)) == {-2.0, 2.0}
    edges = np.flatnonzero(np.diff(u)) + 1
    lengths = np.diff(np.r_[0, edges])  # every complete half-wave (the last one may be cut)
    assert lengths.min() >= 8 and lengths.max() <= 25
    np.testing.assert_array_equal(square_wave_excitation(PendulumPlant(), 50, seed=3)[:, 0],
                                  square_wave_excitation(PendulumPlant(), 50, seed=3)[:, 0])
    with pytest.raises(ValueError, match="half_period"):
        square_wave_excitation(PendulumPlant(), 10, half_period=(5, 2))


def test_square_wave_pumps_a_pendulum_that_a_held_torque_cannot_lift():
    """Pendulum-v1's equations: |u| <= 2 holds the arm at most asin(6 / 15) = 23.6 degrees from hanging.

    A torque held at the bound never lifts it past twice that (the overshoot of an
    undamped pendulum released into a constant torque); the square wave near the
    natural half-period (pi / sqrt(15) s = 16 samples) pumps it past horizontal.
    """
    from sysid_deep.closedloop import square_wave_excitation

    def peak(u):  # the largest angle from hanging, Gymnasium's Euler step
        th, thd, out = np.pi, 0.0, 0.0
        for a in u:
            thd = np.clip(thd + (15 * np.sin(th) + 3 * a) * 0.05, -8, 8)
            th += thd * 0.05
            out = max(out, abs(wrap_angle(th - np.pi)))
        return out

    assert peak(np.full(200, 2.0)) <= 2 * np.arcsin(0.4) + 0.05
    assert peak(square_wave_excitation(PendulumPlant(max_torque=2.0), 200, seed=0, half_period=(14, 18))[:, 0]) \
        > np.pi / 2


@pytest.mark.parametrize("args, kwargs, exc, match", [
    ((PendulumPlant(), 10), {"half_period": (7.9, 25)}, TypeError, r"half_period\[0\] must be an int >= 1, got 7.9"),
    ((PendulumPlant(), 10), {"half_period": (8, 25.0)}, TypeError, r"half_period\[1\] must be an int >= 1"),
    ((PendulumPlant(), 10), {"half_period": (0, 5)}, ValueError, r"half_period\[0\] must be an int >= 1, got 0"),
    ((PendulumPlant(), 10), {"half_period": (5, 2)}, ValueError, r"half_period must have lo <= hi, got \(5, 2\)"),
    ((PendulumPlant(), 10), {"half_period": 8}, TypeError, r"half_period must be a pair \(lo, hi\) of ints, got 8"),
    ((PendulumPlant(), 10), {"half_period": (1, 2, 3)}, TypeError, r"half_period must be a pair"),
    ((PendulumPlant(), 0), {}, ValueError, r"n_steps must be an int >= 1, got 0"),
    ((PendulumPlant(), 10.0), {}, TypeError, r"n_steps must be an int >= 1, got 10.0"),
    ((None, 10), {}, TypeError, r"plant must have the Gymnasium Env API"),
])
def test_square_wave_excitation_refuses_bad_arguments(args, kwargs, exc, match):
    from sysid_deep.closedloop import square_wave_excitation

    with pytest.raises(exc, match=match):
        square_wave_excitation(*args, **kwargs)


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"deep": "model"}, TypeError, r"deep must be a fitted DeepDynamicalModel, got str"),
    ({"deep": sd.DeepDynamicalModel()}, sd.NotFittedError, r"not fitted"),
    ({"train": np.zeros((5, 4, 4))}, TypeError, r"train must be the deep model's training IdData"),
    ({"rounds": 0}, ValueError, r"rounds must be an int >= 1, got 0"),
    ({"pairs": 2.5}, TypeError, r"pairs must be an int >= 1, got 2.5"),
    ({"horizon": 0}, ValueError, r"horizon must be an int >= 1"),
    ({"n_steps": -3}, ValueError, r"n_steps must be an int >= 1"),
    ({"n_steps": 5}, ValueError, r"n_steps=5 is too short to train on: the model \(order=2 and loss_horizon=4\) "
                                 r"needs records of at least 7 samples"),
    ({"seed": -1}, ValueError, r"seed must be an int >= 0"),
    ({"bounds": 2.0}, TypeError, r"bounds must be a pair \(lo, hi\) of numbers or of 1 numbers each, got 2.0"),
    ({"bounds": (-1.0, 1.0, 2.0)}, TypeError, r"bounds must be a pair \(lo, hi\)"),
    ({"bounds": (0.5, 2.0)}, ValueError, r"bounds must contain 0 \(the input at rest\)"),
    ({"bounds": (2.0, -2.0)}, ValueError, r"bounds must have lo < hi"),
    ({"bounds": (-np.inf, 2.0)}, ValueError, r"bounds must be finite"),
    ({"R": -1e-3}, ValueError, r"R must be >= 0 and finite"),
    ({"dither": -0.5}, ValueError, r"dither must be >= 0 and finite"),
    ({"disturbance_gain": 1.5}, ValueError, r"disturbance_gain must be in \[0, 1\], got 1.5"),
    ({"disturbance_gain": "0.5"}, TypeError, r"disturbance_gain must be a real number"),
    ({"targets": "worst"}, ValueError, r"targets must be one of .*'random'.*got 'worst'"),
    ({"candidates": 0}, ValueError, r"candidates must be an int >= 1, got 0"),
    ({"candidates": 1.5}, TypeError, r"candidates must be an int >= 1, got 1.5"),
])
def test_servo_learning_refuses_bad_arguments_before_any_work(kwargs, exc, match, small_deep, bar_data, monkeypatch):
    from sysid_deep import control_tasks

    def no_work(*args, **kw):
        raise AssertionError("servo_learning started work before checking its arguments")

    monkeypatch.setattr(control_tasks, "servo_data", no_work)
    monkeypatch.setattr(control_tasks, "closed_loop", no_work)
    args = {"deep": small_deep, "train": bar_data[0], **kwargs}
    with pytest.raises(exc, match=match):
        control_tasks.servo_learning(args.pop("deep"), args.pop("train"), verbose=0, **args)


def test_learning_loop_refuses_a_bad_excitation(bar_plant):
    with pytest.raises(TypeError, match="excitation must be None or a callable"):
        learn_to_control(bar_plant, lambda m, d: None, goal=lambda s: True, excitation="square")


def test_gym_swing_up_refuses_an_unknown_excitation_before_any_work(monkeypatch):
    # refused by name before the plant is built or the oracle's episode runs (no gymnasium needed)
    from sysid_deep import control_tasks

    def no_plant(*args, **kwargs):
        raise AssertionError("the plant was built before the excitation was checked")

    monkeypatch.setattr(control_tasks, "GymPendulumPlant", no_plant)
    with pytest.raises(ValueError, match=r"excitation must be one of \('square', 'random', 'near-top'\), got 'sine'"):
        control_tasks.gym_swing_up(excitation="sine", verbose=0)


def _frame_record(N=6, shape=(4, 5), nu=1, Ts=0.1, seed=0):
    rng = np.random.default_rng(seed)
    return sd.IdData(rng.random((N,) + shape), rng.random((N, nu)) if nu else None, Ts)


def test_concatenate_lays_records_end_to_end():
    from sysid_deep.closedloop import concatenate

    a, b = _frame_record(6, seed=1), _frame_record(4, seed=2)
    c = concatenate((a, b))
    assert c.N == 10 and c.Ts == a.Ts
    np.testing.assert_array_equal(c.frames, np.concatenate([a.frames, b.frames]))
    np.testing.assert_array_equal(c.u, np.concatenate([a.u, b.u]))


@pytest.mark.parametrize("records, exc, match", [
    ([], sd.DataError, "at least one record"),
    (5, TypeError, "records must be a sequence of IdData"),
    ("ab", TypeError, "records must be a sequence of IdData"),
    ([np.zeros((3, 4, 5))], TypeError, "records must be a sequence of IdData"),
    ([_frame_record(), _frame_record(Ts=0.2)], sd.DataError, r"records\[1\] has sample time Ts=0.2"),
    ([_frame_record(), _frame_record(shape=(5, 4))], sd.DataError, r"records\[1\] has frames \(5, 4\)"),
    ([_frame_record(), _frame_record(nu=2)], sd.DataError, r"records\[1\] has nu=2 inputs"),
    ([_frame_record(nu=0)], sd.DataError, r"records\[0\] must hold frames with inputs"),
])
def test_concatenate_refuses_records_that_do_not_join(records, exc, match):
    from sysid_deep.closedloop import concatenate

    with pytest.raises(exc, match=match):
        concatenate(records)


def test_reset_leaves_the_last_episodes_disturbance_estimate_alone():
    # what a caller kept of an episode (its final disturbance estimate) is not zeroed by
    # the next reset; the controller itself starts again from no disturbance
    mpc, _, _ = _offset_free_run(disturbance_gain=0.5)
    kept = mpc.disturbance_
    before = kept.copy()
    mpc.reset()
    np.testing.assert_array_equal(kept, before)
    assert np.abs(before).max() > 1e-3
    assert not np.any(mpc.disturbance_) and not np.any(mpc.problem_.d) and not np.any(mpc.problem_.u_ref)


def test_dithered_controller_keeps_the_frame_check_of_the_one_it_wraps():
    # servo_learning wraps its MPC to add the dither; closed_loop must still refuse a
    # plant whose frames are not the model's (the MPC's frame_shape), not run blind
    from sysid_deep.control_tasks import _Dithered

    class Expects9x9:
        frame_shape = (9, 9)

        def reset(self):
            pass

        def __call__(self, obs, info):
            return np.zeros(1)

    dithered = _Dithered(Expects9x9(), np.zeros((5, 1)), (-2.0, 2.0))
    with pytest.raises(sd.DataError, match=r"plant gives frames of shape \(51, 51\), the controller's model expects \(9, 9\)"):
        closed_loop(PendulumPlant(), dithered, 5)


def test_servo_learning_dither_has_its_own_random_stream(small_deep, bar_data, monkeypatch):
    # dither on/off is a clean ablation: the (start, target) pairs of every round are the
    # same either way, and the dither's torques are held levels within [-dither, dither]
    import sysid_deep.api
    from sysid_deep import control_tasks

    train = bar_data[0]
    seen = []

    class Stub:
        def reset(self):
            pass

    def fake_loop(plant, ctrl, n, options, return_info):
        levels = getattr(ctrl, "levels", None)
        seen[-1].append((options["state"][0], None if levels is None else levels[:, 0].copy()))
        return train[:n], {"state": np.zeros((n, 2)), "interrupted": False}

    monkeypatch.setattr(control_tasks, "servo_data", lambda n, seed: train)
    monkeypatch.setattr(control_tasks, "MPC", lambda *a, **k: Stub())
    monkeypatch.setattr(control_tasks, "closed_loop", fake_loop)
    monkeypatch.setattr(control_tasks, "torque_step_test", lambda deep: {"median_abs_error_deg": 0.0})
    monkeypatch.setattr(sysid_deep.api, "identify", lambda *a, **k: small_deep)
    for dither in (0.0, 0.7, 0.0, 0.7):
        seen.append([])
        control_tasks.servo_learning(small_deep, train, rounds=2, pairs=3, n_steps=12, dither=dither, verbose=0)
    starts = [[s for s, _ in run] for run in seen]
    assert len(starts[0]) == 6 and len(set(starts[0])) == 6
    assert starts[0] == starts[1] == starts[2] == starts[3]
    for (_, a), (_, b) in zip(seen[1], seen[3]):  # the same seed draws the same dither
        np.testing.assert_array_equal(a, b)
    levels = np.array([lv for _, lv in seen[1]])
    assert levels.shape == (6, 12) and np.abs(levels).max() <= 0.7 and np.abs(levels).max() > 0.3
    np.testing.assert_array_equal(levels[:, :5], levels[:, :1].repeat(5, axis=1))  # held 5 samples
    assert all(lv is None for _, lv in seen[0])


def test_a_casadi_terminal_weight_is_the_number_it_holds():
    # a DM weight went through np.ndim, which warns (casadi's numpy dispatch); it is the
    # same weight as the float
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * u)])
    h = ca.Function("h", [x], [x[0]])
    first = []
    for weight in (3.0, ca.DM(3.0)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            mpc = StateMPC(f, h, [1.0], 5, bounds=(-2, 2), Q=1.0, R=1e-2, terminal_weight=weight)
            first.append(mpc(None, {"state": [0.0, 0.0]}))
    np.testing.assert_array_equal(first[0], first[1])


@pytest.mark.parametrize("options", [dict(disturbance_gain=0.0), dict(disturbance_gain=0.5, steady_target=False)])
def test_state_mpc_refuses_an_lqr_terminal_without_its_steady_state(options):
    # the Riccati terminal is built at the offset-free steady state: without the
    # disturbance estimate or the steady target there is none to build it at
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * u)])
    h = ca.Function("h", [x], [x[0]])
    with pytest.raises(ValueError, match=r"terminal_weight must be a number, a matrix or 'lqr' \(with "
                                         r"disturbance_gain > 0 and steady_target, whose steady state it is built at\)"):
        StateMPC(f, h, [1.0], 5, bounds=(-2, 2), terminal_weight="lqr", **options)


@pytest.mark.parametrize("method", ["ipopt", "rti"])
@pytest.mark.parametrize("kind", ["ndarray", "matrix", "DM"])
def test_a_matrix_weight_of_any_type_is_a_quadratic_form(method, kind):
    """min (w - 1)^2 a + (w + 1)^2 b over w, as e' W e with W = diag(a, b): w* = (a - b) / (a + b).

    With a = 3, b = 1: w* = 1/2 and the cost there 3/4 + 9/4 = 3. A numpy array or
    matrix read as a number (``W * e'e``) would not even be a scalar cost; as a DM it
    is the quadratic form, exact in one Gauss-Newton step (the cost is quadratic).
    """
    from sysid_deep.mpc import _least_squares_nlpsol

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PendingDeprecationWarning)  # numpy's matrix class: what a user may still pass
        W = {"ndarray": np.diag, "matrix": lambda v: np.asmatrix(np.diag(v)), "DM": lambda v: ca.DM(np.diag(v))}[kind](
            [3.0, 1.0])
    w, p = ca.SX.sym("w"), ca.SX.sym("p", 0)
    solver = _least_squares_nlpsol("lsq", w, p, [(W, ca.vertcat(w - 1, w + 1))], None, method, None, 1e-10, None)
    sol = solver(x0=0.0, p=np.zeros(0), lbx=-np.inf, ubx=np.inf)
    np.testing.assert_allclose(float(sol["x"]), 0.5, atol=1e-8)
    np.testing.assert_allclose(float(sol["f"]), 3.0, atol=1e-8)


def test_disturbance_is_empty_exactly_when_no_controller_estimates_one(small_deep, bar_data):
    # size 0 says "no disturbance model" for every controller; with one, the size of what is measured
    f, h = linear_functions()
    train = bar_data[0]
    frame = train.frames[0]
    without = [MPC(small_deep, frame, 3, bounds=(-1, 1), data=train), StateMPC(f, h, [1.0, 0.0], 3, bounds=(-2, 2)),
               LQR(small_deep, frame, bounds=(-1, 1), data=train)]
    assert [c.disturbance_.shape for c in without] == [(0,)] * 3
    deep = MPC(small_deep, frame, 3, bounds=(-1, 1), data=train, disturbance_gain=0.5)
    state = StateMPC(f, h, [1.0, 0.0], 3, bounds=(-2, 2), disturbance_gain=0.5)
    assert deep.disturbance_.shape == (deep.ny,) and state.disturbance_.shape == (state.nx,)


@pytest.mark.parametrize("value, exc, match", [
    (1.5, ValueError, r"gain must be in \[0, 1\], got 1.5"),
    (-0.1, ValueError, r"gain must be in \[0, 1\], got -0.1"),
    (np.nan, ValueError, r"gain must be in \[0, 1\], got nan"),
    (True, TypeError, r"gain must be a real number"),
    ("0.5", TypeError, r"gain must be a real number"),
])
def test_check_unit_interval_refuses(value, exc, match):
    from sysid_deep.checks import check_unit_interval
    with pytest.raises(exc, match=match):
        check_unit_interval(value, "gain")


def test_check_unit_interval_keeps_both_ends():
    from sysid_deep.checks import check_unit_interval
    assert [check_unit_interval(v, "gain") for v in (0, 1, np.float32(0.25))] == [0.0, 1.0, 0.25]


def test_servo_learning_spread_targets_are_evenly_spaced_round_the_circle():
    from sysid_deep.control_tasks import _round_targets

    plant = PendulumPlant(max_torque=2)
    starts, angles, images = _round_targets("spread", None, None, 8, np.random.default_rng(3), plant)
    gaps = np.diff(np.sort(np.r_[angles, angles.min() + 2 * np.pi]))
    np.testing.assert_allclose(gaps, 2 * np.pi / 8, atol=1e-12)
    np.testing.assert_array_equal(images, render_pendulum(angles))
    assert starts.shape == (8,) and np.ptp(starts) > 0  # drawn, one per pair


def test_servo_learning_random_targets_draw_as_before_placements_existed():
    # session 6's rounds drew each pair as rng.uniform(-pi, pi, 2): (start, target) in turn;
    # the 'random' placement must draw exactly that, so its records are last session's
    from sysid_deep.control_tasks import _round_targets

    plant = PendulumPlant(max_torque=2)
    rng = np.random.default_rng(11)
    old = np.array([rng.uniform(-np.pi, np.pi, 2) for _ in range(6)])
    starts, angles, images = _round_targets("random", None, None, 6, np.random.default_rng(11), plant)
    np.testing.assert_array_equal(starts, old[:, 0])
    np.testing.assert_array_equal(angles, old[:, 1])
    np.testing.assert_array_equal(images, render_pendulum(old[:, 1]))


def test_servo_learning_error_targets_are_the_frames_the_model_predicts_wrong():
    # a model whose 8-step predictions are exact but at three frames: those three, and only
    # those, have a probability > 0 of being drawn; their angles (which only score the
    # episodes) are read back from the frames to within the readout's half grid step, 0.25 deg
    from sysid_deep.closedloop import Replay, random_excitation
    from sysid_deep.control_tasks import _round_targets

    plant = PendulumPlant(max_torque=2)
    train, info = closed_loop(plant, Replay(random_excitation(plant, 40, 2, 5)), 40, seed=2, return_info=True)
    wrong = [12, 25, 31]

    class Model:
        def predict(self, data, horizon):
            assert horizon == 8
            pred = data.frames.copy()
            pred[:8] = np.nan  # not defined before the horizon
            pred[wrong] = 1.0 - pred[wrong]
            return pred

    _, angles, images = _round_targets("error", Model(), train, 3, np.random.default_rng(0), plant)
    picked = [int(np.flatnonzero([np.array_equal(im, f) for f in train.frames])[0]) for im in images]
    assert sorted(picked) == wrong
    np.testing.assert_allclose(wrap_angle(angles - info["state"][picked, 0]), 0, atol=np.deg2rad(0.25))


class _CtrlCAtStep(PendulumPlant):
    """The bar plant whose ``at``-th step of all (counted across resets) raises ``KeyboardInterrupt``."""

    def __init__(self, at):
        super().__init__(size=15, length=6.0, width=1.4, max_torque=2.0)
        self.at, self.n = at, 0

    def step(self, action):
        self.n += 1
        if self.n == self.at:
            raise KeyboardInterrupt
        return super().step(action)


@pytest.mark.parametrize("at, kept, valid_kept, n_interaction", [
    (3, (), None, 2),              # a piece stopped 2 samples in: too short, left out
    (41, (20, 20), None, 40),      # Ctrl-C on the third piece's first step: it raises in closed_loop
    (85, (20, 20, 20), (20,), 84),  # in the validation record's second piece: 4 samples, left out
])
def test_learning_loop_ctrl_c_during_the_excitation_returns_every_record(at, kept, valid_kept, n_interaction):
    # the old loop ran on after closed_loop swallowed the Ctrl-C (a DataError for the 2-sample
    # piece after all the interaction) or lost every record to a bare KeyboardInterrupt
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = learn_to_control(_CtrlCAtStep(at), lambda m, d: _StopsAt(20, "nan"), goal=lambda s: True,
                               n_episodes=2, episode_steps=20, excitation_steps=60, validation_steps=30,
                               excitation_restarts=20, verbose=0, identify_options=_TINY)
    said = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert any("interrupted (Ctrl-C) during the excitation" in m for m in said)
    # a piece cut short by the Ctrl-C is named as left out; one raised on its first step has no samples
    assert any(re.search(r"a piece of \w+ stopped after \d+ samples .*: left out", m) for m in said) == (at != 41)
    assert res.interrupted and res.model is None and res.episodes == []
    assert (res.data.lengths if res.data is not None else ()) == kept
    assert (res.validation.lengths if res.validation is not None else None) == (valid_kept or None)
    assert res.n_interaction == n_interaction


class _NaNAtStep(_CtrlCAtStep):
    """The bar plant whose frame after its ``at``-th step of all is NaN."""

    def step(self, action):
        self.n += 1
        obs, *rest = PendulumPlant.step(self, action)
        return (obs * np.nan if self.n == self.at else obs), *rest


@pytest.mark.filterwarnings("ignore:closed loop stopped:RuntimeWarning")  # closed_loop's own note of the NaN
def test_learning_loop_leaves_a_nan_shortened_excitation_piece_out(monkeypatch):
    import sysid_deep.api

    seen, real = [], sysid_deep.api.identify

    def spy(data, **kw):
        seen.append(data.lengths)
        return real(data, **kw)

    monkeypatch.setattr(sysid_deep.api, "identify", spy)
    # the second piece's frame after its 3rd step is NaN: 3 samples, fewer than the 7 needed
    with pytest.warns(RuntimeWarning, match=r"a piece of excitation_steps stopped after 3 samples .*: left out"):
        res = learn_to_control(_NaNAtStep(23), lambda m, d: None, goal=lambda s: True, n_episodes=1,
                               episode_steps=5, excitation_steps=60, validation_steps=20, excitation_restarts=20,
                               verbose=0, identify_options=_TINY)
    assert not res.interrupted and seen == [(20, 20)] and res.data.lengths == (20, 20)
    assert res.n_interaction == 20 + 3 + 20 + 20 + 5


def _interrupt_the_third_training_run(monkeypatch):
    """Ctrl-C on the third optimizer run: ``minimize`` catches it and returns the model so far."""
    import sysid_deep.optimizers as opt

    calls = []
    for name in ("_run_bfgs", "_run_ipopt"):
        real = getattr(opt, name)

        def run(*a, _real=real, **kw):
            calls.append(1)
            if len(calls) == 3:
                raise KeyboardInterrupt
            return _real(*a, **kw)

        monkeypatch.setattr(opt, name, run)
    return calls


def test_learning_loop_stops_on_ctrl_c_in_a_restart_that_is_not_kept(bar_plant, monkeypatch):
    """Ctrl-C in the second restart of the first identification: the fit keeps the first,
    finished restart, and the loop must still stop."""
    import sysid_deep.optimizers as opt
    from sysid_deep.closedloop import training_interrupted

    calls, real = [], opt._run_bfgs

    def run(*a, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(opt, "_run_bfgs", run)
    with pytest.warns(RuntimeWarning, match=r"learning interrupted \(Ctrl-C\)"):
        res = learn_to_control(bar_plant, lambda m, d: None, goal=lambda s: True, n_episodes=3, episode_steps=10,
                               excitation_steps=60, validation_steps=30, verbose=0,
                               identify_options={**_TINY, "n_restarts": 2})
    assert res.interrupted and res.episodes == [] and training_interrupted(res.model)
    assert res.model.interrupted_ and len(res.model.restart_scores_) == 2


def test_learning_loop_stops_on_ctrl_c_in_an_identification(bar_plant, monkeypatch):
    from sysid_deep.closedloop import training_interrupted

    _interrupt_the_third_training_run(monkeypatch)
    with pytest.warns(RuntimeWarning, match=r"learning interrupted \(Ctrl-C\)"):
        res = learn_to_control(bar_plant, lambda m, d: None, goal=lambda s: True, n_episodes=4, episode_steps=10,
                               excitation_steps=60, validation_steps=30, verbose=0, identify_options=_TINY)
    assert res.interrupted and len(res.episodes) < 4 and res.model is not None
    assert training_interrupted(res.model)
    assert res.n_interaction == 60 + 30 + sum(e.data.N for e in res.episodes)


@pytest.mark.parametrize("where", ["episode", "first step", "identify", "mpc"])
def test_servo_learning_stops_on_ctrl_c_with_every_record(where, small_deep, bar_data, monkeypatch):
    """Ctrl-C in an episode (closed_loop returns the samples so far, or raises on the first
    step), in an identification (minimize returns the model so far) or anywhere else in a
    round (here: building the second episode's MPC) ends the rounds."""
    import types

    import sysid_deep.api
    from sysid_deep import control_tasks

    train = bar_data[0]
    episodes, seen = [], []
    half_trained = types.SimpleNamespace(stage_results_=[types.SimpleNamespace(interrupted=True)])

    class Stub:
        def reset(self):
            pass

    def fake_loop(plant, ctrl, n, options, return_info):
        k = len(episodes)
        if where == "first step" and k == 1:
            raise KeyboardInterrupt
        rec = train[k:k + n]
        episodes.append(rec)
        return rec, {"state": np.zeros((n, 2)), "interrupted": where == "episode" and k == 1}

    def fake_identify(data, **kw):
        seen.append(data)
        return half_trained if where == "identify" else small_deep

    monkeypatch.setattr(control_tasks, "servo_data", lambda n, seed: train)
    built = []

    def fake_mpc(*a, **k):
        built.append(1)
        if where == "mpc" and len(built) == 2:
            raise KeyboardInterrupt
        return Stub()

    monkeypatch.setattr(control_tasks, "MPC", fake_mpc)
    monkeypatch.setattr(control_tasks, "closed_loop", fake_loop)
    monkeypatch.setattr(control_tasks, "torque_step_test", lambda deep: {"median_abs_error_deg": 0.0})
    monkeypatch.setattr(sysid_deep.api, "identify", fake_identify)
    with pytest.warns(RuntimeWarning, match=r"servo learning interrupted \(Ctrl-C\)"):
        deep, out, history = control_tasks.servo_learning(small_deep, train, rounds=3, pairs=3, n_steps=12,
                                                          verbose=0)
    assert len(history) == 1 and history[0]["interrupted"]
    assert out.lengths == (120,) + tuple(e.N for e in episodes)
    if where == "identify":
        assert deep is half_trained and len(seen) == 1 and len(episodes) == 3
        assert history[0]["torque_step_err_deg"] == 0.0
    else:  # never trained on the round cut short: the first model stays
        assert deep is small_deep and seen == [] and history[0]["torque_step_err_deg"] is None
        assert len(episodes) == (2 if where == "episode" else 1)


@pytest.mark.parametrize("method, cls", [("n4sid", "N4SID"), ("naive", "NaivePredictor")])
def test_learning_loop_runs_with_the_linear_and_naive_baselines(bar_plant, method, cls):
    # the loop passed verbose and random_state to every method, and these have neither (a TypeError)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = learn_to_control(bar_plant, lambda m, d: None, goal=lambda s: True, n_episodes=2, episode_steps=20,
                               excitation_steps=200, validation_steps=60, verbose=0, method=method)
    assert type(res.model).__name__ == cls and len(res.episodes) == 2
    assert res.n_interaction == 200 + 60 + 2 * 20


@pytest.mark.parametrize("opts, need", [({}, 10), ({"block_rows": 5}, 13)])
def test_learning_loop_checks_n4sids_validation_pieces_for_its_initial_state(bar_plant, opts, need):
    """N4SID's 8-step prediction starts at ``t = block_rows - 1 + 8``: a piece must hold block_rows + 8.

    The check counted 9 (one sample of history, as the naive predictor has), so a piece
    of 9 samples passed and scored nothing. ``need`` by hand: 10 outputs (PCA) of
    the bar's 225 pixels give the automatic block_rows max(2, ceil(20 / 10)) = 2.
    """
    args = dict(n_episodes=1, episode_steps=20, excitation_steps=200, verbose=0, method="n4sid",
                identify_options=opts)
    with pytest.raises(ValueError, match=rf"validation_steps={need - 1} is too short: the model .* and {need} for "
                                         r"8-step predictions with .*block_rows"):
        learn_to_control(bar_plant, lambda m, d: None, goal=lambda s: True, validation_steps=need - 1, **args)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = learn_to_control(bar_plant, lambda m, d: None, goal=lambda s: True, validation_steps=need, **args)
    assert res.model.first_defined(8) == need - 1  # the bound is the fitted model's own
    assert np.all(np.isfinite(res.episodes[0].fit))  # every horizon scored on the one piece


def test_servo_move_records_are_a_move_and_its_braking_from_rest(bar_plant):
    from sysid_deep.control_tasks import servo_move_records

    moves = servo_move_records(bar_plant, 2, 5, torque=1.5, n_angles=3)
    assert moves.lengths == (7,) * 6
    want = np.r_[0, 0, 1.5, 1.5, 1.5, -1.5, -1.5]
    for k, rec in enumerate(moves):
        np.testing.assert_array_equal(rec.u.ravel(), want * (1 if k < 3 else -1))
        # at rest at the start angle for the lags: the first two frames are the same
        np.testing.assert_array_equal(rec.frames[0], rec.frames[1])
    starts = [bar_plant.reset(options={"state": [th, 0.0]})[0] for th in np.linspace(-np.pi, np.pi, 4)[:-1]]
    for rec, frame in zip(moves, starts + starts):
        np.testing.assert_array_equal(rec.frames[0], frame)


@pytest.mark.parametrize("torque, match", [
    (2.5, r"torque must be at most the plant's input limit 2 N m"),  # bar_plant's max_torque is 2
    (0.0, "torque must be > 0"),
    (-1.0, "torque must be > 0"),
])
def test_servo_move_records_refuse_a_torque_the_plant_would_clip(bar_plant, torque, match):
    # closed_loop clips an input to the action space: 2.5 N m moves were recorded as 2 N m ones
    from sysid_deep.control_tasks import servo_move_records

    with pytest.raises(ValueError, match=match):
        servo_move_records(bar_plant, 2, 4, torque=torque, n_angles=2)
    at_limit = servo_move_records(bar_plant, 2, 4, torque=2.0, n_angles=1)
    assert np.abs(at_limit[0].u).max() == 2.0


def test_servo_learning_keeps_the_candidate_best_on_the_move_records(bar_data, bar_plant):
    """Each candidate is the model ``random_state=seed + j`` gives; the one of highest mean FIT_1..horizon is kept."""
    from sysid_deep.control_tasks import _identify_candidates, servo_move_records

    train, val = bar_data
    opts = dict(pca_components=8, hidden=(6, 4), narx_hidden=(4,), max_iter=15)
    moves = servo_move_records(bar_plant, 2, 4, n_angles=4)
    kept, scores, interrupted = _identify_candidates(train, val, moves, 3, 7, 4, opts)
    assert not interrupted
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        alone = [sd.identify(train, method="joint", validation_data=val, random_state=7 + j, verbose=0, **opts)
                 for j in range(3)]
        # each horizon from its own first step: a compare of horizons 1..4 together starts all of
        # them at the 4-step prediction's first step, the last frame of each 6-frame move
        by_hand = [float(np.mean([m.score(moves, p) for p in range(1, 5)])) for m in alone]
        last_frame_only = sd.compare(moves, alone[0], horizons=range(1, 5))
    assert last_frame_only.n_scored == moves.Ne
    assert scores == by_hand and len(set(scores)) == 3  # three different optima
    np.testing.assert_array_equal(kept.params_, alone[int(np.argmax(by_hand))].params_)
    # one candidate: the model of random_state=seed, unscored (the loop as before)
    one, none, _ = _identify_candidates(train, val, None, 1, 7, 4, opts)
    assert none is None
    np.testing.assert_array_equal(one.params_, alone[0].params_)


def test_a_ctrl_c_in_a_candidate_keeps_the_best_finished_one(bar_data, bar_plant, monkeypatch):
    # the half-trained candidate was returned while history gave a finished one's score;
    # a NaN score could never be beaten
    import copy

    from sysid_deep import api
    from sysid_deep.control_tasks import _identify_candidates, servo_move_records

    train, val = bar_data
    opts = dict(pca_components=8, hidden=(6, 4), narx_hidden=(4,), max_iter=10)
    moves = servo_move_records(bar_plant, 2, 4, n_angles=2)
    real, calls = api.identify, []

    def identify(*args, random_state, **kw):
        calls.append(random_state)
        model = real(*args, random_state=random_state, **kw)
        if len(calls) == 3:
            model = copy.copy(model)
            model.interrupted_ = True
        return model

    monkeypatch.setattr(api, "identify", identify)
    kept, scores, interrupted = _identify_candidates(train, val, moves, 4, 0, 4, opts)
    assert interrupted and calls == [0, 1, 2] and len(scores) == 2
    assert kept.random_state == int(np.argmax(scores)) and not getattr(kept, "interrupted_", False)
    scores_nan = [float("nan"), 1.0]
    monkeypatch.setattr(sd.DeepDynamicalModel, "score", lambda self, data, p=1: scores_nan[self.random_state])
    kept, scores, _ = _identify_candidates(train, val, moves, 2, 0, 4, opts)
    assert np.isnan(scores[0]) and kept.random_state == 1


def test_a_ctrl_c_while_the_move_records_are_recorded_stops(bar_plant, monkeypatch):
    # closed_loop keeps the steps before a Ctrl-C; the moves went on without it, and the
    # learning loop after them ran for hours on a criterion of truncated moves
    from sysid_deep.control_tasks import servo_move_records

    real, n = bar_plant.step, []

    def step(u):
        n.append(1)
        if len(n) == 10:
            raise KeyboardInterrupt
        return real(u)

    monkeypatch.setattr(bar_plant, "step", step)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(KeyboardInterrupt):
            servo_move_records(bar_plant, 2, 5, n_angles=3)
    with pytest.raises(ValueError, match="horizon"):
        servo_move_records(bar_plant, 2, -3)
