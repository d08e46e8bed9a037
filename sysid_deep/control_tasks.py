"""The control tasks of issue 11 as functions: pendulum servo from pixels, Pendulum-v1 swing-up.

Each returns plain dicts of measured numbers (JSON-able), so the command line
(``sysid-deep control pendulum|gym``), ``validation/control.py`` and the docs quote the
same code. See ``docs/control.md`` for the method and the results.
"""

import time
import warnings

import numpy as np

from .checks import check_bounds, check_choice, check_flag, check_int, check_positive, check_unit_interval
from .closedloop import Replay, training_interrupted, closed_loop, learn_to_control, random_excitation, square_wave_excitation
from .data import IdData, MultiExperiment
from .exceptions import DataError, warn_external
from .experiments import render_pendulum
from .machine import describe
from .mpc import LQR, MPC, PixelModel, gym_pendulum_oracle, pendulum_oracle
from .plants import GymPendulumPlant, PendulumPlant
from .readout import wrap_angle
from .registry import make_estimator, min_record_length

__all__ = ["servo_data", "identify_servo_model", "servo_learning", "servo_move_records", "pendulum_servo", "torque_step_test", "torque_gain", "gym_swing_up",
           "swing_up_controller", "NearTopExcitation", "settling_steps", "SERVO_MODEL"]

#: a servo succeeds when the arm is and stays within this angle of the target
TOLERANCE_DEG = 5.0

#: settings of the deep model for the servo (docs/control.md: the paper's 4 NARX units
#: and 400 drifting frames predict frames well but the response to torque badly)
SERVO_MODEL = {"narx_hidden": (24,), "max_iter": 2000}


def settling_steps(angles, target, tol_deg=TOLERANCE_DEG):
    """Samples until the angle enters and stays within ``tol_deg`` of ``target``.

    Parameters
    ----------
    angles : ndarray, shape (N,)
        The angle at every sample, in radians.
    target : float
        The target angle, in radians.
    tol_deg : float, default 5
        The tolerance in degrees.

    Returns
    -------
    int
        The first index from which every angle is within the tolerance; ``N`` when
        the last one is not.
    """
    err = np.abs(wrap_angle(np.asarray(angles) - target))
    bad = np.flatnonzero(err > np.deg2rad(tol_deg))
    return int(bad[-1] + 1) if bad.size else 0


def servo_data(n_frames=2000, seed=0, hold=5, max_torque=2.0):
    """Identification data for the servo: the pendulum plant under held random torques.

    The paper's records rotate steadily in one direction (their drift), so they
    hold few samples at rest and few reversals, which a servo needs; this record
    draws torque levels uniformly from ``[-max_torque, max_torque]``, each held
    ``hold`` samples.

    Parameters
    ----------
    n_frames : int, default 2000
        Number of samples.
    seed : int, default 0
        Seeds the torques and the plant's reset.
    hold : int, default 5
        Samples each torque level is held.
    max_torque : float, default 2.0
        Bound of the torque levels, N m.

    Returns
    -------
    IdData
        Frames of the pendulum plant and the torques.
    """
    plant = PendulumPlant(max_torque=max_torque)
    u = random_excitation(plant, n_frames, seed, hold)
    return closed_loop(plant, Replay(u), n_frames, seed=seed, name="pendulum servo excitation")


