"""The paper's two experiments as simulators: a planar pendulum and a moving tile.

Both return an :class:`~sysid_deep.data.IdData` of gray frames in [0, 1] (background
0) with the inputs that drove them, and, on request, the true state for diagnostics.
The physics is simulated exactly in zero-order-hold (ZOH) discrete time; the images
are antialiased, so pixel values change continuously with the state (a model that
interpolates between frames has something to interpolate).

The paper gives the frame counts, image size and kind of input but not the physical
constants, the input signals or the drawing. The defaults here were chosen so the
naive previous-frame predictor scores the paper's FIT_p curve (its "const. pred."):
that curve measures how much a frame changes per step and over several steps relative
to the size of the object, which is what a learned model has to bridge. See
``docs/experiments.md`` for the tuning and the resulting curves.

Training, validation and test records are the same simulator with different seeds.
The paper shows its predictions on "validation data" without saying how it was
made; a second simulated record of the same system is the natural reading. Use
``seed`` for training, ``seed + VALIDATION_SEED_OFFSET`` for validation (early
stopping, choice among restarts) and ``seed + TEST_SEED_OFFSET`` for the reported
numbers, as :mod:`sysid_deep.reproduction` does.
"""


import numpy as np
from scipy.special import ndtri

from .checks import check_int, check_positive
from .data import IdData, MultiExperiment
from .exceptions import DataError

__all__ = [
    "pendulum",
    "moving_tile",
    "pendulum_zoh",
    "render_pendulum",
    "render_tile",
    "tile_coverage",
    "symmetric_copies",
    "SYMMETRIES",
    "VALIDATION_SEED_OFFSET",
    "TEST_SEED_OFFSET",
]

#: Added to the training seed, the seed of an independent validation record.
VALIDATION_SEED_OFFSET = 1000
#: Added to the training seed, the seed of an independent test record.
TEST_SEED_OFFSET = 2000

# frames rendered per vectorised block: bounds the temporaries (block x pixels floats)
# for long records while keeping the numpy calls large
_BLOCK = 512


# -- pendulum ----------------------------------------------------------------------------
def pendulum_zoh(Ts=0.1, inertia=1.0, damping=1.0):
    """Exact ZOH discretisation of the horizontal pendulum ``J theta'' = -b theta' + tau``.

    Parameters
    ----------
    Ts : float, default 0.1
        Sample time in seconds.
    inertia : float, default 1.0
        Moment of inertia ``J`` about the pivot, kg m^2.
    damping : float, default 1.0
        Viscous damping ``b``, N m s/rad.

    Returns
    -------
    A : ndarray, shape (2, 2)
        The state matrix.
    B : ndarray, shape (2,)
        The input vector: ``x[k+1] = A x[k] + B tau[k]`` for ``x = [theta, omega]`` and the torque held
        constant over each sample interval. With ``a = b / J`` and ``e = exp(-a Ts)``::

            A = [[1, (1 - e) / a],        B = [(Ts - (1 - e) / a) / b,
                 [0,  e         ]]              (1 - e) / b            ]

    Notes
    -----
    The arm moves in the horizontal plane, so gravity exerts no torque about the
    pivot: the only forces are the input torque and the viscous friction, and the
    dynamics are linear in ``(theta, omega)``. What makes the identification problem
    nonlinear is the camera: the image is a nonlinear, ``2 pi``-periodic function of
    the angle.
    """
    Ts = check_positive(Ts, "Ts")
    J = check_positive(inertia, "inertia")
    b = check_positive(damping, "damping")
    a = b / J
    # expm1 keeps (1 - e) accurate when a Ts is small
    one_minus_e = -np.expm1(-a * Ts)
    A = np.array([[1.0, one_minus_e / a], [0.0, 1.0 - one_minus_e]])
    B = np.array([(Ts - one_minus_e / a) / b, one_minus_e / b])
    return A, B


