"""Closed loops: run a controller on a plant, and learn to control by repeating it.

:func:`closed_loop` runs a controller (``controller(observation, info) -> u``, e.g. an
:class:`~sysid_deep.mpc.MPC`) on a plant with the Gymnasium ``Env`` API for a number
of steps and returns the record as an :class:`~sysid_deep.IdData` of frames and
inputs, so it can go straight back to :func:`~sysid_deep.identify`; with
``return_state=True`` also the plant's true states.

:func:`learn_to_control` is the loop of Wahlström, Schön and Deisenroth's follow-up
("From pixels to torques", 2015): record the plant under random excitation,
identify, run an MPC episode on the plant, append the episode to the data,
identify again, and so on. The data are a :class:`~sysid_deep.MultiExperiment` of
the excitation's pieces and the episodes: the models learn from every record
without a prediction window across the joins, where the plant was reset.

The sample convention is the package's: frame ``y[t]`` is seen before ``u[t]`` is
chosen, and ``u[t]`` first shows in ``y[t + 1]``.
"""

import time
import warnings

import numpy as np

from .checks import check_int
from .data import IdData, MultiExperiment
from .exceptions import DataError, warn_external
from .registry import accepts, make_estimator, min_record_length

__all__ = ["closed_loop", "learn_to_control", "LearningResult", "Episode", "random_excitation", "square_wave_excitation", "Replay", "concatenate", "training_interrupted"]


def _check_steps(n_steps, name="n_steps"):
    return check_int(n_steps, name, 1)


def _check_plant(plant):
    for attr in ("reset", "step"):
        if not callable(getattr(plant, attr, None)):
            raise TypeError(f"plant must have the Gymnasium Env API (reset and step), got {type(plant).__name__}")
    if getattr(plant, "action_space", None) is None:
        raise TypeError(f"plant must have an action_space, got {type(plant).__name__}")
    return plant


def closed_loop(plant, controller, n_steps, *, seed=None, options=None, return_info=False, name=None):
    """Run ``controller`` on ``plant`` for ``n_steps`` samples and record the loop.

    At each step the controller sees the frame and the plant's ``info`` and returns
    the input, which is clipped to the plant's action space and applied.

    Parameters
    ----------
    plant : Plant or gymnasium-like Env
        With ``reset(seed=, options=)``, ``step(u)``, ``action_space`` and frames as
        observations (e.g. :class:`~sysid_deep.plants.PendulumPlant`).
    controller : callable
        ``controller(observation, info) -> u``; its ``reset()`` is called first when it
        has one. ``None`` applies zero input.
    n_steps : int
        Samples to record.
    seed : int, optional
        Passed to ``plant.reset``.
    options : dict, optional
        Passed to ``plant.reset`` (e.g. ``{"state": (theta, omega)}``).
    return_info : bool, default False
        Also return what the plant told beside the frames.
    name : str, optional
        Name of the record.

    Returns
    -------
    data : IdData
        Frames ``(N, H, W)`` and the inputs applied ``(N, nu)``, ``Ts`` the plant's.
        ``N = n_steps`` unless the loop stopped early (see Warns).
    info : dict
        Only with ``return_info=True``: ``"state"``, the true states at the
        recorded frames ``(N, nx)`` (``info["state"]`` of the plant; ``(N, 0)``
        when it has none); ``"reward"``, the reward of each step ``(N,)``;
        ``"stopped"``, why the loop stopped early, or None; ``"interrupted"``,
        whether Ctrl-C stopped it.

    Raises
    ------
    DataError
        When the plant's frames do not have the shape the controller expects, or
        the first frame is not finite.
    ValueError
        For ``n_steps < 1``.
    KeyboardInterrupt
        Ctrl-C before the first sample was recorded (there is no record to return).

    Warns
    -----
    RuntimeWarning
        When the loop stops early, keeping the record so far: on Ctrl-C
        (``KeyboardInterrupt``), on a frame with NaN or inf values, when the
        controller returns a non-finite input, or when the episode ends
        (``terminated`` or ``truncated``).
    """
    n_steps = _check_steps(n_steps)
    plant = _check_plant(plant)
    space = plant.action_space
    nu = int(np.prod(space.shape))
    if controller is not None and callable(getattr(controller, "reset", None)):
        controller.reset()
    obs, info = plant.reset(seed=seed, options=options)
    obs = np.asarray(obs, dtype=float)
    want = getattr(controller, "frame_shape", None)
    if want is not None and obs.shape != tuple(want):
        raise DataError(f"plant gives frames of shape {obs.shape}, the controller's model expects {tuple(want)}: "
                        "the plant does not match the model")
    if not np.all(np.isfinite(obs)):
        raise DataError("plant's first frame contains NaN or inf values")
    frames, inputs, states, rewards = [], [], [], []
    stop, interrupted = None, False
    try:
        for t in range(n_steps):
            u = np.zeros(nu) if controller is None else np.asarray(controller(obs, info), dtype=float).reshape(-1)
            if u.size != nu or not np.all(np.isfinite(u)):
                stop = f"the controller returned {u} at step {t} (expected {nu} finite values)"
                break
            u = np.clip(u, np.ravel(space.low), np.ravel(space.high))
            frames.append(obs)
            inputs.append(u)
            states.append(np.asarray(info.get("state", np.zeros(0)), dtype=float).copy())
            obs, reward, terminated, truncated, info = plant.step(u.reshape(space.shape))
            rewards.append(float(reward))
            obs = np.asarray(obs, dtype=float)
            if not np.all(np.isfinite(obs)):
                stop = f"the frame after step {t} contains NaN or inf values"
                break
            if (terminated or truncated) and t < n_steps - 1:
                stop = f"the episode {'terminated' if terminated else 'was truncated'} after {t + 1} steps"
                break
    except KeyboardInterrupt:
        # the sample being taken when Ctrl-C came is dropped whole: frames and inputs stay paired
        k = min(len(frames), len(inputs), len(states), len(rewards))
        del frames[k:], inputs[k:], states[k:], rewards[k:]
        stop, interrupted = f"interrupted (Ctrl-C) after {k} steps", True
        if not k:
            raise
    if stop is not None:
        warn_external(f"closed loop stopped: {stop}; the record holds the {len(frames)} samples before",
                      RuntimeWarning)
    if not frames:
        raise DataError(f"the closed loop recorded no samples ({stop})")
    data = IdData(np.array(frames), np.array(inputs), getattr(plant, "Ts", 1.0),
                  u_names=getattr(plant, "u_names", None), name=name)
    if not return_info:
        return data
    return data, {"state": np.array(states).reshape(len(states), -1), "reward": np.array(rewards), "stopped": stop,
                  "interrupted": interrupted}