def identify_servo_model(n_frames=2000, seed=0, verbose=0, n4sid=True, **options):
    """The servo's models: the deep model and N4SID on :func:`servo_data`.

    Parameters
    ----------
    n_frames : int, default 2000
        Training frames (validation: a third as many, another seed).
    seed : int, default 0
        Seeds the data and the deep model's training.
    verbose : int, default 0
        The deep model's ``verbose``.
    n4sid : bool, default True
        Fit N4SID too (False: a caller that re-identifies on more data fits it there).
    **options
        Override :data:`SERVO_MODEL`.

    Returns
    -------
    deep : DeepDynamicalModel
        The deep model, fitted.
    n4sid : N4SID or None
        N4SID, fitted on the same data (None with ``n4sid=False``).
    train : IdData
        The training data.
    """
    from .api import identify

    train, val = servo_data(n_frames, seed), servo_data(max(n_frames // 3, 60), seed + 1)
    check_flag(n4sid, "n4sid")  # before the minutes of training, not after
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        deep = identify(train, method="joint", validation_data=val, random_state=seed, verbose=verbose,
                        **{**SERVO_MODEL, **options})
        lin = identify(train, method="n4sid") if n4sid else None
    return deep, lin, train


class _Dithered:
    """A controller plus a held random torque, clipped to the bounds: excitation around where it rests."""

    def __init__(self, controller, levels, bounds):
        self.controller, self.dither, self.bounds = controller, Replay(levels), bounds
        # closed_loop checks the plant's frames against it
        self.frame_shape = getattr(controller, "frame_shape", None)

    @property
    def levels(self):
        """The held torques, one row per step."""
        return self.dither.inputs

    def reset(self):
        self.controller.reset()
        self.dither.reset()

    def __call__(self, obs, info):
        return np.clip(self.controller(obs, info) + self.dither(obs, info), *self.bounds)


def servo_learning(deep, train, *, rounds=2, pairs=10, horizon=15, n_steps=60, bounds=(-2.0, 2.0), R=1e-3,
                   disturbance_gain=0.5, dither=1.0, targets="spread", candidates=1, seed=0, verbose=1, **options):
    """Re-identify the servo's model on its own closed-loop records (the learning loop of the servo).

    Each round runs the deep-model MPC on ``pairs`` (start, target) pairs (drawn
    from ``seed + 1000 + round``, so never the pairs :func:`pendulum_servo`
    measures with the same ``seed``; the targets placed as ``targets`` says),
    appends the records to the training data and identifies again on all of it:
    the data then hold the moves, stops and holds a servo makes. Each episode is a
    record of its own (a :class:`~sysid_deep.MultiExperiment`): no training window
    spans the jump from one episode's end to the next one's start.

    Parameters
    ----------
    deep : DeepDynamicalModel
        The first model (from :func:`identify_servo_model`).
    train : IdData or MultiExperiment
        Its training data.
    rounds, pairs, horizon, n_steps : int
        Rounds of re-identification, servo episodes per round, the MPC horizon and
        the steps of each episode.
    bounds : (lo, hi), default (-2, 2)
        Torque bounds.
    R, disturbance_gain : float
        As in :func:`pendulum_servo`.
    dither : float, default 1.0
        A random torque, uniform in ``[-dither, dither]`` and held 5 samples, added
        to the MPC's input in the episodes (clipped to the bounds), so the records
        hold torque excitation where the servo rests; 0 switches it off. Measured
        (docs/control.md, seed 0, 20 pairs, 2 rounds, before the blocked
        evaluation of long records): the deep MPC succeeded in 6 of 20 without it,
        11 and 5 with two draws of it (3 rounds: 11 and 11); at the current code,
        6 with it (2 rounds; these with ``targets="random"``). The count after
        learning varies by several cases with the records drawn.
    targets : {"spread", "random", "error"}, default "spread"
        Where a round's episodes end. ``"spread"``: target angles evenly spaced
        around the circle from a random offset (shuffled), so every round rests,
        dithered, all round the ring. ``"random"``: uniform on the circle (the
        default until session 7; its draws are those of before). ``"error"``:
        frames of the training data drawn, without replacement, with weights
        proportional to the model's squared pixel error of its 8-step predictions
        there (from pixels only: the records and the model; each record predicted
        on its own, so no frame is scored from the lags of another record), so the
        episodes rest where the model predicts worst. The start angles are uniform in every case. Measured
        (docs/control.md, first model of seed 0, 2 rounds, 20 pairs of seed 0,
        learning seeds 0 and 1, the records then laid end to end): the deep MPC
        succeeded in 16 and 11 of 20 with ``"spread"``, 6 and 6 with ``"random"``, 6
        and 4 with ``"error"``; on merged records (session 9) 9 and 11 with
        ``"spread"``.
    candidates : int, default 1
        Models identified per round, from the initialisations ``random_state=seed,
        seed + 1, ...``; the one with the best mean FIT over horizons ``1..horizon``
        on the held-out move records (:func:`servo_move_records`, recorded once on
        the plant, never trained on) is kept. The retraining ends in one of many
        local optima, and the servo count follows it (docs/control.md); 1 keeps the
        first, as before. Measured (docs/control.md, session 10, 2 rounds, learning
        seeds 0 and 1): 3 candidates gave 6 and 11 of 20 against 9 and 11 with one,
        at three times the training.
    seed : int, default 0
        Seeds the pairs, the dither (a stream of its own, so ``dither=0`` leaves
        the pairs as they are), the validation record and the identification.
    verbose : int, default 1
        0 silent; 1 a line per round.
    **options
        Override :data:`SERVO_MODEL`.

    Returns
    -------
    deep : DeepDynamicalModel
        The last model.
    train : MultiExperiment
        The data it was identified on: the records of ``train`` and every episode,
        each a record of its own.
    history : list of dict
        Per round: frames, the torque-step test's median error, the episodes'
        final errors (degrees), ``"move_fit"`` (the kept model's mean FIT on the
        move records) and ``"candidate_move_fit"`` (every candidate's, in the order
        of their ``random_state``); ``"interrupted": True`` in the round Ctrl-C
        stopped.

    Raises
    ------
    TypeError
        ``deep`` not a fitted deep model, ``train`` not frames with inputs,
        counts not ints, ``bounds`` not a pair of numbers.
    ValueError
        Counts below 1, a negative ``seed``, ``bounds`` not ``lo < hi`` with 0 in ``[lo, hi]``,
        ``R < 0`` or ``dither < 0``, ``disturbance_gain`` outside ``[0, 1]``, an
        unknown ``targets``, ``n_steps`` shorter than the model needs
        (``order + loss_horizon + 1``).
    DataError
        A model with other than one input.

    Warns
    -----
    RuntimeWarning
        An episode stopped early (a non-finite frame, Ctrl-C) with fewer samples
        than the model needs: it is not trained on. Ctrl-C (in an episode or an
        identification) stops the rounds: the last model is returned (the one
        trained so far when it came in the identification), ``train`` with every
        record long enough to train on (after Ctrl-C in an episode, that round's
        records are not trained on), and the round's ``history`` entry says
        ``"interrupted": True`` (``torque_step_err_deg`` None when no model was
        trained on it).
    """
    from .api import identify

    lo, hi = _check_servo_learning(deep, train, rounds, pairs, horizon, n_steps, bounds, R, disturbance_gain,
                                   dither, targets, seed)
    candidates = check_int(candidates, "candidates", 1)
    options = {**SERVO_MODEL, **options}
    need, why = min_record_length("joint", **options)
    if n_steps < need:
        raise ValueError(f"n_steps={n_steps} is too short to train on: the model ({why}) needs records of at "
                         f"least {need} samples")
    plant = PendulumPlant(max_torque=max(abs(lo[0]), abs(hi[0])))
    train = MultiExperiment(train, "train")
    val = servo_data(max(train.n_samples // 3, 60), seed + 1)
    # the models' lags are the options' (a retraining may set another order than the first model's)
    order = int(make_estimator("joint", **options).order)
    moves = servo_move_records(plant, order, horizon, torque=float(plant.action_space.high[0])) if candidates > 1 else None
    history = []
    for k in range(rounds):
        records, merged = [], False
        try:
            # the dither has a stream of its own: switching it off leaves the pairs as they are
            rng, rng_dither = np.random.default_rng(seed + 1000 + k), np.random.default_rng([seed, 1000 + k, 1])
            errs, stop = [], False
            for th0, tgt, img in zip(*_round_targets(targets, deep, train, pairs, rng, plant)):
                ctrl = MPC(deep, img, horizon, bounds=bounds, data=train, R=R, disturbance_gain=disturbance_gain)
                if dither:
                    levels = np.repeat(rng_dither.uniform(-dither, dither, -(-n_steps // 5)), 5)[:n_steps, None]
                    ctrl = _Dithered(ctrl, levels, bounds)
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        rec, info = closed_loop(plant, ctrl, n_steps, options={"state": [th0, 0.0]}, return_info=True)
                except KeyboardInterrupt:  # on the episode's first step: nothing recorded
                    stop = True
                    break
                if rec.N < need:
                    warn_external(f"a servo episode stopped after {rec.N} samples ({info['stopped']}), fewer than "
                                  f"the {need} the model needs ({why}): not trained on", RuntimeWarning)
                else:
                    records.append(rec)
                errs.append(float(np.rad2deg(abs(wrap_angle(info["state"][-1, 0] - tgt)))))
                if info["interrupted"]:
                    stop = True
                    break
            train, merged = MultiExperiment([train, *records], "train"), True
            if stop:  # Ctrl-C in an episode: the records so far kept, not trained on
                history.append({"round": k + 1, "frames": train.n_samples, "episode_final_err_deg": errs,
                                "torque_step_err_deg": None, "interrupted": True})
                warn_external(f"servo learning interrupted (Ctrl-C) in round {k + 1}; returning the last model and "
                              f"every record ({len(records)} of this round's not trained on)", RuntimeWarning)
                break
            deep, scores, interrupted = _identify_candidates(train, val, moves, candidates, seed, horizon, options)
            step = torque_step_test(deep)["median_abs_error_deg"]
            history.append({"round": k + 1, "frames": train.n_samples, "episode_final_err_deg": errs,
                            "torque_step_err_deg": step})
            if scores:
                finite = [v for v in scores if np.isfinite(v)]
                history[-1].update(move_fit=max(finite) if finite else None, candidate_move_fit=scores)
            if interrupted:  # minimize caught the Ctrl-C: keep the best finished (or the half-trained) model
                history[-1]["interrupted"] = True
                warn_external(f"servo learning interrupted (Ctrl-C) in the identification of round {k + 1}; returning "
                              "the best finished candidate (or the model trained so far)", RuntimeWarning)
                break
            if verbose:
                print(f"servo learning round {k + 1}: {train.n_samples} frames, episodes ended within 5 deg in "
                      f"{sum(e < TOLERANCE_DEG for e in errs)} of {pairs}; torque-step error {step:.1f} deg",
                      flush=True)
        except KeyboardInterrupt:
            # Ctrl-C outside an episode and the optimizer (an MPC's set-up, the targets, the
            # identification's set-up, the step test): the last model and every record kept
            if not merged:
                train = MultiExperiment([train, *records], "train")
            history.append({"round": k + 1, "frames": train.n_samples, "torque_step_err_deg": None,
                            "interrupted": True})
            warn_external(f"servo learning interrupted (Ctrl-C) in round {k + 1}; returning the last model and "
                          "every record", RuntimeWarning)
            break
    return deep, train, history


def servo_move_records(plant, order, horizon, torque=2.0, n_angles=12):
    """Records of servo-like moves from rest, for choosing among models (never trained on).

    From rest at ``n_angles`` angles evenly round the circle, with both signs: zero
    torque for ``order`` samples (the model's lags at rest), then ``+torque`` for
    half the ``horizon`` and ``-torque`` for the rest of it: a move and its braking,
    what the servo's MPC plans over its horizon.

    Parameters
    ----------
    plant : PendulumPlant
        The plant to record (its frames, from pixels).
    order : int
        The model's lags.
    horizon : int
        Samples of the move (the MPC's horizon).
    torque : float, default 2.0
        The torque of the move, N m: ``> 0`` and within the plant's input limit
        (its ``action_space``), which would clip it.
    n_angles : int, default 12
        Start angles.

    Returns
    -------
    MultiExperiment
        ``2 * n_angles`` records of ``order + horizon`` samples.

    Raises
    ------
    TypeError, ValueError
        ``order``, ``horizon`` or ``n_angles`` is not an int >= 1; ``torque`` is not
        a number > 0 or is above the plant's input limit.
    KeyboardInterrupt
        Ctrl-C while a move is recorded: the moves so far are no criterion.
    """
    order, horizon, n_angles = (check_int(v, name, 1) for v, name in
                                ((order, "order"), (horizon, "horizon"), (n_angles, "n_angles")))
    torque = check_positive(torque, "torque")
    # closed_loop clips an input to the action space: the moves would be weaker than asked, silently
    limit = float(np.min(np.abs(np.r_[np.ravel(plant.action_space.low), np.ravel(plant.action_space.high)])))
    if torque > limit:
        raise ValueError(f"torque must be at most the plant's input limit {limit:g} N m (its action_space), got {torque:g}")
    u = np.r_[np.zeros(order), np.full(-(-horizon // 2), 1.0), np.full(horizon // 2, -1.0)][:, None]
    recs = []
    for s in (1, -1):
        for th0 in np.linspace(-np.pi, np.pi, n_angles + 1)[:-1]:
            rec, info = closed_loop(plant, Replay(s * torque * u), len(u), options={"state": [th0, 0.0]},
                                    name="move", return_info=True)
            if info["interrupted"]:  # closed_loop kept the steps so far; a criterion of some moves is no criterion
                raise KeyboardInterrupt
            recs.append(rec)
    return MultiExperiment(recs, "moves")


def _identify_candidates(train, val, moves, candidates, seed, horizon, options):
    """``servo_learning``'s identification of a round: the best of ``candidates`` models on ``moves``.

    Returns ``(model, scores, interrupted)``: the model kept, every finished
    candidate's mean FIT_1..horizon on ``moves`` (None for one candidate, which is
    kept unscored), and whether a Ctrl-C stopped a candidate's training. Each horizon is
    scored from its own first step (``score``), so the whole move and its braking count,
    not only the steps every horizon defines (the last frame of a move record). A Ctrl-C
    keeps the best finished candidate (the interrupted one when none finished), so the
    caller stops; a NaN score is never the best.
    """
    from .api import identify

    kept, best, scores = None, -np.inf, []
    for j in range(candidates):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = identify(train, method="joint", validation_data=val, random_state=seed + j, verbose=0,
                             **options)
        if candidates == 1:
            return model, None, training_interrupted(model)
        if training_interrupted(model):
            return (kept if kept is not None else model), scores, True
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scores.append(float(np.mean([model.score(moves, p) for p in range(1, horizon + 1)])))
        if kept is None or scores[-1] > best:  # a tie keeps the first; NaN is never better
            kept, best = model, (scores[-1] if np.isfinite(scores[-1]) else best)
    return kept, scores, False


def _round_targets(targets, deep, train, pairs, rng, plant):
    """The start angles, target angles and target images of one round of :func:`servo_learning`."""
    if targets == "random":
        # pair by pair, (start, target): the draws of the rounds before `targets` existed
        starts, angles = rng.uniform(-np.pi, np.pi, (pairs, 2)).T
    else:
        starts = rng.uniform(-np.pi, np.pi, pairs)
    if targets == "spread":
        angles = wrap_angle(rng.uniform(-np.pi, np.pi) + 2 * np.pi * rng.permutation(pairs) / pairs)
    if targets != "error":
        return starts, angles, render_pendulum(angles, plant.size, plant.length, plant.width)
    from .readout import read_pendulum

    train = MultiExperiment(train, "train")
    frames = train.joined().frames
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # record by record: the first frames of each have no prediction (NaN), so a
        # join is never scored from the lags of the record before it
        err = np.concatenate([np.mean((deep.predict(rec, 8).reshape(rec.N, -1) - rec.Y) ** 2, axis=1)
                              for rec in train])
    ok = np.flatnonzero(np.isfinite(err))
    idx = rng.choice(ok, pairs, replace=False, p=err[ok] / err[ok].sum())
    # the target angles only score the episodes (history); the controller sees the frames
    return starts, read_pendulum(frames[idx], size=plant.size, length=plant.length, width=plant.width), frames[idx]


def _check_servo_learning(deep, train, rounds, pairs, horizon, n_steps, bounds, R, disturbance_gain, dither, targets,
                          seed):
    """Refuse bad arguments of :func:`servo_learning` before its first episode (each round trains for minutes).

    Returns the checked ``(lo, hi)`` torque bounds.
    """
    from sklearn.utils.validation import check_is_fitted

    from .registry import is_deep

    if not is_deep(deep):
        raise TypeError(f"deep must be a fitted DeepDynamicalModel, got {type(deep).__name__}")
    check_is_fitted(deep)
    if deep.n_inputs_ != 1:
        raise DataError(f"deep must have the pendulum's one input (torque), got a model with {deep.n_inputs_}")
    if not isinstance(train, (IdData, MultiExperiment)) or not train.is_image or not train.nu:
        raise TypeError(f"train must be the deep model's training IdData (or MultiExperiment) of frames with "
                        f"inputs, got {type(train).__name__}")
    for value, name in ((rounds, "rounds"), (pairs, "pairs"), (horizon, "horizon"), (n_steps, "n_steps")):
        check_int(value, name, 1)
    check_int(seed, "seed", 0)
    check_positive(R, "R", allow_zero=True)
    check_positive(dither, "dither", allow_zero=True)
    check_unit_interval(disturbance_gain, "disturbance_gain")
    check_choice(targets, "targets", ("random", "spread", "error"))
    return check_bounds(bounds, 1)


def torque_step_test(deep, n_steps=8, torque=2.0, n_angles=12):
    """How well the model predicts the arm's response to torque: the floor of the servo.

    From rest at ``n_angles`` angles, ``torque`` is held for ``n_steps`` samples; the
    model's predicted features are read back as the angle whose rendered frame's
    features are nearest, and compared with the true angle change.

    Parameters
    ----------
    deep : DeepDynamicalModel
        The identified deep model.
    n_steps : int, default 8
        Samples the torque is held.
    torque : float, default 2.0
        The torque step, N m (applied with both signs).
    n_angles : int, default 12
        Start angles, evenly around the circle.

    Returns
    -------
    dict
        ``"true_deg"`` (the true change, the same from every angle),
        ``"predicted_deg"`` per start angle and sign, ``"median_abs_error_deg"``,
        ``"wrong_sign"`` (count of predictions moving the wrong way).
    """
    from .experiments import pendulum_zoh
    pm = PixelModel(deep)
    grid = np.linspace(-np.pi, np.pi, 721)[:-1]
    Zg = pm.features(render_pendulum(grid))
    A, B = pendulum_zoh()
    preds, true = [], None
    for s in (torque, -torque):
        for th0 in np.linspace(-np.pi, np.pi, n_angles + 1)[:-1]:
            z0 = pm.features(render_pendulum([th0]))[0]
            x, xt = np.r_[np.tile(z0, pm.order), np.zeros((pm.order - 1) * pm.nu)], np.array([th0, 0.0])
            for _ in range(n_steps):
                x = np.array(pm.f(x, [s], np.zeros(pm.ny))).ravel()
                xt = A @ xt + B * s
            th = grid[np.argmin(np.sum((Zg - x[: pm.ny]) ** 2, axis=1))]
            preds.append(float(np.rad2deg(wrap_angle(th - th0))))
            true = float(np.rad2deg(xt[0] - th0)) if s > 0 else true
    p = np.array(preds)
    truth = np.r_[np.full(n_angles, true), np.full(n_angles, -true)]
    return {"true_deg": true, "predicted_deg": p.tolist(), "median_abs_error_deg": float(np.median(np.abs(p - truth))),
            "wrong_sign": int(np.sum(np.sign(p) != np.sign(truth)))}


def torque_gain(deep, n_steps=8, n_angles=24):
    """The learnt NARX's gain from torque to angle at rest, against the true one, angle by angle.

    At rest at each angle the NARX is linearised
    (:meth:`~sysid_deep.DeepDynamicalModel.linearize`), a unit torque is held for
    ``n_steps`` samples in the linear model, and the predicted feature change is
    projected on the tangent of the encoded ring of frames (``dz/dtheta``, by central
    differences of rendered frames): the model's angle change per unit torque. The
    truth is the ZOH model of the plant.

    Parameters
    ----------
    deep : DeepDynamicalModel
        The identified deep model of the paper's pendulum.
    n_steps : int, default 8
        Samples the torque is held.
    n_angles : int, default 24
        Angles of rest, evenly around the circle.

    Returns
    -------
    dict
        ``"angle_deg"``, ``"ring_speed"`` (``|dz/dtheta|``), ``"ratio"`` (model over
        true angle change after ``n_steps``), ``"median_ratio"``,
        ``"median_abs_error"`` (median ``|ratio - 1|``), ``"wrong_sign"``.
    """
    from .experiments import pendulum_zoh

    pm = PixelModel(deep)
    A, B = pendulum_zoh()
    xt = np.zeros(2)
    for _ in range(n_steps):
        xt = A @ xt + B
    angles, speed, ratio, h = np.linspace(-np.pi, np.pi, n_angles + 1)[:-1], [], [], 1e-3
    for th in angles:
        z = pm.features(render_pendulum([th - h, th, th + h]))
        tangent = (z[2] - z[0]) / (2 * h)
        ss = deep.linearize(z[1], u0=np.zeros(pm.nu))
        Ad, Bd, Cd = (np.asarray(M) for M in (ss.A, ss.B, ss.C))
        x = np.zeros(Ad.shape[0])
        for _ in range(n_steps):
            x = Ad @ x + Bd[:, 0]
        speed.append(float(np.linalg.norm(tangent)))
        ratio.append(float(tangent @ (Cd @ x) / (tangent @ tangent) / xt[0]))
    r = np.array(ratio)
    return {"angle_deg": np.rad2deg(angles).tolist(), "ring_speed": speed, "ratio": ratio,
            "median_ratio": float(np.median(r)), "median_abs_error": float(np.median(np.abs(r - 1))),
            "wrong_sign": int(np.sum(r < 0))}


def pendulum_servo(deep, n4sid=None, *, data, n_pairs=20, horizon=15, n_steps=60, bounds=(-2.0, 2.0),
                   R=1e-3, disturbance_gain=0.5, terminal_weight=1.0, steady_target=True, method="ipopt",
                   max_iter=None, handover=0.0, seed=0, verbose=1):
    """Servo the paper's pendulum from pixels to target images; oracle, N4SID and LQR beside.

    For each of ``n_pairs`` random (start angle, target angle) pairs, the arm starts at
    rest; the deep-model :class:`~sysid_deep.mpc.MPC` gets the target as an image, as
    do N4SID's MPC and the :class:`~sysid_deep.mpc.LQR` on the linearised deep model;
    the oracle is the same MPC (horizon, bounds) on the true ``(theta, omega)`` model.
    A case succeeds when the arm ends within 5 degrees of the target and settles
    there within 1.5 times the oracle's settling time.

    Parameters
    ----------
    deep : DeepDynamicalModel
        The identified deep model (from :func:`identify_servo_model`).
    n4sid : N4SID, optional
        N4SID on the same data, controlled beside; None leaves it out.
    data : IdData or MultiExperiment
        The training data (feature scale of the weights).
    n_pairs, horizon, n_steps : int
        Number of (start, target) pairs, the MPC horizon and the steps of each case.
    bounds : (lo, hi), default (-2, 2)
        Torque bounds of every controller.
    R : float, default 1e-3
        The MPC's input weight.
    disturbance_gain : float, default 0.5
        The MPC's disturbance-estimate gain.
    terminal_weight : float or "lqr", default 1.0
        The deep MPC's terminal weight (:class:`~sysid_deep.mpc.MPC`).
    steady_target : bool, default True
        The deep MPC's input cost from the steady-state input (offset-free MPC).
    method : {"ipopt", "rti"}, default "ipopt"
        The solver of the deep and N4SID MPCs (:class:`~sysid_deep.mpc.MPC`); the
        oracle always solves with IPOPT to convergence (the reference of the
        settling time and of the solve-time ratio).
    max_iter : int, optional
        As in :class:`~sysid_deep.mpc.MPC`.
    handover : float, default 0
        The deep MPC's handover to the LQR near the target (:class:`~sysid_deep.mpc.MPC`).
    seed : int, default 0
        Seeds the pairs.
    verbose : int, default 1
        0 silent; 1 a line per case.

    Returns
    -------
    dict
        ``"cases"``: one dict per pair (angles in degrees, settling steps per
        controller, final errors); ``"success"``: successes per controller;
        ``"solve_ms"``: median and worst solve time of the deep MPC and of the oracle,
        and their ratio (same run, interleaved).
    """
    plant = PendulumPlant(max_torque=max(abs(bounds[0]), abs(bounds[1])))
    rng = np.random.default_rng(seed)
    cases, times, cpu = [], {"deep": [], "oracle": []}, {"deep": [], "oracle": []}
    for i in range(n_pairs):
        th0, tgt = rng.uniform(-np.pi, np.pi, 2)
        img = render_pendulum([tgt], plant.size, plant.length, plant.width)[0]
        ctrls = {"oracle": pendulum_oracle(plant, tgt, th0, horizon, bounds=bounds, R=R),
                 "deep": MPC(deep, img, horizon, bounds=bounds, data=data, R=R, disturbance_gain=disturbance_gain,
                             terminal_weight=terminal_weight, steady_target=steady_target, method=method,
                             max_iter=max_iter, handover=handover),
                 "lqr": LQR(deep, img, bounds=bounds, data=data, R=R)}
        if n4sid is not None:
            ctrls["n4sid"] = MPC(n4sid, img, horizon, bounds=bounds, data=data, R=R, method=method, max_iter=max_iter)
        case = {"start_deg": float(np.rad2deg(th0)), "target_deg": float(np.rad2deg(tgt)),
                "move_deg": float(np.rad2deg(wrap_angle(tgt - th0)))}
        for name, c in ctrls.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                _, info = closed_loop(plant, c, n_steps, options={"state": [th0, 0.0]}, return_info=True)
            case[f"{name}_settle"] = settling_steps(info["state"][:, 0], tgt)
            case[f"{name}_final_err_deg"] = float(np.rad2deg(abs(wrap_angle(info["state"][-1, 0] - tgt))))
            if name in times:
                times[name].extend(c.solve_times_.tolist())
                cpu[name].extend(c.cpu_times_.tolist())
        limit = 1.5 * max(case["oracle_settle"], 1)
        for name in ctrls:
            if name != "oracle":
                case[f"{name}_ok"] = bool(case[f"{name}_settle"] <= limit and case[f"{name}_settle"] < n_steps)
        cases.append(case)
        if verbose:
            print(f"pair {i + 1:2d}: move {case['move_deg']:7.1f} deg, settling (steps) oracle "
                  f"{case['oracle_settle']:2d} " + " ".join(
                      f"{k} {case[f'{k}_settle']:2d}{'' if case[f'{k}_ok'] else '!'}" for k in ctrls if k != "oracle"),
                  flush=True)
    names = [k for k in ("deep", "n4sid", "lqr") if f"{k}_ok" in cases[0]]
    t_deep, t_or = np.array(times["deep"]), np.array(times["oracle"])
    c_deep, c_or = np.array(cpu["deep"]), np.array(cpu["oracle"])
    return {
        "cases": cases,
        "success": {k: int(sum(c[f"{k}_ok"] for c in cases)) for k in names},
        "n_pairs": n_pairs,
        "solve_ms": {"deep_median": 1e3 * float(np.median(t_deep)), "deep_max": 1e3 * float(t_deep.max()),
                     "oracle_median": 1e3 * float(np.median(t_or)), "oracle_max": 1e3 * float(t_or.max()),
                     "ratio_median": float(np.median(t_deep) / np.median(t_or)), "sample_ms": 1e3 * plant.Ts,
                     "deep_cpu_median": 1e3 * float(np.median(c_deep)), "deep_cpu_max": 1e3 * float(c_deep.max()),
                     "oracle_cpu_median": 1e3 * float(np.median(c_or)), "oracle_cpu_max": 1e3 * float(c_or.max()),
                     "ratio_cpu_median": float(np.median(c_deep) / np.median(c_or))},
        "settings": {"horizon": horizon, "n_steps": n_steps, "bounds": list(bounds), "R": R,
                     "disturbance_gain": disturbance_gain, "terminal_weight": terminal_weight,
                     "steady_target": steady_target, "method": method, "max_iter": max_iter,
                     "handover": handover, "seed": seed},
        "machine": describe(),
    }


class NearTopExcitation:
    """Pendulum-v1 excitation whose every other piece starts near upright under small torques.

    The square wave (:func:`~sysid_deep.closedloop.square_wave_excitation`) pumps the
    swing but passes the top only briefly; a model that must hold the arm there needs
    frames near it. Pieces whose seed ``s`` has ``(s // pieces) % 2 == 1`` (every
    other piece of :func:`~sysid_deep.closedloop.learn_to_control`'s excitation) start
    within ``angle`` of upright at most ``speed`` from rest and get held random
    torques uniform in ``[-torque, torque]`` (held ``hold`` samples); the others are
    the square wave from Gymnasium's random start. Both are drawn from the piece's
    seed. Pass the instance as ``excitation`` and its :meth:`reset_options` as
    ``excitation_reset``.

    Parameters
    ----------
    pieces : int, default 100
        Samples per excitation piece (``learn_to_control``'s ``excitation_restarts``).
    angle, speed, torque : float, default 0.4 rad, 0.5 rad/s, 1.0 N m
        The start's largest angle off upright and speed, and the torques' bound.
    hold : int, default 2
        Samples each torque is held.

    Raises
    ------
    TypeError, ValueError
        ``pieces`` or ``hold`` not an int >= 1; ``angle`` or ``speed`` not a finite
        number >= 0, ``torque`` not a finite number > 0.
    """

    def __init__(self, pieces=100, angle=0.4, speed=0.5, torque=1.0, hold=2):
        self.pieces = check_int(pieces, "pieces", 1)
        self.angle = check_positive(angle, "angle", allow_zero=True)
        self.speed = check_positive(speed, "speed", allow_zero=True)
        self.torque = check_positive(torque, "torque")
        self.hold = check_int(hold, "hold", 1)

    def near_top(self, seed):
        """Whether the piece seeded ``seed`` starts near upright.

        Parameters
        ----------
        seed : int
            The piece's seed.

        Returns
        -------
        bool
            True for every other piece: ``(seed // pieces) % 2 == 1``.
        """
        return (seed // self.pieces) % 2 == 1

    def reset_options(self, seed):
        """The piece's start near upright, or None (the plant's random start).

        Parameters
        ----------
        seed : int
            The piece's seed.

        Returns
        -------
        dict or None
            ``{"state": [theta, omega]}`` for ``plant.reset``.
        """
        if not self.near_top(seed):
            return None
        r = np.random.default_rng([seed, 7])
        return {"state": [r.uniform(-self.angle, self.angle), r.uniform(-self.speed, self.speed)]}

    def __call__(self, plant, n_steps, seed):
        """The piece's inputs.

        Parameters
        ----------
        plant : Plant
            The plant (its bound, for the square wave).
        n_steps : int
            Samples of the piece.
        seed : int
            The piece's seed.

        Returns
        -------
        ndarray, shape (n_steps, 1)
            Held random torques near the top, else the square wave.
        """
        if self.near_top(seed):
            r = np.random.default_rng([seed, 8])
            return np.repeat(r.uniform(-self.torque, self.torque, -(-n_steps // self.hold)), self.hold)[:n_steps, None]
        return square_wave_excitation(plant, n_steps, seed)


_EXCITATIONS = ("square", "random", "near-top")


def _upright(state):
    return abs(float(wrap_angle(state[0]))) < np.pi / 6


def swing_up_controller(model, data, target, *, horizon=30, R=1e-3, disturbance_gain=0.5, **options):
    """The swing-up's MPC (as :func:`gym_swing_up` runs it): towards ``target`` with ``|u| <= 2``.

    Parameters
    ----------
    model : DeepDynamicalModel
        The learnt model.
    data : IdData or MultiExperiment
        Its training data (the feature scale).
    target : ndarray
        The upright frame.
    horizon : int, default 30
        MPC horizon in samples.
    R, disturbance_gain : float
        As in :class:`~sysid_deep.mpc.MPC`.
    **options
        Further settings of :class:`~sysid_deep.mpc.MPC` (e.g. ``method``,
        ``solver_options``), for the real-time benchmark; ``bounds`` (the swing-up's
        ``|u| <= 2``) and ``data`` are this function's, and giving them again is a
        TypeError.

    Returns
    -------
    MPC
        The controller, IPOPT with the defaults of :class:`~sysid_deep.mpc.MPC` otherwise.
    """
    return MPC(model, target, horizon, bounds=(-2.0, 2.0), data=data, R=R, disturbance_gain=disturbance_gain,
               **options)


def gym_swing_up(seed=0, *, horizon=30, n_episodes=7, episode_steps=200, excitation_steps=400,
                 validation_steps=200, excitation="square", excitation_restarts=100, identify_options=None, R=1e-3,
                 disturbance_gain=0.5, plant=None, return_learning=False, verbose=1):
    """Learn to swing up Gymnasium's Pendulum-v1 from pixels; the oracle NMPC beside.

    The learning loop of :func:`~sysid_deep.closedloop.learn_to_control` with the
    deep-model MPC towards the upright frame (:func:`swing_up_controller`), every
    episode from hanging at rest. The frames of interaction are ``excitation_steps
    + validation_steps + (n_episodes - 1) * episode_steps`` for identification, plus
    the last episode (defaults: 2000 in total; ``"frames_total"`` counts the frames
    actually recorded, fewer when an episode stopped early or Ctrl-C stopped the loop).

    Parameters
    ----------
    seed : int, default 0
        Seeds the plant, the excitation and the identification.
    horizon : int, default 30
        MPC horizon in samples.
    n_episodes, episode_steps, excitation_steps, validation_steps : int
        As in :func:`~sysid_deep.closedloop.learn_to_control`.
    excitation : {"square", "random", "near-top"}, default "square"
        The exploration: :func:`~sysid_deep.closedloop.square_wave_excitation` (full
        torque of alternating sign, which pumps the swing up), uniform random
        torques (:func:`~sysid_deep.closedloop.random_excitation`, which never
        brings the arm near upright with ``|u| <= 2``), or
        :class:`NearTopExcitation` (every other piece starts near upright under
        small torques, the others the square wave).
    excitation_restarts : int, default 100
        The excitation's pieces, each from Gymnasium's random start.
    identify_options : dict, optional
        Default :data:`SERVO_MODEL` with ``max_iter=1000``.
    R, disturbance_gain : float
        The MPC's input weight and disturbance-estimate gain (:class:`~sysid_deep.mpc.MPC`).
    plant : GymPendulumPlant, optional
        The plant (default: a new ``GymPendulumPlant(max_episode_steps=None)``,
        closed at the end; a plant given is left open for the caller).
    return_learning : bool, default False
        Also return the :class:`~sysid_deep.closedloop.LearningResult` (the models
        and records) and the upright target frame.
    verbose : int, default 1
        0 silent; 1 a line per episode.

    Returns
    -------
    dict
        ``"episodes"``: per episode frames, FIT_1..8, cost, goal fraction;
        ``"oracle_goal_fraction"``; ``"best_ratio"`` (best episode's goal fraction
        over the oracle's), ``"frames_total"``.
    learning : LearningResult
        With ``return_learning=True``.
    target : ndarray
        With ``return_learning=True``: the upright frame the MPC aims at.
    """
    # checked before the oracle's episode, which takes a while
    excitation = check_choice(excitation, "excitation", _EXCITATIONS)
    check_flag(return_learning, "return_learning")
    excite, excite_reset = {"square": square_wave_excitation, "random": None}.get(excitation), None
    if excitation == "near-top":
        excite = NearTopExcitation(excitation_restarts)
        excite_reset = excite.reset_options
    # no time limit: the records are as long as asked (the episodes' length is episode_steps)
    own_plant = plant is None
    if own_plant:
        plant = GymPendulumPlant(max_episode_steps=None)
    start = {"state": [np.pi, 0.0]}
    target = plant.reset(options={"state": [0.0, 0.0]})[0]
    oracle = gym_pendulum_oracle(plant, horizon, R=R)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        _, info = closed_loop(plant, oracle, episode_steps, options=start, return_info=True)
    oracle_goal = float(np.mean([_upright(s) for s in info["state"]]))

    def make_controller(model, data):
        return swing_up_controller(model, data, target, horizon=horizon, R=R, disturbance_gain=disturbance_gain)

    if identify_options is None:
        identify_options = {**SERVO_MODEL, "max_iter": 1000}
    t0 = time.perf_counter()
    res = learn_to_control(plant, make_controller, goal=_upright, n_episodes=n_episodes, episode_steps=episode_steps,
                           excitation_steps=excitation_steps, validation_steps=validation_steps, reset_options=start,
                           identify_options=identify_options, excitation_restarts=excitation_restarts,
                           excitation=excite, excitation_reset=excite_reset, seed=seed, verbose=verbose)
    if own_plant:
        plant.close()
    fits = {}
    if res.model is not None:
        from .api import compare, identify

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            others = [identify(res.data, method="n4sid"), identify(res.data, method="naive")]
        fits = {k: np.round(v, 2).tolist() for k, v in compare(res.validation, res.model, *others,
                                                               horizons=range(1, 9)).fit.items()}
    eps = [{"frames": e.n_frames, "fit": np.round(e.fit, 2).tolist(), "cost": e.cost,
            "goal_fraction": e.goal_fraction, "solve_ms_median": 1e3 * e.solve_time_median,
            "solve_ms_max": 1e3 * e.solve_time_max} for e in res.episodes]
    best = max(e["goal_fraction"] for e in eps) if eps else 0.0
    summary = {"seed": seed, "excitation": excitation, "episodes": eps, "oracle_goal_fraction": oracle_goal,
               "fit_held_out": fits,
               "oracle_solve_ms_median": 1e3 * float(np.median(oracle.solve_times_)),
               "best_ratio": best / oracle_goal if oracle_goal else float("nan"),
               "last_ratio": (eps[-1]["goal_fraction"] / oracle_goal) if eps and oracle_goal else float("nan"),
               "frames_total": res.n_interaction,
               "seconds": time.perf_counter() - t0, "machine": describe()}
    return (summary, res, target) if return_learning else summary