def render_pendulum(angles, size=51, length=19.0, width=1.4):
    """Draw the arm at the given angles: a bar from the frame centre, antialiased.

    Parameters
    ----------
    angles : array_like, shape (N,)
        Angles in radians, counter-clockwise from the image's +x axis (pointing
        right) as seen on screen; any real value (the image is ``2 pi``-periodic).
    size : int, default 51
        Frames are ``size x size`` pixels; the pivot is at the centre of the frame,
        ``((size - 1) / 2, (size - 1) / 2)`` in pixel coordinates.
    length : float, default 19.0
        Distance from the pivot to the tip of the bar's centre line, in pixels.
    width : float, default 1.4
        Thickness of the bar in pixels.

    Returns
    -------
    ndarray, shape (N, size, size)
        Gray values in [0, 1]. A pixel is 1 where its centre lies within
        ``(width - 1) / 2`` of the bar's centre line (the segment from the pivot to
        the tip), 0 beyond ``(width + 1) / 2``, and linear in the distance between:
        a one-pixel-wide edge ramp, so the sum of a pixel row across the bar is
        ``width`` and every pixel is Lipschitz in the angle with constant ``length``
        (a small rotation gives a proportionally small image change).
    """
    theta = np.asarray(angles, dtype=float).reshape(-1)
    size = check_int(size, "size", 3)
    length = check_positive(length, "length")
    width = check_positive(width, "width")
    c = (size - 1) / 2.0
    g = np.arange(size) - c
    # pixel centres relative to the pivot, y pointing up (rows count down)
    px = np.broadcast_to(g[None, :], (size, size)).ravel()
    py = np.broadcast_to(-g[:, None], (size, size)).ravel()
    out = np.empty((theta.size, size * size))
    for s in range(0, theta.size, _BLOCK):
        ex = np.cos(theta[s:s + _BLOCK])[:, None]
        ey = np.sin(theta[s:s + _BLOCK])[:, None]
        t = np.clip(px * ex + py * ey, 0.0, length)  # nearest point of the segment
        d = np.hypot(px - t * ex, py - t * ey)
        out[s:s + _BLOCK] = np.clip(0.5 * (width + 1.0) - d, 0.0, 1.0)
    return out.reshape(theta.size, size, size)


