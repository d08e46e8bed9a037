"""Plants that step: the paper's pendulum and tile, and Gymnasium's Pendulum-v1, seen as frames.

Every plant follows Gymnasium's ``Env`` API: ``reset(seed=..., options=...)`` returns
``(observation, info)``, ``step(action)`` returns ``(observation, reward, terminated,
truncated, info)``, and ``observation_space`` / ``action_space`` describe the frames
and the inputs. The observation is the gray frame in [0, 1], shape ``(H, W)``; the true
state is in ``info["state"]`` and the input actually applied (after clipping to the
action space) in ``info["u"]``.

The paper's two plants step the simulators of :mod:`sysid_deep.experiments` exactly
(the same ZOH matrices and renderers), so a model identified on
:func:`~sysid_deep.experiments.pendulum` records controls :class:`PendulumPlant`.
They need nothing beyond numpy: the plants implement the API themselves, with a small
:class:`Box` space that has the attributes of ``gymnasium.spaces.Box``, and
:func:`to_gymnasium` wraps any of them into a real ``gymnasium.Env`` for tooling that
checks types (``gymnasium.utils.env_checker``, wrappers, vectorisation).
:class:`GymPendulumPlant` needs the ``gym`` extra, since it runs Gymnasium's own
environment and renders it with pygame.
"""

import numpy as np

from .checks import check_int, check_positive
from .experiments import pendulum_zoh, render_pendulum, render_tile
from .readout import wrap_angle

__all__ = ["Box", "Plant", "PendulumPlant", "TilePlant", "GymPendulumPlant", "to_gymnasium"]


class Box:
    """A box in R^n with the attributes of ``gymnasium.spaces.Box``.

    Parameters
    ----------
    low, high : float or array_like
        Bounds, broadcast to ``shape``.
    shape : tuple of int, optional
        Default: the shape of ``low``.
    dtype : numpy dtype, default float64
        The dtype of the bounds and samples.
    seed : int, optional
        Seeds :meth:`sample`.

    Raises
    ------
    ValueError
        ``low`` exceeds ``high`` somewhere.
    """

    def __init__(self, low, high, shape=None, dtype=np.float64, seed=None):
        shape = np.shape(low) if shape is None else tuple(shape)
        self.shape = tuple(int(s) for s in shape)
        self.dtype = np.dtype(dtype)
        self.low = np.broadcast_to(np.asarray(low, dtype=self.dtype), self.shape).copy()
        self.high = np.broadcast_to(np.asarray(high, dtype=self.dtype), self.shape).copy()
        if np.any(self.low > self.high):
            raise ValueError(f"Box low must be <= high, got low={self.low} high={self.high}")
        self.seed(seed)

    def seed(self, seed=None):
        """Seed the generator of :meth:`sample`.

        Parameters
        ----------
        seed : int, optional
            The new seed of :meth:`sample`.

        Returns
        -------
        list of int
            ``[seed]``, as Gymnasium's spaces return.
        """
        self._rng = np.random.default_rng(seed)
        return [seed]

    def sample(self):
        """A uniform draw from the box.

        Returns
        -------
        ndarray
            Of shape ``shape``.
        """
        return self._rng.uniform(self.low, self.high).astype(self.dtype)

    def contains(self, x):
        """Whether ``x`` has the box's shape and lies inside it.

        Parameters
        ----------
        x : array_like
            A candidate element.

        Returns
        -------
        bool
            Whether ``x`` has the space's shape and lies within the bounds.
        """
        x = np.asarray(x)
        return bool(x.shape == self.shape and np.all(x >= self.low) and np.all(x <= self.high))

    def __repr__(self):
        lo, hi = (float(v.min()) if v.size else 0.0 for v in (self.low, self.high))
        return f"Box({lo:g}, {hi:g}, {self.shape}, {self.dtype})"


