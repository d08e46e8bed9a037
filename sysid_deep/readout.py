"""Reading the state back from frames: the simulators' inverse renderers.

FIT_p scores pixels, and on mostly black frames a faint blur near the likely place
scores well. What a user (or a controller) needs is the *state* a predicted frame
shows. For the paper's two simulators the state that a frame shows can be read back
by template matching against the simulator's own renderer:

- the pendulum's angle: the normalised correlation of the frame with
  :func:`~sysid_deep.experiments.render_pendulum` at ``n_angles`` equally spaced
  angles, the best one refined by a parabola through it and its neighbours;
- the tile's centre: the same with :func:`~sysid_deep.experiments.render_tile` on a
  grid of ``step`` pixels over every position the simulator can produce. The tile
  renderer is separable (row coverage times column coverage), so the correlation
  with every template of the grid is two small matrix products per frame.

On a rendered frame the template of the true state matches perfectly and the
readout error is below the grid's half step (0.25 degrees, 0.25 pixels per axis for
the defaults) before refinement. The intensity centroid is not an exact inverse of
the tile renderer (a partly covered edge pixel counts at its centre, up to
``1 / (8 side)`` pixels off) and is meaningless on a blurred prediction with a second
blob, which is why template matching is used for both.

A :class:`StateReadout` bundles a reader with the distance it is scored in; pass
one, with the true state, to :func:`sysid_deep.compare` to get the state error per
horizon beside FIT_p.
"""

import numpy as np

from .checks import check_flag, check_int, check_positive
from .exceptions import DataError
from .experiments import render_pendulum, render_tile, tile_coverage

__all__ = ["StateReadout", "pendulum_readout", "tile_readout", "read_pendulum", "read_tile",
           "wrap_angle", "feature_r2"]


def _frames(frames, size):
    F = np.asarray(frames, dtype=float)
    if F.ndim == 2:
        F = F[None]
    if F.ndim != 3 or F.shape[1:] != (size, size):
        raise DataError(f"frames must have shape (N, {size}, {size}), got {np.shape(frames)}")
    if not np.all(np.isfinite(F)):
        raise DataError("frames must be finite")
    return F