def pendulum(n_frames=400, size=51, seed=0, *, Ts=0.1, inertia=1.0, damping=1.0, torque_std=0.9,
             torque_hold=0.5, torque_mean=0.6, length=19.0, width=1.4, return_state=False):
    """The paper's Exp. 1: a 1-link arm in the horizontal plane, torque input, seen from above.

    Physics (continuous time, no gravity torque in the horizontal plane)::

        J theta''(t) = -b theta'(t) + tau(t)

    with the torque held constant over each sample interval, simulated exactly by its
    ZOH discretisation (see :func:`pendulum_zoh`)::

        a = b / J,   e = exp(-a Ts)
        omega[k+1] = e omega[k] + (1 - e) / b * tau[k]
        theta[k+1] = theta[k] + (1 - e) / a * omega[k] + (Ts - (1 - e) / a) / b * tau[k]

    Defaults: ``Ts = 0.1`` s, ``J = 1`` kg m^2, ``b = 1`` N m s/rad (time constant
    ``J / b = 1`` s, 10 samples).

    Excitation: a random multilevel torque. At every sample the torque switches with
    probability ``Ts / torque_hold`` (mean hold ``torque_hold = 0.5`` s) to a fresh level
    drawn from ``N(d * torque_mean, torque_std^2)``, ``torque_mean = 0.6`` N m,
    ``torque_std = 0.9`` N m, and otherwise keeps its level; the drift direction
    ``d = +-1`` is drawn once per record. The rate, a low-pass of the torque, wanders
    around 0.6 rad/s (0.06 rad per sample) and reverses now and then, so the arm
    rotates fully around rather than swinging about one angle, and it covers the
    circle *evenly* (how evenly is measured in docs/experiments.md). Without the drift (``torque_mean = 0``) the angle random-walks
    and some records visit parts of the circle only a handful of times, which a model
    learnt from pixels cannot generalise over. The arm starts at rest at an angle drawn
    uniformly from ``[-pi, pi)``.

    Rendering: see :func:`render_pendulum` (a 19-pixel bar, 1.4 pixels thick, from the
    centre of the 51 x 51 frame).

    Parameters
    ----------
    n_frames : int, default 400
        Number of samples ``N`` (the paper's 400).
    size : int, default 51
        Frame side in pixels (the paper's 51 x 51).
    seed : int or numpy.random.Generator, default 0
        Seed of the torque signal and the initial angle; the record is a deterministic
        function of it. Use ``seed + VALIDATION_SEED_OFFSET`` for an independent
        validation record (and ``seed + TEST_SEED_OFFSET`` for a test record).
    Ts : float, default 0.1
        Sample time in seconds.
    inertia, damping : float
        ``J`` (kg m^2) and ``b`` (N m s/rad).
    torque_std : float, default 0.9
        Standard deviation of the torque levels, N m.
    torque_hold : float, default 0.5
        Mean time a torque level is held, seconds.
    torque_mean : float, default 0.6
        Mean magnitude of the torque levels, N m (its sign is drawn once per record).
    length, width : float, default 19.0 and 1.4
        Bar length and thickness in pixels.
    return_state : bool, default False
        Also return the true state.

    Returns
    -------
    data : IdData
        Frames ``(N, size, size)``, input ``u`` ``(N, 1)`` the torque (N m) applied over
        ``[k Ts, (k + 1) Ts)``, and ``Ts``.
    state : ndarray, shape (N, 2)
        Only with ``return_state=True``: ``[theta, omega]`` at the sampling instants,
        rad and rad/s; ``theta`` is *not* wrapped (it is the integral of the rate), so
        the state satisfies the equations above exactly. Frame ``k`` is
        ``render_pendulum(theta[k])``.

    Raises
    ------
    TypeError, ValueError
        A setting has the wrong type or is out of range (the message names it), or
        the bar does not fit in the frame.

    Examples
    --------
    >>> from sysid_deep.experiments import pendulum, VALIDATION_SEED_OFFSET
    >>> train = pendulum(seed=0)
    >>> val = pendulum(seed=0 + VALIDATION_SEED_OFFSET)
    >>> train.frames.shape, train.u.shape
    ((400, 51, 51), (400, 1))
    """
    N = check_int(n_frames, "n_frames", 2)
    size = check_int(size, "size", 3)
    torque_std = check_positive(torque_std, "torque_std", allow_zero=True)
    torque_hold = check_positive(torque_hold, "torque_hold")
    torque_mean = check_positive(torque_mean, "torque_mean", allow_zero=True)
    length = check_positive(length, "length")
    width = check_positive(width, "width")
    if length + 0.5 * (width + 1.0) > (size - 1) / 2.0 + 0.5:
        raise ValueError(
            f"a bar of length {length:g} and width {width:g} does not fit in a {size} x {size} "
            f"frame (needs length + (width + 1) / 2 <= size / 2)"
        )
    A, B = pendulum_zoh(Ts, inertia, damping)
    rng = np.random.default_rng(seed)

    theta0 = rng.uniform(-np.pi, np.pi)
    direction = 1.0 if rng.uniform() < 0.5 else -1.0
    # one pair of normal draws per sample, in time order, so a shorter record is the
    # beginning of a longer one with the same seed; a switch happens when the first
    # draw falls below the normal quantile of the switching probability
    z = rng.standard_normal((N, 2))
    switch = z[:, 0] < ndtri(min(1.0, Ts / torque_hold))
    switch[0] = True
    levels = direction * torque_mean + torque_std * z[:, 1]
    tau = levels[np.cumsum(switch) - 1]

    state = np.empty((N, 2))
    state[0] = (theta0, 0.0)
    x = state[0].copy()
    for k in range(N - 1):
        x = A @ x + B * tau[k]
        state[k + 1] = x

    frames = render_pendulum(state[:, 0], size, length, width)
    data = IdData(frames, tau[:, None], Ts, u_names=("torque",), name="pendulum")
    return (data, state) if return_state else data