class Plant:
    """Base of the plants: seeding, input checks and clipping, time limit, the ``info`` dict.

    Subclasses set ``action_space``, ``observation_space`` and ``Ts`` and implement
    ``_reset_state(options)``, ``_advance(u)`` (returns the reward), ``_state()`` and
    ``_render()``.

    Parameters
    ----------
    max_episode_steps : int or None
        ``step`` returns ``truncated=True`` after this many steps; None never.

    Attributes
    ----------
    np_random : numpy.random.Generator
        Seeded by ``reset(seed=...)``.
    Ts : float
        Sample time, seconds.
    frame_shape : tuple of int
        ``observation_space.shape``.
    u_names : tuple of str or None
        The inputs' names, which the closed-loop records carry (None: IdData's
        defaults ``u1, ...``); those of the recorded data of the same system, so a
        closed-loop record merges with them.
    """

    metadata = {"render_modes": ["rgb_array"]}
    render_mode = "rgb_array"
    u_names = None

    def __init__(self, max_episode_steps=None):
        self.max_episode_steps = check_int(max_episode_steps, "max_episode_steps", 1, allow_none=True)
        self.np_random = np.random.default_rng()
        self._seed = None
        self._steps = None

    @property
    def frame_shape(self):
        """Shape ``(H, W)`` of the observed frames."""
        return self.observation_space.shape

    @property
    def unwrapped(self):
        """The plant itself (Gymnasium's ``Env.unwrapped``: no wrappers here)."""
        return self

    def _info(self, u=None):
        return {"state": np.array(self._state(), dtype=float),
                "u": np.zeros(self.action_space.shape) if u is None else u}

    def reset(self, *, seed=None, options=None):
        """Start an episode.

        Parameters
        ----------
        seed : int, optional
            Reseeds ``np_random`` (and so the random initial state).
        options : dict, optional
            ``{"state": ...}`` starts from the given state (see the subclass);
            other keys are the subclass's.

        Returns
        -------
        observation : ndarray, shape ``frame_shape``
            The first frame.
        info : dict
            ``"state"``: the true state; ``"u"``: zeros (no input applied yet).

        Raises
        ------
        TypeError
            ``options`` is not a dict or None.
        """
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        self._seed = seed
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        self._reset_state(dict(options or {}))
        self._steps = 0
        return self._render(), self._info()

    def step(self, action):
        """Apply ``action`` over one sample interval.

        Parameters
        ----------
        action : array_like, shape ``action_space.shape`` (a scalar for one input)
            Clipped to the action space (as Gymnasium's Pendulum-v1 clips its torque).

        Returns
        -------
        observation : ndarray, shape ``frame_shape``
            The frame after the step.
        reward : float
            The subclass's reward of the step.
        terminated : bool
            Always False: these plants have no terminal states.
        truncated : bool
            True once ``max_episode_steps`` steps were taken.
        info : dict
            ``"state"`` after the step and ``"u"``, the input applied.

        Raises
        ------
        RuntimeError
            Before ``reset``.
        ValueError
            For an action of the wrong size or a non-finite one.
        """
        if self._steps is None:
            raise RuntimeError("call reset() before step()")
        space = self.action_space
        u = np.asarray(action, dtype=float).reshape(-1)
        if u.size != int(np.prod(space.shape)):
            raise ValueError(f"action must have {int(np.prod(space.shape))} values, got shape {np.shape(action)}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action must be finite, got {u}")
        u = np.clip(u.reshape(space.shape), space.low, space.high)
        reward = float(self._advance(u))
        self._steps += 1
        truncated = self.max_episode_steps is not None and self._steps >= self.max_episode_steps
        return self._render(), reward, False, bool(truncated), self._info(u)

    def render(self):
        """The current frame (gray, in [0, 1]).

        Returns
        -------
        ndarray, shape ``frame_shape``
            The current frame.
        """
        return self._render()

    def close(self):
        """Release resources (nothing for the simulated plants)."""

    def __repr__(self):
        return f"{type(self).__name__}(frames {self.frame_shape}, action {self.action_space}, Ts={self.Ts})"