def wrap_angle(angle):
    """Wrap angles (radians) to ``(-pi, pi]``.

    Parameters
    ----------
    angle : array_like
        Angles in radians, any real values.

    Returns
    -------
    ndarray
        ``angle`` plus the multiple of ``2 pi`` that puts it in ``(-pi, pi]``.
    """
    a = np.asarray(angle, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # in [-pi, pi)
    return np.where(w == -np.pi, np.pi, w)


def _parabola(s_minus, s_0, s_plus):
    """Offset in (-1/2, 1/2) grid steps of the vertex of the parabola through three scores."""
    curv = s_minus - 2.0 * s_0 + s_plus
    with np.errstate(divide="ignore", invalid="ignore"):
        off = 0.5 * (s_minus - s_plus) / curv
    # a flat or inverted neighbourhood (curv >= 0) has no interior peak: keep the grid point
    return np.where(curv < 0, np.clip(off, -0.5, 0.5), 0.0)


def read_pendulum(frames, *, n_angles=720, refine=True, size=51, length=19.0, width=1.4):
    """Angle shown by each frame of the pendulum, by template matching.

    Parameters
    ----------
    frames : array_like, shape (N, size, size) or (size, size)
        Frames, true or predicted (any real values).
    n_angles : int, default 720
        Templates at the angles ``-pi + 2 pi k / n_angles`` (a half-degree grid).
    refine : bool, default True
        Refine the best angle by the vertex of the parabola through its score and its
        two neighbours' (the correlation is smooth in the angle).
    size : int, default 51
        Frame side in pixels, as in :func:`~sysid_deep.experiments.render_pendulum`.
    length, width : float, default 19.0 and 1.4
        Bar length and thickness in pixels, as in
        :func:`~sysid_deep.experiments.render_pendulum`.

    Returns
    -------
    ndarray, shape (N,)
        Angles in ``(-pi, pi]``: the one whose rendered frame has the largest
        normalised correlation with the frame. A frame with no correlation with any
        template (all zeros) reads as the first grid angle.

    Raises
    ------
    DataError
        If ``frames`` do not have the renderer's shape or are not finite.
    """
    n_angles = check_int(n_angles, "n_angles", 8)
    refine = check_flag(refine, "refine")
    F = _frames(frames, size).reshape(-1, size * size)
    grid = -np.pi + 2.0 * np.pi * np.arange(n_angles) / n_angles
    T = render_pendulum(grid, size, length, width).reshape(n_angles, -1)
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    S = F @ T.T
    k = np.argmax(S, axis=1)
    angle = grid[k]
    if refine:
        rows = np.arange(S.shape[0])
        off = _parabola(S[rows, (k - 1) % n_angles], S[rows, k], S[rows, (k + 1) % n_angles])
        angle = angle + off * (2.0 * np.pi / n_angles)
    return wrap_angle(angle)


def read_tile(frames, *, step=0.5, refine=True, size=51, side=5.75):
    """Centre of the tile shown by each frame, by template matching on a grid.

    Parameters
    ----------
    frames : array_like, shape (N, size, size) or (size, size)
        Frames, true or predicted (any real values).
    step : float, default 0.5
        Grid step of the candidate centres, pixels, over the positions the simulator
        produces, ``[side/2 - 1/2, size - 1/2 - side/2]`` on each axis.
    refine : bool, default True
        Refine the best grid point along each axis by a parabola through the scores
        of its two neighbours on that axis.
    size : int, default 51
        Frame side in pixels, as in :func:`~sysid_deep.experiments.render_tile`.
    side : float, default 5.75
        Tile side in pixels, as in :func:`~sysid_deep.experiments.render_tile`.

    Returns
    -------
    ndarray, shape (N, 2)
        Centres ``[x, y]`` (column, row), pixels: the template with the largest
        normalised correlation with the frame.

    Raises
    ------
    DataError
        If ``frames`` do not have the renderer's shape or are not finite.
    """
    step = check_positive(step, "step")
    refine = check_flag(refine, "refine")
    F = _frames(frames, size)
    lo, hi = 0.5 * side - 0.5, size - 0.5 - 0.5 * side
    grid = np.arange(lo, hi + 1e-9, float(step))
    C = tile_coverage(grid, size, side)  # (n_grid, size): one axis' coverage at every centre
    C /= np.linalg.norm(C, axis=1, keepdims=True)
    # the score of centre (x_j, y_i) is C[i] . F . C[j]: rows are y, columns x
    S = np.einsum("ir,nrc,jc->nij", C, F, C, optimize=True)
    n = S.shape[0]
    flat = np.argmax(S.reshape(n, -1), axis=1)
    iy, ix = np.divmod(flat, grid.size)
    x, y = grid[ix], grid[iy]
    if refine:
        rows, last = np.arange(n), grid.size - 1
        inner_x, inner_y = (ix > 0) & (ix < last), (iy > 0) & (iy < last)
        jx0, jx1 = np.clip(ix - 1, 0, last), np.clip(ix + 1, 0, last)
        jy0, jy1 = np.clip(iy - 1, 0, last), np.clip(iy + 1, 0, last)
        s0 = S[rows, iy, ix]
        x = x + step * np.where(inner_x, _parabola(S[rows, iy, jx0], s0, S[rows, iy, jx1]), 0.0)
        y = y + step * np.where(inner_y, _parabola(S[rows, jy0, ix], s0, S[rows, jy1, ix]), 0.0)
    return np.column_stack([x, y])


class StateReadout:
    """A reader of the state from frames, with the distance the state error is scored in.

    Parameters
    ----------
    read : callable
        ``read(frames) -> (N, k)`` (or ``(N,)``) array: the quantity each frame shows.
    from_state : callable
        ``from_state(state) -> (N, k)`` array: the same quantity from the simulator's
        true state (e.g. the angle column of the pendulum's ``[theta, omega]``).
    periodic : bool, default False
        The quantity is one angle in radians: errors are wrapped to ``(-pi, pi]``.
    unit : str, default "px"
        Unit of the reported errors (``"deg"`` reports periodic errors in degrees).
    name : str, default "state"
        What is read, for tables (``"angle"``, ``"position"``).
    render : callable, optional
        ``render(values) -> (N, H, W)`` frames showing the read-back quantities (the
        simulator's renderer): :func:`sysid_deep.plot.frames` outlines them.

    Raises
    ------
    TypeError
        ``read``, ``from_state`` or ``render`` is not callable.

    Examples
    --------
    >>> from sysid_deep.experiments import pendulum
    >>> from sysid_deep.readout import pendulum_readout
    >>> data, state = pendulum(n_frames=20, return_state=True)
    >>> r = pendulum_readout()
    >>> bool(r.error(r(data.frames), r.from_state(state)).max() < 0.25)
    True
    """

    def __init__(self, read, from_state, periodic=False, unit="px", name="state", render=None):
        if not callable(read) or not callable(from_state) or not (render is None or callable(render)):
            raise TypeError("read, from_state and render must be callables")
        self.render = render
        self.read = read
        self.from_state = from_state
        self.periodic = bool(periodic)
        self.unit = str(unit)
        self.name = str(name)

    def __call__(self, frames):
        """The quantity shown by each frame, shape ``(N, k)``.

        Parameters
        ----------
        frames : array_like, shape (N, H, W)

        Returns
        -------
        ndarray, shape (N, k)
        """
        out = np.asarray(self.read(frames), dtype=float)
        return out.reshape(out.shape[0], -1)

    def error(self, estimate, true):
        """Distance between read-back and true quantities, one value per sample.

        Parameters
        ----------
        estimate, true : array_like, shape (N, k) or (N,)
            The read-back and the true quantities, one row per sample.

        Returns
        -------
        ndarray, shape (N,)
            The wrapped absolute angle difference (in degrees when ``unit="deg"``) for
            a periodic quantity, else the Euclidean distance.

        Raises
        ------
        DataError
            If the shapes differ.
        """
        a = np.asarray(estimate, dtype=float)
        b = np.asarray(true, dtype=float)
        a, b = a.reshape(a.shape[0], -1), b.reshape(b.shape[0], -1)
        if a.shape != b.shape:
            raise DataError(f"estimate and true state must have the same shape, got {a.shape} and {b.shape}")
        if self.periodic:
            e = np.abs(wrap_angle(a - b)).max(axis=1)
            return np.degrees(e) if self.unit == "deg" else e
        return np.linalg.norm(a - b, axis=1)

    def structure_target(self, state):
        """What a model's features should map to: the quantity, an angle as ``(cos, sin)``.

        A rotating arm's features lie on a loop, so its angle is a smooth function of
        them only through its cosine and sine; :func:`feature_r2` scores the features
        against this.

        Parameters
        ----------
        state : array_like, shape (N, ...)
            The simulator's true state.

        Returns
        -------
        ndarray, shape (N, k), or (N, 2) for a periodic quantity
            The quantity read from ``state``; an angle as its cosine and sine.
        """
        q = np.asarray(self.from_state(state), dtype=float)
        q = q.reshape(q.shape[0], -1)
        return np.column_stack([np.cos(q[:, 0]), np.sin(q[:, 0])]) if self.periodic else q

    def __repr__(self):
        return f"StateReadout(name={self.name!r}, unit={self.unit!r}, periodic={self.periodic})"


def pendulum_readout(**settings):
    """The angle readout of :func:`~sysid_deep.experiments.pendulum`, errors in degrees.

    Parameters
    ----------
    **settings
        Passed to :func:`read_pendulum` (``n_angles``, ``refine``, ``size``,
        ``length``, ``width``); use the simulator's ``size``, ``length`` and
        ``width`` if they are not the defaults.

    Returns
    -------
    StateReadout
        ``from_state`` takes the simulator's ``(N, 2)`` state ``[theta, omega]``.
    """
    look = {k: settings[k] for k in ("size", "length", "width") if k in settings}
    return StateReadout(lambda F: read_pendulum(F, **settings), lambda s: np.asarray(s, dtype=float)[:, :1],
                        periodic=True, unit="deg", name="angle",
                        render=lambda v: render_pendulum(np.asarray(v)[:, 0], **look))


def tile_readout(**settings):
    """The position readout of :func:`~sysid_deep.experiments.moving_tile`, errors in pixels.

    Parameters
    ----------
    **settings
        Passed to :func:`read_tile` (``step``, ``refine``, ``size``, ``side``).

    Returns
    -------
    StateReadout
        ``from_state`` takes the simulator's ``(N, 2)`` state ``[x, y]``.
    """
    look = {k: settings[k] for k in ("size", "side") if k in settings}
    return StateReadout(lambda F: read_tile(F, **settings), lambda s: np.asarray(s, dtype=float)[:, :2],
                        periodic=False, unit="px", name="position", render=lambda v: render_tile(v, **look))


def feature_r2(features, target, degree=2, *, train_features=None, train_target=None):
    """Share of the target's variance a polynomial map of the features explains.

    The least-squares fit of every monomial of the features up to ``degree`` (with a
    constant) to the target, and ``R^2 = 1 - SS_res / SS_tot`` pooled over the
    target's columns. For the tile, ``degree=2`` with the joint model's two features
    and the true centre checks the paper's picture of the feature space (the image's
    corners at the corners of the feature region) by a number.

    With ``train_features`` and ``train_target`` the map is fitted on them (a training
    record) and scored on ``features`` and ``target`` (a test record): the map a user
    would have, not one fitted to the very frames it is scored on. Without them it is
    fitted and scored on the same data (in-sample).

    Parameters
    ----------
    features : array_like, shape (N, m)
        A model's features, one row per sample: the data scored.
    target : array_like, shape (N, k) or (N,)
        The quantity to explain (for example :meth:`StateReadout.structure_target`).
    degree : int, default 2
        The highest degree of the monomials.
    train_features : array_like, shape (M, m), optional
        Features to fit the map on (with ``train_target``); default ``features``.
    train_target : array_like, shape (M, k) or (M,), optional
        The target of ``train_features``; default ``target``.

    Returns
    -------
    float
        At most 1, 1 for an exact polynomial relation; at least 0 in-sample, possibly
        negative out of sample (a map worse than the test target's mean).

    Raises
    ------
    DataError
        If the arrays disagree in length or in columns, the fitted data hold too few
        samples for the fit, or only one of ``train_features`` and ``train_target``
        is given.
    """
    degree = check_int(degree, "degree", 1)
    if (train_features is None) != (train_target is None):
        raise DataError("train_features and train_target must be given together, got only "
                        + ("train_features" if train_target is None else "train_target"))

    def pair(Z, Y, names):
        Z, Y = np.asarray(Z, dtype=float), np.asarray(Y, dtype=float)
        Z, Y = Z.reshape(Z.shape[0], -1), Y.reshape(Y.shape[0], -1)
        if Z.shape[0] != Y.shape[0]:
            raise DataError(f"{names[0]} and {names[1]} must have the same length, got {Z.shape[0]} and {Y.shape[0]}")
        return Z, Y

    Z, Y = pair(features, target, ("features", "target"))
    Zf, Yf = (Z, Y) if train_features is None else pair(train_features, train_target,
                                                       ("train_features", "train_target"))
    if Zf.shape[1] != Z.shape[1] or Yf.shape[1] != Y.shape[1]:
        raise DataError(f"train_features and train_target must have the columns of features and target "
                        f"({Z.shape[1]} and {Y.shape[1]}), got {Zf.shape[1]} and {Yf.shape[1]}")
    from sklearn.preprocessing import PolynomialFeatures

    poly = PolynomialFeatures(degree).fit(Zf)
    A = poly.transform(Zf)
    if Zf.shape[0] <= A.shape[1]:
        raise DataError(f"need more than {A.shape[1]} samples for a degree-{degree} fit, got {Zf.shape[0]}")
    coef, *_ = np.linalg.lstsq(A, Yf, rcond=None)
    res = Y - poly.transform(Z) @ coef
    return float(1.0 - np.sum(res**2) / np.sum((Y - Y.mean(axis=0)) ** 2))