# -- moving tile ---------------------------------------------------------------------------
def tile_coverage(centres, size=51, side=5.75):
    """One axis of the tile's drawing: the fraction of each pixel the tile covers.

    :func:`render_tile` is separable, the frame being the outer product of the
    coverage of the rows and that of the columns, so this is also what a readout
    that matches templates needs (:func:`sysid_deep.readout.tile_readout`).

    Parameters
    ----------
    centres : array_like, shape (K,)
        Tile centres along one axis, in pixel coordinates (pixel ``i`` centred at ``i``).
    size : int, default 51
        Pixels along the axis.
    side : float, default 5.75
        Side of the square in pixels.

    Returns
    -------
    ndarray, shape (K, size)
        The length of ``[i - 1/2, i + 1/2]`` that ``[c - side / 2, c + side / 2]``
        covers, in [0, 1], for every centre ``c`` and pixel ``i``.
    """
    centres = np.asarray(centres, dtype=float).reshape(-1)
    size = check_int(size, "size", 1)
    side = check_positive(side, "side")
    i = np.arange(size)[None, :]
    lo = np.maximum(i - 0.5, centres[:, None] - 0.5 * side)
    hi = np.minimum(i + 0.5, centres[:, None] + 0.5 * side)
    return np.clip(hi - lo, 0.0, 1.0)


def render_tile(positions, size=51, side=5.75):
    """Draw an axis-aligned square tile at sub-pixel positions, by exact area coverage.

    Parameters
    ----------
    positions : array_like, shape (N, 2)
        Tile centres ``[x, y]`` in pixel coordinates: ``x`` along the columns, ``y``
        along the rows (downwards), pixel ``(row i, column j)`` centred at
        ``(x, y) = (j, i)``.
    size : int, default 51
        Frames are ``size x size`` pixels.
    side : float, default 5.75
        Side of the square in pixels.

    Returns
    -------
    ndarray, shape (N, size, size)
        Each pixel's value is the fraction of its area the tile covers (a box
        filter), in [0, 1]: continuous (Lipschitz) in the position, with the frame's
        sum equal to ``side**2`` and its intensity centroid within ``1 / (8 side)``
        pixels of the true centre while the tile is inside the frame.
    """
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    cx, cy = tile_coverage(pos[:, 0], size, side), tile_coverage(pos[:, 1], size, side)
    # a square's coverage is separable: (row coverage) x (column coverage)
    return cy[:, :, None] * cx[:, None, :]


def _reflect(z, lo, hi):
    """Fold ``z`` into ``[lo, hi]`` by mirror reflections at the ends (any number of them)."""
    w = hi - lo
    r = np.mod(z - lo, 2.0 * w)
    return lo + np.where(r > w, 2.0 * w - r, r)