class PendulumPlant(Plant):
    """The paper's pendulum (Exp. 1) as a plant: torque in, 51 x 51 frame out.

    Steps the exact ZOH dynamics of :func:`~sysid_deep.experiments.pendulum_zoh` and
    draws with :func:`~sysid_deep.experiments.render_pendulum`, with the defaults of
    :func:`~sysid_deep.experiments.pendulum`, so its frames are those of the record
    for the same angles and torques.

    Parameters
    ----------
    size : int, default 51
        Frame side in pixels.
    Ts, inertia, damping, length, width : float
        As in :func:`~sysid_deep.experiments.pendulum`.
    max_torque : float, default 3.0
        The action space is ``[-max_torque, max_torque]`` N m; about the range of the
        default excitation of :func:`~sysid_deep.experiments.pendulum`.
    max_episode_steps : int, optional
        Steps after which ``step`` reports ``truncated`` (no limit by default).

    Notes
    -----
    ``reset(options={"state": (theta, omega)})`` starts there; without it the arm
    starts at rest at an angle drawn uniformly from ``[-pi, pi)``.
    ``options={"target": angle}`` sets the angle the reward refers to:
    ``reward = -wrap(theta - target)**2 - 0.001 u**2`` after each step (default target
    0).
    """

    u_names = ("torque",)  # as the recorded data name it (experiments, suite)

    def __init__(self, size=51, *, Ts=0.1, inertia=1.0, damping=1.0, length=19.0, width=1.4, max_torque=3.0,
                 max_episode_steps=None):
        super().__init__(max_episode_steps)
        self.A, self.B = pendulum_zoh(Ts, inertia, damping)
        self.Ts = float(Ts)
        render_pendulum(np.zeros(1), size, length, width)  # checks the drawing settings
        self.size, self.length, self.width = int(size), float(length), float(width)
        m = check_positive(max_torque, "max_torque")
        self.action_space = Box(-m, m, (1,))
        self.observation_space = Box(0.0, 1.0, (self.size, self.size))
        self.x = np.zeros(2)
        self.target = 0.0

    def _reset_state(self, options):
        state = options.pop("state", None)
        self.target = float(options.pop("target", 0.0))
        if options:
            raise ValueError(f"options has unknown keys {sorted(options)}; known: 'state', 'target'")
        if state is None:
            self.x = np.array([self.np_random.uniform(-np.pi, np.pi), 0.0])
        else:
            self.x = _state(state, 2, "options['state']")

    def _advance(self, u):
        self.x = self.A @ self.x + self.B * u[0]
        return -wrap_angle(self.x[0] - self.target) ** 2 - 1e-3 * u[0] ** 2

    def _state(self):
        return self.x

    def _render(self):
        return render_pendulum(self.x[:1], self.size, self.length, self.width)[0]


class TilePlant(Plant):
    """The paper's moving tile (Exp. 2) as a plant: position increments in, frame out.

    ``p[k+1] = p[k] + u[k]``, kept inside the frame (the position is clipped to where
    the whole tile is visible), drawn by :func:`~sysid_deep.experiments.render_tile`.

    Parameters
    ----------
    size : int, default 51
        Frame side in pixels.
    side : float, default 5.75
        Tile side in pixels.
    max_step : float, default 8.0
        The action space is ``[-max_step, max_step]^2`` pixels per sample.
    Ts : float, default 0.1
        Sample time in seconds.
    max_episode_steps : int, optional
        Steps after which ``step`` reports ``truncated`` (no limit by default).

    Raises
    ------
    ValueError
        The tile does not fit in the frame.

    Notes
    -----
    ``reset(options={"state": (x, y)})`` starts there (pixel coordinates of
    :func:`~sysid_deep.experiments.render_tile`); without it the position is uniform
    over the admissible square. ``options={"target": (x, y)}`` sets the reward's
    target, ``reward = -|p - target|^2`` (default the frame centre).
    """

    u_names = ("dx", "dy")  # as the recorded data name it (experiments, suite)

    def __init__(self, size=51, *, side=5.75, max_step=8.0, Ts=0.1, max_episode_steps=None):
        super().__init__(max_episode_steps)
        render_tile(np.zeros((1, 2)), size, side)  # checks the drawing settings
        if side >= size:
            raise ValueError(f"a tile of side {side:g} does not fit in a {size} x {size} frame")
        self.size, self.side, self.Ts = int(size), float(side), float(Ts)
        self.lo, self.hi = 0.5 * side - 0.5, size - 0.5 - 0.5 * side
        m = check_positive(max_step, "max_step")
        self.action_space = Box(-m, m, (2,))
        self.observation_space = Box(0.0, 1.0, (self.size, self.size))
        self.p = np.full(2, (size - 1) / 2.0)
        self.target = self.p.copy()

    def _reset_state(self, options):
        state = options.pop("state", None)
        target = options.pop("target", None)
        if options:
            raise ValueError(f"options has unknown keys {sorted(options)}; known: 'state', 'target'")
        self.target = np.full(2, (self.size - 1) / 2.0) if target is None else _state(target, 2, "options['target']")
        if state is None:
            self.p = self.np_random.uniform(self.lo, self.hi, size=2)
        else:
            self.p = np.clip(_state(state, 2, "options['state']"), self.lo, self.hi)

    def _advance(self, u):
        self.p = np.clip(self.p + u, self.lo, self.hi)
        return -float(np.sum((self.p - self.target) ** 2))

    def _state(self):
        return self.p

    def _render(self):
        return render_tile(self.p[None], self.size, self.side)[0]


def _state(value, n, name):
    x = np.asarray(value, dtype=float).reshape(-1)
    if x.size != n or not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be {n} finite numbers, got {value!r}")
    return x