def random_excitation(plant, n_steps, seed=0, hold=1):
    """A random input record: levels uniform over the action space, each held ``hold`` samples.

    Parameters
    ----------
    plant : Plant
        Its ``action_space`` bounds the levels.
    n_steps : int
        Number of samples.
    seed : int, default 0
        Seeds the levels.
    hold : int, default 1
        Samples each level is held.

    Returns
    -------
    ndarray, shape (n_steps, nu)
        The inputs.
    """
    n_steps, hold = _check_steps(n_steps), _check_steps(hold, "hold")
    rng = np.random.default_rng(seed)
    lo, hi = np.ravel(plant.action_space.low), np.ravel(plant.action_space.high)
    levels = rng.uniform(lo, hi, size=(-(-n_steps // hold), lo.size))
    return np.repeat(levels, hold, axis=0)[:n_steps]


def square_wave_excitation(plant, n_steps, seed=0, half_period=(8, 25)):
    """Full-amplitude inputs of alternating sign, each held a random number of samples.

    Near a pendulum's resonance (half a natural period in the range) the square wave
    pumps energy into the swing, so the record reaches states that uniform random
    levels at the same amplitude never reach (an arm that a torque bound cannot lift
    directly is swung up). It needs no measurement of the state.

    Parameters
    ----------
    plant : Plant
        Its ``action_space`` gives the amplitudes (the upper bound for positive
        half-waves, the lower for negative).
    n_steps : int
        Number of samples.
    seed : int, default 0
        Seeds the first sign and the half-periods.
    half_period : (int, int), default (8, 25)
        Half-periods drawn uniformly from ``lo .. hi`` samples (both included).

    Returns
    -------
    ndarray, shape (n_steps, nu)
        The inputs.

    Raises
    ------
    TypeError
        ``half_period`` not a pair of ints, a plant without an ``action_space``.
    ValueError
        ``half_period`` not ``1 <= lo <= hi``, ``n_steps < 1``.
    """
    n_steps = _check_steps(n_steps)
    plant = _check_plant(plant)
    try:
        lo_h, hi_h = half_period
    except (TypeError, ValueError):
        raise TypeError(f"half_period must be a pair (lo, hi) of ints, got {half_period!r}") from None
    # ints, not truncated floats: (7.9, 25) must not silently become (7, 25)
    lo_h, hi_h = check_int(lo_h, "half_period[0]", 1), check_int(hi_h, "half_period[1]", 1)
    if lo_h > hi_h:
        raise ValueError(f"half_period must have lo <= hi, got {half_period!r}")
    rng = np.random.default_rng(seed)
    lo, hi = np.ravel(plant.action_space.low), np.ravel(plant.action_space.high)
    sign, pieces, n = rng.choice([-1, 1]), [], 0
    while n < n_steps:
        k = int(rng.integers(lo_h, hi_h + 1))
        pieces.append(np.tile(hi if sign > 0 else lo, (k, 1)))
        n, sign = n + k, -sign
    return np.concatenate(pieces)[:n_steps]


class Replay:
    """A controller that plays back given inputs (open loop), the last one held.

    Parameters
    ----------
    inputs : array_like, shape (N, nu)
        The inputs, one row per step.

    Examples
    --------
    >>> import numpy as np
    >>> from sysid_deep.plants import PendulumPlant
    >>> data = closed_loop(PendulumPlant(), Replay(np.ones((5, 1))), 5, seed=0)
    >>> data.u.ravel().tolist()
    [1.0, 1.0, 1.0, 1.0, 1.0]
    """

    frame_shape = None

    def __init__(self, inputs):
        self.inputs = inputs
        self.t = 0

    def reset(self):
        """Start again from the first input."""
        self.t = 0

    def __call__(self, obs, info):
        """The next input, whatever the observation.

        Parameters
        ----------
        obs : ndarray
            The observation (ignored).
        info : dict
            The plant's info (ignored).

        Returns
        -------
        ndarray
            The next input.
        """
        u = self.inputs[min(self.t, len(self.inputs) - 1)]
        self.t += 1
        return u


def concatenate(records):
    """One record of frame records laid end to end (the name and ``Ts`` of the first).

    For looking at the records as one (a plot, a frame strip). To identify on
    several records, pass them merged (:func:`~sysid_deep.merge`) instead: a model
    trained on this record would see windows across the joins.

    Parameters
    ----------
    records : sequence of IdData
        Frame records with inputs and the same ``Ts`` and frame shape.

    Returns
    -------
    IdData
        The frames and inputs of every record, in order.

    Raises
    ------
    TypeError
        ``records`` is not a sequence of IdData.
    DataError
        No records, a record without frames or inputs, or records that differ in
        ``Ts``, frame shape, number of inputs or signal names (as :func:`~sysid_deep.merge`
        refuses them).
    """
    try:
        records = list(records) if not isinstance(records, IdData) else None
    except TypeError:
        records = None
    if records is None or not all(isinstance(r, IdData) for r in records):
        raise TypeError("records must be a sequence of IdData")
    if not records:
        raise DataError("records must hold at least one record, got none")
    for k, r in enumerate(records):
        if not r.is_image or r.u is None:
            raise DataError(f"records[{k}] must hold frames with inputs")
    # merge's checks of one system, and its samples end to end: one mechanism for both
    return MultiExperiment(records, "records").joined()


class Episode:
    """One round of :func:`learn_to_control`.

    Parameters
    ----------
    **kw
        The attributes below, by name (made by :func:`learn_to_control`).

    Attributes
    ----------
    n_frames : int
        Frames of interaction used to identify the model of this round.
    fit : ndarray
        The model's FIT_p on the held-out record, ``p = 1..8``.
    cost : float
        The closed-loop cost, ``-sum(reward)``, of the episode.
    goal_fraction : float
        Fraction of the episode's steps whose true state is in the goal.
    data : IdData
        The episode's record; ``states`` its true states. A record shorter than the
        model needs (an episode stopped early) is kept here but not trained on.
    solve_time_median, solve_time_max : float
        Seconds per MPC solve.
    identify_time : float
        Seconds to identify the model.
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def __repr__(self):
        return (f"Episode(frames={self.n_frames}, FIT_1={self.fit[0]:.1f}, FIT_8={self.fit[-1]:.1f}, "
                f"cost={self.cost:.1f}, goal={100 * self.goal_fraction:.0f}%)")


class LearningResult:
    """What :func:`learn_to_control` did, episode by episode.

    Each parameter is stored as the attribute of the same name.

    Parameters
    ----------
    episodes : list of Episode
        Every round, in order.
    model : DynamicModel or None
        The last model identified (None when Ctrl-C came before the first).
    data : MultiExperiment
        The records ``model`` was identified on: the excitation's pieces and the
        episodes before the last one, each a record of its own (``data.n_samples``
        frames; ``data.joined()`` lays them end to end); an episode shorter than the
        model needs is left out (it stays in its :class:`Episode`).
    validation : MultiExperiment
        The held-out excitation pieces the FIT is scored on.
    interrupted : bool
        Whether Ctrl-C ended the loop.
    n_interaction : int
        Frames recorded on the plant in all: the excitation and validation records
        and every episode, trained on or not.
    """

    def __init__(self, episodes, model, data, validation, interrupted, n_interaction):
        self.episodes, self.model, self.data = episodes, model, data
        self.validation, self.interrupted, self.n_interaction = validation, interrupted, n_interaction

    def table(self):
        """The per-episode table as text.

        Returns
        -------
        str
            One header line and one line per episode.
        """
        rows = [f"{'episode':>7} {'frames':>6} {'FIT_1':>6} {'FIT_8':>6} {'cost':>9} {'goal %':>6}"]
        for i, e in enumerate(self.episodes):
            rows.append(f"{i + 1:>7} {e.n_frames:>6} {e.fit[0]:6.1f} {e.fit[-1]:6.1f} {e.cost:9.1f} "
                        f"{100 * e.goal_fraction:6.1f}")
        return "\n".join(rows)

    def __repr__(self):
        return f"LearningResult({len(self.episodes)} episodes, {self.data.n_samples} frames)"


_HORIZONS = range(1, 9)  # the FIT_p that learn_to_control scores on the validation record


def training_interrupted(model):
    """Whether Ctrl-C stopped the training of a fitted model.

    :func:`sysid_deep.optimizers.minimize` catches the Ctrl-C and returns the
    parameters so far, so ``identify`` returns a usable, half-trained model; a loop
    that identifies again and again (:func:`learn_to_control`) asks this to stop.

    Parameters
    ----------
    model : object
        A fitted model.

    Returns
    -------
    bool
        True if the fit says Ctrl-C ended it (``interrupted_``: in any restart, the
        kept one or not) or, for a model loaded from a file written before that
        attribute, if any kept training stage (``stage_results_``, else
        ``training_result_``) says ``interrupted``; False for models fitted without
        an optimizer (N4SID, naive).
    """
    if getattr(model, "interrupted_", False):
        return True
    results = getattr(model, "stage_results_", None) or [getattr(model, "training_result_", None)]
    return any(getattr(r, "interrupted", False) for r in results)


def learn_to_control(plant, make_controller, *, goal, n_episodes=5, episode_steps=200, excitation_steps=400,
                     validation_steps=200, reset_options=None, method="joint", identify_options=None,
                     excitation_hold=1, excitation_restarts=None, excitation=None, excitation_reset=None, seed=0,
                     verbose=1):
    """Learn a model and a controller from interaction (identify, control, append, re-identify).

    Parameters
    ----------
    plant : Plant
        The plant to learn to control.
    make_controller : callable
        ``make_controller(model, data) -> controller`` for the current model and all
        data so far, a :class:`~sysid_deep.MultiExperiment` (e.g. an
        :class:`~sysid_deep.mpc.MPC` towards a target frame; its ``data=`` takes it).
    goal : callable
        ``goal(state) -> bool``: whether a true state is in the goal region.
    n_episodes : int, default 5
        Rounds of control and re-identification.
    episode_steps : int, default 200
        Steps of each controlled episode.
    excitation_steps : int, default 400
        Frames recorded under random excitation before the first model.
    validation_steps : int, default 200
        A second random-excitation record, never trained on: the FIT is scored on
        it (and it steers early stopping). It counts in the interaction.
    reset_options : dict, optional
        Passed to ``plant.reset`` at every episode (e.g. the start state).
    method : str, default "joint"
        The method of :func:`~sysid_deep.identify`.
    identify_options : dict, optional
        Settings of :func:`~sysid_deep.identify` (``random_state`` defaults to ``seed``
        and ``verbose`` to 0, for the methods that have them).
    excitation_hold : int, default 1
        Samples each random input level is held (the default excitation).
    excitation_restarts : int, optional
        Restart the plant from its random initial state every this many samples of
        the excitation and validation records; each piece is a record of its own
        (no window across the restarts). Default: one record each. Every piece, the
        last (``excitation_steps % excitation_restarts`` samples) included, must be
        as long as the model needs (``order + loss_horizon + 1`` for the deep models).
    excitation : callable, optional
        ``excitation(plant, n_steps, seed) -> inputs (n_steps, nu)`` for each piece;
        default :func:`random_excitation` with ``excitation_hold``
        (:func:`square_wave_excitation` swings a pendulum up).
    excitation_reset : callable, optional
        ``excitation_reset(seed) -> options or None``: the ``options`` of
        ``plant.reset`` for the excitation piece seeded ``seed`` (e.g. a start near
        where the controller must hold); None (the default, or returned) leaves the
        plant's own random start.
    seed : int, default 0
        Seeds the excitation and the identification.
    verbose : int, default 1
        Prints a line per episode.

    Returns
    -------
    LearningResult
        Ctrl-C (during an episode or an identification) stops the loop and returns
        what was learnt so far, with every episode recorded (``interrupted=True``).
        Ctrl-C during the excitation returns ``model=None``, no episode, and the
        records so far as ``data`` and ``validation`` (None when there are none).
        An episode or excitation piece that stopped early and is shorter than the
        model needs is kept out of the training data (with a warning); an episode
        stays in its :class:`Episode`.

    Raises
    ------
    TypeError
        ``goal``, ``make_controller``, ``excitation`` or ``excitation_reset`` is not
        callable.
    ValueError
        ``excitation_steps``, ``validation_steps``, ``excitation_restarts`` or
        ``episode_steps`` (with ``n_episodes > 1``) leaves a record shorter than the
        model needs (the message names the setting); a validation piece must also
        be long enough to score the 8-step predictions (``order + 8`` samples for
        the deep models, ``block_rows + 8`` for N4SID).
    DataError
        Every piece of the excitation or validation record stopped early (a
        non-finite frame) shorter than the model needs.

    Warns
    -----
    RuntimeWarning
        Ctrl-C stopped the loop, or an episode too short to train on was left out.
    """
    from .api import compare, identify

    n_episodes = _check_steps(n_episodes, "n_episodes")
    episode_steps = _check_steps(episode_steps, "episode_steps")
    if not callable(goal) or not callable(make_controller):
        raise TypeError("goal and make_controller must be callables")
    # quiet and seeded where the method has those settings (N4SID and naive have neither)
    defaults = {k: v for k, v in (("verbose", 0), ("random_state", seed)) if accepts(method, k)}
    options = {**defaults, **(identify_options or {})}
    excitation_steps = _check_steps(excitation_steps, "excitation_steps")
    validation_steps = _check_steps(validation_steps, "validation_steps")
    chunk = excitation_steps if excitation_restarts is None else _check_steps(excitation_restarts,
                                                                              "excitation_restarts")
    # identify refuses a record shorter than this: check the pieces before any interaction
    need, why = min_record_length(method, **options)
    if n_episodes > 1 and episode_steps < need:
        raise ValueError(f"episode_steps={episode_steps} is too short to train on: the model ({why}) needs "
                         f"records of at least {need} samples")
    # compare scores horizons 1..8 on each validation piece from t = first_defined(8) on:
    # order - 1 + 8 for the deep models, block_rows - 1 + 8 for N4SID (its initial state)
    space = getattr(plant, "observation_space", None)
    channels = None if getattr(space, "shape", None) is None else int(np.prod(space.shape))
    scored, why_scored = make_estimator(method, **options)._min_scored_length(_HORIZONS[-1], channels)
    need_valid = max(need, scored)
    why_valid = f"{why}, and {scored} for {_HORIZONS[-1]}-step predictions with {why_scored}"
    pieces = {"excitation_steps": (need, why), "validation_steps": (need_valid, why_valid)}
    for n, name in ((excitation_steps, "excitation_steps"), (validation_steps, "validation_steps")):
        shortest = min(n, chunk) if n % chunk == 0 else n % chunk
        least, because = pieces[name]
        if shortest < least:
            if excitation_restarts is None or n < least:
                raise ValueError(f"{name}={n} is too short: the model ({because}) needs records of at least "
                                 f"{least} samples")
            raise ValueError(f"excitation_restarts={excitation_restarts} cuts {name}={n} into pieces the last "
                             f"of which has {shortest} samples; the model ({because}) needs records of at least "
                             f"{least}: choose excitation_restarts >= {least} with {name} % excitation_restarts "
                             f"0 or >= {least}")

    if excitation is None:
        def excite_inputs(plant, n, s):
            return random_excitation(plant, n, s, excitation_hold)
    elif callable(excitation):
        excite_inputs = excitation
    else:
        raise TypeError(f"excitation must be None or a callable (plant, n_steps, seed) -> inputs, got "
                        f"{type(excitation).__name__}")
    if excitation_reset is not None and not callable(excitation_reset):
        raise TypeError(f"excitation_reset must be None or a callable seed -> reset options, got "
                        f"{type(excitation_reset).__name__}")

    def excite(n, s, name):
        need_piece = pieces[name][0]
        # pieces of `chunk` samples, each from the plant's own random start: a plant that
        # settles (a hanging pendulum) is seen away from its rest too. Returns the records
        # kept, the samples recorded and whether Ctrl-C stopped the excitation.
        recs, recorded = [], 0
        for k in range(0, n, chunk):
            steps = min(chunk, n - k)
            try:
                rec, info = closed_loop(plant, Replay(excite_inputs(plant, steps, s + k)), steps, seed=s + k,
                                        options=excitation_reset(s + k) if excitation_reset else None,
                                        name="interaction", return_info=True)
            except KeyboardInterrupt:  # on the piece's first step: nothing of it recorded
                return recs, recorded, True
            recorded += rec.N
            if rec.N < need_piece:
                warn_external(f"a piece of {name} stopped after {rec.N} samples ({info['stopped']}), fewer than "
                              f"the {need_piece} the model needs: left out", RuntimeWarning)
            else:
                recs.append(rec)
            if info["interrupted"]:
                return recs, recorded, True
        if not recs:
            raise DataError(f"every piece of {name} stopped early: no record of at least {need_piece} samples")
        return recs, recorded, False

    def stopped_in_excitation(recs, valid_recs, recorded):
        warn_external("learning interrupted (Ctrl-C) during the excitation; returning the records so far, no "
                      "model", RuntimeWarning)
        as_data = (lambda r: MultiExperiment(r, "records") if r else None)
        return LearningResult([], None, as_data(recs), as_data(valid_recs), True, recorded)

    recs, n_interaction, stop = excite(excitation_steps, seed, "excitation_steps")
    if stop:
        return stopped_in_excitation(recs, [], n_interaction)
    valid_recs, n_valid, stop = excite(validation_steps, seed + 10_000, "validation_steps")
    n_interaction += n_valid
    if stop:
        return stopped_in_excitation(recs, valid_recs, n_interaction)
    data, valid = MultiExperiment(recs, "records"), MultiExperiment(valid_recs, "records")
    # `data` stays the records of the last model; `train` gains the episodes as they come
    train, episodes, model, interrupted = data, [], None, False
    try:
        for ep in range(n_episodes):
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model = identify(train, method=method, validation_data=valid, **options)
            data = train
            if training_interrupted(model):
                # optimizers.minimize caught the Ctrl-C: keep the half-trained model, stop the loop
                raise KeyboardInterrupt
            t_id = time.perf_counter() - t0
            fit = compare(valid, model, horizons=_HORIZONS).fit[getattr(model, "method_name", method)]
            ctrl = make_controller(model, data)
            with warnings.catch_warnings(record=True):
                warnings.simplefilter("always")
                rec, info = closed_loop(plant, ctrl, episode_steps, seed=seed + 100 + ep, options=reset_options,
                                        return_info=True, name="episode")
            n_interaction += rec.N
            states = info["state"]
            times = getattr(ctrl, "solve_times_", np.zeros(1))
            e = Episode(n_frames=data.n_samples + valid.n_samples, fit=np.asarray(fit), cost=-float(info["reward"].sum()),
                        goal_fraction=float(np.mean([bool(goal(s)) for s in states])), data=rec, states=states,
                        solve_time_median=float(np.median(times)) if times.size else float("nan"),
                        solve_time_max=float(np.max(times)) if times.size else float("nan"), identify_time=t_id)
            episodes.append(e)
            if verbose:
                print(f"episode {ep + 1}: {e!r}", flush=True)
            if info["interrupted"]:
                raise KeyboardInterrupt
            if ep == n_episodes - 1:
                break
            if rec.N < need:
                warn_external(f"episode {ep + 1} stopped after {rec.N} samples ({info['stopped']}), fewer than "
                              f"the {need} the model needs ({why}): kept in its Episode, not trained on",
                              RuntimeWarning)
            else:
                train = MultiExperiment([train, rec], "records")
    except KeyboardInterrupt:
        interrupted = True
        warn_external(f"learning interrupted (Ctrl-C) after {len(episodes)} episodes; returning what was learnt",
                      RuntimeWarning)
    return LearningResult(episodes, model, data, valid, interrupted, n_interaction)