def moving_tile(n_frames=601, size=51, seed=0, *, Ts=0.1, side=5.75, step_std=4.0, drift=0.05,
                return_state=False):
    """The paper's Exp. 2: a square tile moving in the image plane, position increments as input.

    Dynamics (a discrete-time integrator, exact for any ``Ts``)::

        p[k+1] = p[k] + u[k],      p = [x, y] (pixels),  u = [dx, dy] (pixels per sample)

    The input is a velocity command held over the sample interval, so the ZOH
    discretisation of ``p'(t) = u(t) / Ts`` is this integrator exactly.

    Excitation: the increments are a random walk's steps with a weak restoring drift
    toward the frame centre ``c``, folded back at the borders::

        proposal  q[k] = p[k] - drift (p[k] - c) + step_std e[k],   e[k] ~ N(0, I)
        p[k+1]    = reflect(q[k]) into [side/2 - 1/2, size - 1/2 - side/2]^2
        u[k]      = p[k+1] - p[k]

    ``u`` is defined as the increment actually applied, so the input *equals* the motion
    (no hidden clipping) and the tile always lies entirely inside the frame. Defaults:
    ``step_std = 4`` pixels per sample and ``drift = 0.05`` (a stationary spread of
    about 13 pixels about the centre, so the tile visits the whole frame and reflects
    on only about 5 % of the steps). The tile starts at a uniformly drawn position.

    Rendering: see :func:`render_tile` (a 5.75-pixel square, exact area coverage).

    Parameters
    ----------
    n_frames : int, default 601
        Number of samples ``N`` (the paper's 601).
    size : int, default 51
        Frame side in pixels.
    seed : int or numpy.random.Generator, default 0
        Seed of the inputs and the initial position; the record is a deterministic
        function of it. Use ``seed + VALIDATION_SEED_OFFSET`` for a validation record
        (and ``seed + TEST_SEED_OFFSET`` for a test record).
    Ts : float, default 0.1
        Sample time in seconds (the dynamics are per sample; ``Ts`` only labels time).
    side : float, default 5.75
        Side of the tile in pixels.
    step_std : float, default 4.0
        Standard deviation of the random part of each increment, per axis, pixels.
    drift : float in [0, 1), default 0.05
        Fraction of the offset from the centre removed per step by the proposal.
    return_state : bool, default False
        Also return the true state.

    Returns
    -------
    data : IdData
        Frames ``(N, size, size)``, inputs ``u`` ``(N, 2)`` = ``[dx, dy]`` in pixels,
        and ``Ts``. ``u[N-1]`` is drawn like the others but moves nothing in the record.
    state : ndarray, shape (N, 2)
        Only with ``return_state=True``: the tile centre ``[x, y]`` in the pixel
        coordinates of :func:`render_tile` (``x`` column, ``y`` row).

    Raises
    ------
    TypeError, ValueError
        A setting has the wrong type or is out of range (the message names it), or
        the tile does not fit in the frame.
    """
    N = check_int(n_frames, "n_frames", 2)
    size = check_int(size, "size", 2)
    side = check_positive(side, "side")
    step_std = check_positive(step_std, "step_std", allow_zero=True)
    drift = check_positive(drift, "drift", allow_zero=True)
    Ts = check_positive(Ts, "Ts")
    if drift >= 1.0:
        raise ValueError(f"drift must be in [0, 1), got {drift}")
    if side >= size:
        raise ValueError(f"a tile of side {side:g} does not fit in a {size} x {size} frame")
    lo, hi = 0.5 * side - 0.5, size - 0.5 - 0.5 * side
    c = (size - 1) / 2.0
    rng = np.random.default_rng(seed)

    pos = np.empty((N, 2))
    pos[0] = rng.uniform(lo, hi, size=2)
    noise = step_std * rng.standard_normal((N, 2))
    u = np.empty((N, 2))
    p = pos[0]
    for k in range(N):
        q = _reflect(p - drift * (p - c) + noise[k], lo, hi)
        u[k] = q - p
        if k + 1 < N:
            # p + u, not q: makes the state satisfy p[k+1] = p[k] + u[k] to the last bit
            p = p + u[k]
            pos[k + 1] = p

    frames = render_tile(pos, size, side)
    data = IdData(frames, u, Ts, u_names=("dx", "dy"), name="moving tile")
    return (data, pos) if return_state else data


# -- the symmetries of the square ----------------------------------------------------------

#: The 8 symmetries of the square as ``(mirror, quarter_turns)``: ``k`` quarter turns
#: (``numpy.rot90``), first without and then after a mirror (rows reversed).
SYMMETRIES = tuple((flip, k) for flip in (False, True) for k in range(4))


def _square_map(flip, k, size):
    """The affine map ``x -> M x + c`` of pixel positions ``(column, row)`` under a row mirror, then ``k`` quarter turns."""
    M, c = np.eye(2), np.zeros(2)
    if flip:  # rows reversed: y -> size - 1 - y
        M, c = np.diag([1.0, -1.0]), np.array([0.0, size - 1.0])
    R = np.array([[0.0, 1.0], [-1.0, 0.0]])  # np.rot90 once: (x, y) -> (y, size - 1 - x)
    for _ in range(k):
        M, c = R @ M, R @ c + np.array([0.0, size - 1.0])
    return M, c