class GymPendulumPlant(Plant):
    """Gymnasium's ``Pendulum-v1`` seen through the frame pipeline of ``sources.from_gymnasium``.

    The environment's rendering (500 x 500 RGB) is turned gray, cropped and resized
    exactly as :func:`~sysid_deep.sources.from_gymnasium` does, so a model identified
    on a recorded episode controls this plant; the reward is Gymnasium's own.

    Parameters
    ----------
    size : int or (int, int), default (51, 51)
        Frame size after gray conversion and resizing.
    crop : (top, left, height, width), optional
        As in :func:`~sysid_deep.sources.from_frames`.
    max_episode_steps : int or None, default 200
        Gymnasium's time limit of ``Pendulum-v1``.
    g : float, default 10.0
        Gravity of the environment.

    Raises
    ------
    TypeError, DataError
        A bad ``size`` or ``crop`` (see :func:`~sysid_deep.sources.check_frame_settings`),
        or a ``crop`` that does not fit in the 500 x 500 rendering.
    ImportError
        Without gymnasium (the ``gym`` extra).

    Notes
    -----
    The state is ``(theta, theta_dot)`` with ``theta = 0`` upright, as in Gymnasium.
    ``reset(options={"state": (theta, theta_dot)})`` starts there (``(pi, 0)`` hangs
    down at rest); without it Gymnasium's random start is used. Needs the ``gym``
    extra (``pip install "sysid_deep[gym]"``).
    """

    # None, as from_gymnasium names its records (u1): the suite's gym-pendulum records are
    # named "torque" but invert the frames, another camera whose records must not merge with these
    u_names = None

    def __init__(self, size=(51, 51), *, crop=None, max_episode_steps=200, g=10.0):
        from .sources import check_frame_settings

        # before the environment is built: a bad setting is refused by name, not at a render
        crop, size, _ = check_frame_settings(crop=crop, size=size)
        super().__init__(max_episode_steps)
        try:
            import gymnasium
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                'GymPendulumPlant needs gymnasium: pip install "sysid_deep[gym]"  (which brings '
                "gymnasium[classic-control] and pygame)"
            ) from exc
        self.crop, self.size = crop, size
        # the unwrapped environment: the time limit is this plant's own
        self.env = gymnasium.make("Pendulum-v1", render_mode="rgb_array", g=g).unwrapped
        self.Ts = float(self.env.dt)
        m = float(self.env.max_torque)
        self.action_space = Box(-m, m, (1,))
        self.env.reset(seed=0)
        shape = self._render().shape
        self.observation_space = Box(0.0, 1.0, shape)

    def _reset_state(self, options):
        state = options.pop("state", None)
        if options:
            raise ValueError(f"options has unknown keys {sorted(options)}; known: 'state'")
        # reset(seed=s) starts where from_gymnasium(seed=s) starts
        self.env.reset(seed=self._seed if self._seed is not None else int(self.np_random.integers(2**31 - 1)))
        if state is not None:
            self.env.state = _state(state, 2, "options['state']")

    def _advance(self, u):
        _, reward, _, _, _ = self.env.step(u)
        return reward

    def _state(self):
        return self.env.state

    def _render(self):
        from .sources import prepare_frames

        return prepare_frames(np.asarray(self.env.render())[None], self.size, crop=self.crop, name="env.render()")[0]

    def close(self):
        """Close Gymnasium's environment (its pygame surface)."""
        self.env.close()


def to_gymnasium(plant):
    """Wrap a plant into a ``gymnasium.Env`` with ``gymnasium.spaces.Box`` spaces.

    Parameters
    ----------
    plant : Plant
        The plant to wrap.

    Returns
    -------
    gymnasium.Env
        Delegates ``reset`` and ``step`` to ``plant``; observations are float64.

    Raises
    ------
    ImportError
        Without gymnasium (the ``gym`` extra).
    """
    import gymnasium
    from gymnasium import spaces

    if not isinstance(plant, Plant):
        raise TypeError(f"plant must be a sysid_deep.plants.Plant, got {type(plant).__name__}")

    class PlantEnv(gymnasium.Env):
        metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / plant.Ts))}
        render_mode = "rgb_array"

        def __init__(self):
            ob, ac = plant.observation_space, plant.action_space
            self.observation_space = spaces.Box(ob.low, ob.high, ob.shape, np.float64)
            self.action_space = spaces.Box(ac.low.astype(np.float32), ac.high.astype(np.float32), ac.shape,
                                           np.float32)
            self.plant = plant

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return plant.reset(seed=seed, options=options)

        def step(self, action):
            return plant.step(action)

        def render(self):
            gray = (np.clip(plant.render(), 0, 1) * 255).astype(np.uint8)
            return np.repeat(gray[:, :, None], 3, axis=2)

        def close(self):
            plant.close()

    PlantEnv.__name__ = PlantEnv.__qualname__ = f"{type(plant).__name__}Env"
    return PlantEnv()