def symmetric_copies(data, experiment="pendulum", state=None):
    """A record of either experiment under the 8 symmetries of the square: 8 exact records.

    Both simulators are invariant under the quarter turns and mirrors of the frame,
    and their renderers exactly so, which makes 8 records of valid dynamics from one
    (a training set 8 times as large, for the price of the simulator's knowledge):

    - ``"pendulum"``: the arm lies in the horizontal plane (no gravity torque) with
      its pivot at the centre pixel, so a quarter turn adds ``pi / 2`` to the angle
      and keeps the torque, and a mirror negates the angle, the rate and the torque
      (it reverses the sense of rotation);
    - ``"tile"``: the tile's range, its drift toward the centre and its folding at
      the borders are centred, so the centre and the increments turn with the frame
      (the increments by the linear part of the map).

    The copies are a :class:`~sysid_deep.data.MultiExperiment`: the models' ``fit``
    trains on them without joining them end to end.

    Parameters
    ----------
    data : IdData
        A record of the experiment (:func:`pendulum` or :func:`moving_tile`), square
        frames with its inputs (1 torque, or 2 increments).
    experiment : {"pendulum", "tile"}, default "pendulum"
        Which simulator made ``data``: the symmetry acts on its inputs.
    state : ndarray, shape (N, 2), optional
        The record's true state (``return_state=True``): angle and rate, or the tile's
        centre; the state of each copy is returned beside the copies.

    Returns
    -------
    copies : MultiExperiment
        The 8 records, in the order of :data:`SYMMETRIES` (the first is ``data``'s
        own frames and inputs); Ts and names as ``data``.
    states : list of ndarray
        With ``state`` only: the true state of each copy.

    Raises
    ------
    TypeError
        ``data`` is not an IdData.
    ValueError
        ``experiment`` is not one of the two.
    DataError
        Frames that are not square, inputs other than the experiment's, or a
        ``state`` of another shape.

    Examples
    --------
    >>> import sysid_deep as sd
    >>> copies = sd.experiments.symmetric_copies(sd.experiments.pendulum(n_frames=50, seed=0))
    >>> copies.Ne, copies.lengths[0]
    (8, 50)
    """
    if not isinstance(data, IdData):
        raise TypeError(f"data must be a sysid_deep.IdData, got {type(data).__name__}")
    nu = {"pendulum": 1, "tile": 2}
    if experiment not in nu:
        raise ValueError(f"experiment must be 'pendulum' or 'tile', got {experiment!r}")
    shape = data.frame_shape
    if shape is None or shape[0] != shape[1]:
        raise DataError(f"data must hold square frames for the symmetries of the square, got "
                        f"{'signals' if shape is None else f'frames {shape}'}")
    if data.nu != nu[experiment]:
        raise DataError(f"data must have the {experiment}'s nu={nu[experiment]} inputs, got nu={data.nu}")
    if state is not None:
        state = np.asarray(state, dtype=float)
        if state.shape != (data.N, 2):
            raise DataError(f"state must have shape ({data.N}, 2) like the record, got {state.shape}")
    frames, u, size = data.frames, data.u, shape[0]
    copies, states = [], []
    for flip, k in SYMMETRIES:
        F = frames[:, ::-1, :] if flip else frames
        if experiment == "pendulum":
            sign = -1.0 if flip else 1.0
            uk = sign * u
            xk = None if state is None else np.column_stack([sign * state[:, 0] + k * np.pi / 2, sign * state[:, 1]])
        else:
            M, c = _square_map(flip, k, size)
            uk = u @ M.T
            xk = None if state is None else state @ M.T + c
        copies.append(IdData(np.rot90(F, k, axes=(1, 2)), uk, data.Ts, y_names=data.y_names,
                             u_names=data.u_names or None, name=data.name))
        states.append(xk)
    copies = MultiExperiment(copies)
    return copies if state is None else (copies, states)
