"""Identification data: outputs (signals or image frames), inputs and sample time.

:class:`IdData` plays the role of MATLAB's ``iddata``: it is what every function of
the package takes and returns. Arrays are *time first*: ``y`` is ``(N, ny)`` for
signals or ``(N, H, W)`` for a stack of gray frames, ``u`` is ``(N, nu)``.

:func:`merge` plays the role of MATLAB's ``merge(z1, z2, ...)``: several records of
one system (experiments) as one :class:`MultiExperiment`, which the models' ``fit``
trains on without joining the records end to end.
"""

import json
import numbers
import os
import secrets
import zipfile

import numpy as np

from .checks import check_path, check_real_array, check_save_path
from .exceptions import DataError, DataWarning, warn_external

__all__ = ["IdData", "MultiExperiment", "merge", "as_record", "as_records", "check_same_system", "transposed_hint",
           "as_float_array", "npz_kind", "read_npz", "write_npz_atomic"]


def as_float_array(x, name, ndim=None, allow_none=False):
    """Return a float64 copy of ``x``, checked to be finite and of the given rank.

    Parameters
    ----------
    x : array_like or None
        The values to check.
    name : str
        Argument name used in error messages.
    ndim : int or tuple of int, optional
        Accepted numbers of dimensions.
    allow_none : bool, default False
        Return None for None instead of raising.

    Returns
    -------
    ndarray or None
        A new array: the caller's data is never aliased, so nothing the user gave is
        mutated by later in-place work.

    Raises
    ------
    TypeError
        ``x`` is None (when not allowed), a string, a mapping, or not numeric real
        values.
    DataError
        ``x`` has another number of dimensions, or NaN or inf values.
    """
    if x is None:
        if allow_none:
            return None
        raise TypeError(f"{name} must be an array, got None")
    arr = check_real_array(x, name, copy=True)
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in allowed:
            raise DataError(
                f"{name} must have {' or '.join(map(str, allowed))} dimensions, "
                f"got shape {arr.shape}"
            )
    if arr.size and not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise DataError(f"{name} contains {bad} NaN or inf values; all values must be finite")
    return arr


def write_npz_atomic(path, arrays):
    """Write arrays to an ``.npz`` file atomically.

    The file is written under a temporary name in the target folder, synced and
    renamed, so an interrupted save never leaves a half-written file under the final
    name (and an existing file there stays intact).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write, in a folder that exists.
    arrays : dict of str -> array_like
        The arrays, by name (written with ``numpy.savez``).

    Returns
    -------
    str
        The path written.

    Raises
    ------
    FileNotFoundError
        The folder of ``path`` does not exist.
    """
    path = check_save_path(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = _create_temporary(folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _create_temporary(folder):
    """A new file beside the target, created with mode 0666 less the umask as ``open`` gives
    (``tempfile.mkstemp`` makes 0600 files, which the rename would keep)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = os.path.join(folder, f".sysid_deep-{secrets.token_hex(8)}.npz")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:  # pragma: no cover - 64 random bits
            continue


#: gray values may leave [0, 1] by this much (the over- and undershoot of resizing
#: filters) with a warning; further out the frames are on another scale and refused
FRAME_RANGE_SLACK = 0.1


def _check_frame_range(y):
    """Refuse frames far outside [0, 1], warn for slightly outside (float frames)."""
    lo, hi = float(y.min()), float(y.max())
    if lo >= 0.0 and hi <= 1.0:
        return
    found = f"found values in [{lo:.4g}, {hi:.4g}]"
    if lo < -FRAME_RANGE_SLACK or hi > 1.0 + FRAME_RANGE_SLACK:
        raise DataError(
            f"y frames must be gray values in [0, 1], {found}; scale them first (for 0..255 "
            "values y / 255), or build the data with sysid_deep.sources.from_frames(frames, u, Ts, "
            "value_range=(lo, hi)); frames off [0, 1] on purpose (noise added to them, say) go in "
            "with unit_range=False; signals that are not gray values go in as (N, ny)"
        )
    warn_external(
        f"y frames should be gray values in [0, 1], {found} (resizing filters overshoot "
        "slightly); they are used as given: clip them with np.clip(y, 0, 1) to silence this",
        DataWarning,
    )


def transposed_hint(name, shape, rows=None, cols=None):
    """The hint for a 2-D array given the other way round: it fits transposed.

    Parameters
    ----------
    name : str
        The argument, as the user wrote it (``"u"``).
    shape : tuple of int
        Its shape as given.
    rows, cols : int, optional
        The rows (samples) and columns (channels) it should have; None for any.

    Returns
    -------
    str
        ``"; ... pass u.T ..."`` when ``shape`` is 2-D, its transpose has ``rows`` rows
        and ``cols`` columns, and (where ``cols`` is not known) it has fewer rows than
        columns, as signals given channels first do; else ``""``.
    """
    if len(shape) != 2 or shape[0] == shape[1]:
        return ""
    if cols is None and shape[0] > shape[1]:
        return ""  # (5, 3) for N=3 is as likely three inputs with too many rows
    if (rows is None or shape[1] == rows) and (cols is None or shape[0] == cols):
        return f"; {name} looks transposed: pass {name}.T, of shape {(shape[1], shape[0])} (arrays are time first)"
    return ""


def _check_no_channels(y):
    """Refuse frames with a channel axis, ``(N, H, W, C)``, saying how to make them gray."""
    if isinstance(y, (list, tuple)) and len(y):
        # a list of frames as imageio reads them: its first frame's shape, without copying them all
        shape = (len(y),) + np.shape(y[0])
    else:
        shape = np.shape(y) if isinstance(y, np.ndarray) else ()
    if len(shape) != 4 or shape[-1] not in (1, 2, 3, 4):
        return  # as_float_array names the shape
    if shape[-1] == 1:
        hint = "one channel: pass y[..., 0], the (N, H, W) gray frames"
    else:
        kind = {2: "gray and alpha", 3: "RGB", 4: "RGBA"}[shape[-1]]
        hint = (f"frames with channels ({kind}) go in through "
                "sysid_deep.sources.from_frames(y, u, Ts), which makes them gray (luma weights, as "
                "MATLAB's rgb2gray), scales them to [0, 1] and returns the IdData (crop= and size= too)")
    raise DataError(f"y must be gray frames (N, H, W) or signals (N, ny), got shape {shape}: {hint}")


def _check_layout(y, u):
    """Catch frames given as (H, W, N) where the inputs or the shape make it plain."""
    if y.ndim != 3:
        return
    hint = (f"if y holds {y.shape[2]} frames of {y.shape[0]} x {y.shape[1]} pixels stored as (H, W, N), "
            "pass np.moveaxis(y, -1, 0): arrays are time first, (N, H, W)")
    if u is not None and u.shape[0] != y.shape[0] and u.shape[0] == y.shape[2]:
        raise DataError(
            f"u has {u.shape[0]} samples and y has shape {y.shape}, read as N={y.shape[0]} frames; {hint}"
        )
    # square frames as many as their side and wider than that: (51, 51, 400) is 400 frames
    # far more often than 51 frames of 51 x 400 (tiny arrays are left alone)
    if u is None and 8 <= y.shape[0] == y.shape[1] < y.shape[2]:
        warn_external(
            f"y of shape {y.shape} is read as {y.shape[0]} frames of {y.shape[1]} x {y.shape[2]} pixels; "
            f"{hint}", DataWarning,
        )


def npz_kind(names):
    """What a ``.npz`` archive of the package holds, from its array names.

    Parameters
    ----------
    names : iterable of str
        The archive's array names (``np.load(path).files``).

    Returns
    -------
    {"model", "data"} or None
        ``"model"`` for what a model's ``save`` writes (its ``__meta__`` array),
        ``"data"`` for what :meth:`IdData.save` writes (an array ``y``), None for
        anything else.

    Examples
    --------
    >>> npz_kind(["y", "u", "meta"]), npz_kind(["__meta__", "a:W"]), npz_kind(["x"])
    ('data', 'model', None)
    """
    names = set(names)
    return "model" if "__meta__" in names else "data" if "y" in names else None


def read_npz(path, what="data", error=DataError, not_npz=None):
    """Read every array of a ``.npz`` file of the package at once, and close it.

    The one reader of the package's files: :meth:`IdData.load`,
    :func:`sysid_deep.load` and :func:`sysid_deep.io.read` build from what it
    returns, and :func:`npz_kind` says which of them it is.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    what : str, default "data"
        The kind of file expected, named in the errors ("data", "model", ...).
    error : type, default DataError
        The exception raised for a file that is not a readable archive.
    not_npz : str, optional
        The message for an existing file that is not a zip archive, ``{path}`` in it
        replaced by the path (default: says so, naming ``what``).

    Returns
    -------
    dict of str -> ndarray
        Every array, read with ``allow_pickle=False``.

    Raises
    ------
    TypeError
        ``path`` is not a path.
    FileNotFoundError
        No such file.
    OSError
        The file exists but cannot be opened (``PermissionError``, for one), with
        the operating system's message.
    error
        ``path`` is a folder, not a zip archive, or unreadable (truncated,
        corrupt, pickled arrays).
    """
    path = check_path(path)
    if os.path.isdir(path):
        raise error(f"{path} is a folder, not a sysid_deep {what} file")
    try:
        # opened here, not by is_zipfile, which answers False for a file it cannot open
        # (a permission-denied file was "not an .npz archive"): the OS error keeps its message
        file = open(path, "rb")
    except FileNotFoundError:
        raise FileNotFoundError(f"no {what} file at {path!r}") from None
    with file:
        if not zipfile.is_zipfile(file):
            # np.load would try it as a pickle and suggest allow_pickle=True: never the fix
            raise error(not_npz.format(path=path) if not_npz
                        else f"{path} is not a sysid_deep {what} file (not an .npz archive, or truncated)")
        file.seek(0)
        out, pickled = {}, None
        try:
            with np.load(file, allow_pickle=False) as f:
                for k in f.files:
                    try:
                        out[k] = f[k]
                    except ValueError as exc:
                        if "allow_pickle" not in str(exc):
                            raise
                        pickled = k
                        break
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise error(f"{path} is not a readable sysid_deep {what} file: {exc}") from None
        if pickled is not None:
            # np.savez(path, Ts=None) stores an object array, which only a pickle reads
            raise error(f"{path} holds an array {pickled!r} of Python objects (np.savez of None, or of a "
                        "ragged list), which is not read without pickle: save numbers")
        return out


def integer_scale(dtype, lo=0, hi=0):
    """The values of integer frames mapped to 0 and 1: the one rule for integer frames.

    Shared by :class:`IdData` and :mod:`sysid_deep.sources`: unsigned integers are
    scaled from their dtype's full scale (``uint8`` / 255, ``uint16`` / 65535, as
    MATLAB's ``im2double``); signed integers within [0, 255] are taken as 8-bit values.
    Signed values off [0, 255] have no scale: their dtype's range would put the frames
    near 0.5 at a contrast that float64 cannot hold (int64 0..255 became constant), so
    the caller refuses them or scales by the values found.

    Parameters
    ----------
    dtype : numpy.dtype
        The frames' integer dtype.
    lo, hi : int, default 0
        The smallest and largest value of the frames (not used for unsigned dtypes).

    Returns
    -------
    (int, int) or None
        ``(0, full scale)``, or None for signed frames off [0, 255] (and non-integer dtypes).

    Examples
    --------
    >>> import numpy as np
    >>> integer_scale(np.dtype(np.uint16)), integer_scale(np.dtype(np.int64), 0, 200)
    ((0, 65535), (0, 255))
    """
    if dtype.kind == "u":
        return 0, int(np.iinfo(dtype).max)
    if dtype.kind == "i" and lo >= 0 and hi <= 255:
        return 0, 255
    return None


def _integer_frames(y):
    """``(copy, (low, high))`` for integer frames (3-D), else ``(y, None)``.

    Integer frames are kept in their dtype (a uint8 video stays one byte per pixel)
    and scaled to [0, 1] when read, by :func:`integer_scale`; signed frames off
    [0, 255] are refused.
    """
    if not isinstance(y, np.ndarray) or y.dtype.kind not in "ui" or y.ndim != 3:
        return y, None
    lo, hi = (int(y.min()), int(y.max())) if y.dtype.kind == "i" and y.size else (0, 0)
    scale = integer_scale(y.dtype, lo, hi)
    if scale is None:
        raise DataError(
            f"y frames of dtype {y.dtype.name} must be 8-bit gray values in [0, 255], found values in "
            f"[{lo}, {hi}]; cast them to an unsigned dtype (uint8, uint16: scaled from its full range), "
            "scale them to floats in [0, 1], or build the data with sysid_deep.sources.from_frames(frames, "
            "u, Ts, value_range=(lo, hi))"
        )
    return np.array(y, copy=True), scale


def _check_names(names, n, default_prefix, argname):
    if names is None:
        return tuple(f"{default_prefix}{i + 1}" for i in range(n))
    if isinstance(names, str):
        names = (names,)
    names = tuple(str(s) for s in names)
    if len(names) != n:
        raise DataError(f"{argname} must name {n} signals, got {len(names)} names")
    return names


class IdData:
    """Sampled input-output data of a dynamical system.

    Parameters
    ----------
    y : array_like, shape (N, ny) or (N, H, W) or (N,)
        Outputs, time first. A 3-D array is a stack of ``N`` gray frames of ``H x W``
        pixels with values in [0, 1] (integer frames, e.g. uint8, are scaled to it,
        see Notes); the frame shape is kept so predictions can be
        shown as images. A 1-D array is one output channel.
    u : array_like, shape (N, nu) or (N,), optional
        Inputs applied at the same sampling instants; None for a system without
        inputs (a time series).
    Ts : float, optional
        Sample time in seconds (MATLAB's ``Ts``, python-control's ``dt``). Required
        for frames (a camera's frame interval cannot be guessed, and it becomes the
        ``dt`` of every identified model); for signals it defaults to 1.0, as in
        MATLAB's ``iddata``.
    y_names, u_names : sequence of str, optional
        Signal names (default ``y1, y2, ...`` and ``u1, ...``). For frames, ``y_names``
        is not used for individual pixels.
    name : str, optional
        A label for the data set.
    unit_range : bool, default True
        Check that float frames are gray values in [0, 1] (see Raises). Pass False
        for frames off that range on purpose, such as frames with additive noise
        in a noise study; the models work on any scale.

    Attributes
    ----------
    y : ndarray
        Outputs in the shape given (read-only copy).
    u : ndarray or None
        Inputs of shape ``(N, nu)`` (read-only copy).
    frame_shape : tuple of int or None
        ``(H, W)`` for image data.

    Raises
    ------
    DataError
        Shapes that do not fit together, non-finite values, frames far outside [0, 1]
        (the range found is named), signed integer frames outside [0, 255], inputs whose length matches the last axis of
        ``y`` (frames stored as ``(H, W, N)``), frames with a channel axis ``(N, H, W, C)``
        (colour frames go in through :func:`sysid_deep.sources.from_frames`, which makes
        them gray).
    TypeError
        Non-numeric arrays, a missing ``Ts`` for frames.

    Warns
    -----
    DataWarning
        Frames slightly outside [0, 1] (up to ``0.1`` beyond, as resizing filters
        leave them); frames whose shape ``(a, a, b)`` with ``b > a`` and no inputs
        suggests ``(H, W, N)`` (``a >= 8``).

    Notes
    -----
    The arrays are copied and made read-only, so neither the caller's arrays nor the
    data object can be changed behind the other's back.

    Integer frames (a 3-D array of an integer dtype, e.g. a uint8 video) are stored
    as given and scaled to [0, 1] when read, unsigned ones from their dtype's full
    scale (uint8: ``/ 255``, uint16: ``/ 65535``, as MATLAB's ``im2double``), signed
    ones as 8-bit values (``/ 255``; they must lie in [0, 255]); the repr says so: ``y`` and ``Y`` return scaled float64 copies, :meth:`rows`
    scaled blocks, and the models read them a block at a time, so a long video is
    never held as float64 frames.

    Examples
    --------
    >>> import numpy as np
    >>> d = IdData(np.zeros((10, 2)), np.ones((10, 1)), Ts=0.1)
    >>> d.N, d.ny, d.nu
    (10, 2, 1)
    >>> train, val = d.split(0.6)
    >>> train.N, val.N
    (6, 4)
    """

    def __init__(self, y, u=None, Ts=None, *, y_names=None, u_names=None, name=None, unit_range=True):
        self._setup(y, u, Ts, y_names, u_names, name, check_frames=True, check_range=bool(unit_range))

    @classmethod
    def _trusted(cls, y, u, Ts, *, y_names=None, u_names=None, name=None):
        """An IdData without the checks of frames: for a model's outputs (predicted frames
        may leave [0, 1]; they are not measurements) and for slices of checked data."""
        data = cls.__new__(cls)
        data._setup(y, u, Ts, y_names, u_names, name, check_frames=False, check_range=False)
        return data

    def _setup(self, y, u, Ts, y_names, u_names, name, check_frames, check_range):
        _check_no_channels(y)
        y, self._int_range = _integer_frames(y)
        if self._int_range is None:
            y = as_float_array(y, "y", ndim=(1, 2, 3))
        if y.ndim == 1:
            y = y[:, None]
        if y.shape[0] == 0:
            raise DataError("y must hold at least one sample, got 0")
        if y.ndim == 3 and min(y.shape[1:]) == 0:
            raise DataError(f"y frames must be non-empty, got frame shape {y.shape[1:]}")
        if y.ndim == 2 and y.shape[1] == 0:
            raise DataError("y must have at least one output channel, got shape (N, 0)")
        u = as_float_array(u, "u", ndim=(1, 2), allow_none=True)
        if u is not None:
            given = u.shape
            if u.ndim == 1:
                u = u[:, None]
            if u.shape[1] == 0:
                u = None
            elif u.shape[0] != y.shape[0]:
                _check_layout(y, u)
                raise DataError(
                    f"u must have shape (N, nu) with N={y.shape[0]}, one row per sample of y, got shape "
                    f"{given}{transposed_hint('u', given, rows=y.shape[0])}"
                )
        if check_frames and y.ndim == 3:
            _check_layout(y, u)
            if check_range and self._int_range is None:  # integer frames are scaled from their dtype's range
                _check_frame_range(y)
        if Ts is None:
            if y.ndim == 3:
                raise TypeError(
                    "Ts is required for frames: pass the time between frames in seconds, e.g. "
                    "IdData(frames, u, Ts=0.05) for a 20 fps camera (it becomes the dt of every model)"
                )
            Ts = 1.0
        if isinstance(Ts, bool) or not isinstance(Ts, numbers.Real):
            raise TypeError(f"Ts must be a positive real number, got {type(Ts).__name__}")
        Ts = float(Ts)
        if not np.isfinite(Ts) or Ts <= 0:
            raise DataError(f"Ts must be a positive finite sample time, got {Ts}")
        y.flags.writeable = False
        if u is not None:
            u.flags.writeable = False
        self._y = y
        self._unit_range = check_range
        self.u = u
        self.Ts = Ts
        self.frame_shape = tuple(y.shape[1:]) if y.ndim == 3 else None
        self.y_names = None if self.frame_shape else _check_names(y_names, y.shape[1], "y", "y_names")
        self.u_names = _check_names(u_names, self.nu, "u", "u_names") if u is not None else ()
        self.name = name

    # -- storage and accessors ---------------------------------------------------------
    @property
    def y(self):
        """Outputs in the shape given, float64, read-only.

        Integer frames are scaled to [0, 1] on every access (a float64 copy, eight
        times the stored size for uint8); :meth:`rows` reads blocks instead.
        """
        if self._int_range is None:
            return self._y
        out = self.rows(0, self.N).reshape(self._y.shape)
        out.flags.writeable = False
        return out

    @property
    def y_stored(self):
        """Outputs as stored: float64, or integer frames as given (unscaled, read-only)."""
        return self._y

    @property
    def scale(self):
        """``(low, high)`` of the integer dtype mapped to 0 and 1, or None for float data."""
        return self._int_range

    def rows(self, start=0, stop=None):
        """Outputs of samples ``start:stop`` as a float64 ``(k, ny)`` block.

        A view for float data; integer frames are scaled to [0, 1] (a new array), so
        long integer videos can be processed a block at a time.

        Parameters
        ----------
        start : int, default 0
            First sample.
        stop : int, optional
            One past the last sample (default: the end).

        Returns
        -------
        ndarray, shape (k, ny)
            The outputs of the samples, flattened row-major, in [0, 1] for integer frames.
        """
        block = self._y[start:stop].reshape(-1, self.ny)
        if self._int_range is None:
            return block
        low, high = self._int_range
        out = np.subtract(block, low, dtype=np.float64) if low else block.astype(np.float64)
        out /= high - low
        return out

    # -- sizes -------------------------------------------------------------------------
    @property
    def N(self):
        """Number of samples."""
        return self._y.shape[0]

    def __len__(self):
        return self.N

    @property
    def ny(self):
        """Number of output channels (pixels for frames)."""
        return int(np.prod(self._y.shape[1:]))

    @property
    def nu(self):
        """Number of inputs (0 for a time series)."""
        return 0 if self.u is None else self.u.shape[1]

    @property
    def is_image(self):
        """True when the outputs are frames."""
        return self.frame_shape is not None

    @property
    def Y(self):
        """Outputs as a 2-D ``(N, ny)`` array, frames flattened row-major.

        A view for float data, a scaled copy for integer frames.
        """
        return self.y.reshape(self.N, self.ny)

    @property
    def frames(self):
        """Outputs as ``(N, H, W)`` frames.

        Raises
        ------
        AttributeError
            The data holds signals, not frames.
        """
        if self.frame_shape is None:
            raise AttributeError("this IdData holds signals, not frames (frame_shape is None)")
        return self.y

    @property
    def time(self):
        """Sampling instants ``0, Ts, 2 Ts, ...``."""
        return np.arange(self.N) * self.Ts

    # -- construction from this one ----------------------------------------------------
    def with_outputs(self, Y, *, u="keep"):
        """Return a new IdData with other outputs and the same inputs, Ts and names.

        Parameters
        ----------
        Y : array_like, shape (N, ny) or the shape of ``y``
            The new outputs; flat rows are reshaped to the frame shape of ``self``.
        u : array_like or None, default "keep"
            The inputs of the new data; ``"keep"`` keeps these (then ``Y`` needs as many
            samples as ``self``).

        Returns
        -------
        IdData
            The new data; ``self`` is unchanged.

        Raises
        ------
        DataError
            ``Y`` does not have ``ny`` outputs per sample, or does not match ``u``.
        """
        Y = as_float_array(Y, "Y", ndim=(1, 2, 3))
        if int(np.prod(Y.shape[1:])) != self.ny:
            raise DataError(
                f"Y must have {self.ny} outputs per sample like this data, got shape {Y.shape}"
            )
        shape = (Y.shape[0],) + (self.frame_shape or (self.ny,))
        uu = self.u if isinstance(u, str) and u == "keep" else u
        return IdData(
            Y.reshape(shape), uu, self.Ts, y_names=self.y_names,
            u_names=self.u_names or None, name=self.name,
        )

    def __getitem__(self, index):
        """Time slicing: ``data[10:50]`` keeps every signal between those samples."""
        if not isinstance(index, slice):
            raise TypeError(f"IdData index must be a slice of time, got {type(index).__name__}")
        step = index.step
        if step is not None and (isinstance(step, bool) or not isinstance(step, numbers.Integral) or step < 1):
            raise DataError(f"IdData slice step must be a positive int (time runs forward), got {step!r}")
        y = self._y[index]
        if y.shape[0] == 0:
            raise DataError(f"time slice {index} of data with N={self.N} is empty")
        return IdData._trusted(
            y, None if self.u is None else self.u[index], self.Ts * (index.step or 1),
            y_names=self.y_names, u_names=self.u_names or None, name=self.name,
        )

    def split(self, fraction=0.5):
        """Split in time into training and validation parts.

        Parameters
        ----------
        fraction : float in (0, 1) or int
            Fraction of the samples (or, as an int, number of samples) for the first part.

        Returns
        -------
        train : IdData
            The first part.
        validation : IdData
            The rest.

        Raises
        ------
        DataError
            ``fraction`` is out of range or leaves one part empty.
        """
        if isinstance(fraction, numbers.Integral) and not isinstance(fraction, bool):
            n = int(fraction)
        elif isinstance(fraction, numbers.Real) and 0 < fraction < 1:
            n = int(round(fraction * self.N))
        else:
            raise DataError(f"fraction must be in (0, 1) or an int sample count, got {fraction!r}")
        if not 0 < n < self.N:
            raise DataError(f"split point must leave samples on both sides, got {n} of N={self.N}")
        return self[:n], self[n:]

    # -- I/O -------------------------------------------------------------------------
    def save(self, path):
        """Write to a ``.npz`` file (arrays plus JSON metadata, no pickle).

        Parameters
        ----------
        path : str or os.PathLike
            The file to write (atomically), in a folder that exists.

        Returns
        -------
        str
            The path written.

        Raises
        ------
        FileNotFoundError
            The folder of ``path`` does not exist.
        """
        meta = {
            "format": "sysid_deep.IdData", "version": 1, "Ts": self.Ts,
            "y_names": self.y_names, "u_names": list(self.u_names), "name": self.name,
        }
        if not self._unit_range:
            meta["unit_range"] = False
        arrays = {"y": self._y, "meta": np.array(json.dumps(meta))}
        if self.u is not None:
            arrays["u"] = self.u
        return write_npz_atomic(path, arrays)

    @classmethod
    def load(cls, path):
        """Read data written by :meth:`save`, or any ``.npz`` with arrays ``y`` (and ``u``).

        Parameters
        ----------
        path : str or os.PathLike
            The ``.npz`` file.

        Returns
        -------
        IdData
            The data, with the sample time and names stored beside the arrays.

        Raises
        ------
        FileNotFoundError
            No such file.
        DataError
            The file has no array ``y`` or cannot be read.
        """
        arrays = read_npz(path, "data", DataError, not_npz=(
            "{path} is not a .npz data file (written by IdData.save or "
            "sysid-deep simulate); read videos and images with sysid_deep.sources (from_video, "
            "from_image_folder, from_frames) and save the IdData they return"))
        return cls.from_npz(arrays, os.fsdecode(os.fspath(path)))  # checked by read_npz

    @classmethod
    def from_npz(cls, arrays, path="the arrays"):
        """Build the data from the arrays of a data file, as :meth:`load` does.

        Parameters
        ----------
        arrays : mapping of str -> ndarray
            What :func:`read_npz` returns for a file written by :meth:`save`: ``y``,
            optionally ``u`` and ``meta`` (JSON: ``Ts``, names); or of a file of
            one's own, ``np.savez(path, y=..., u=..., Ts=...)`` (``Ts`` a number).
        path : str, optional
            Names the file in error messages.

        Returns
        -------
        IdData
            The data.

        Raises
        ------
        DataError
            The arrays are a model's, have no ``y``, unreadable metadata, a ``Ts``
            that is not one number, or frames without a sample time.
        """
        kind = npz_kind(arrays)
        if kind == "model":
            raise DataError(f"{path} is a sysid_deep model file, not data: read it with sysid_deep.load")
        if kind is None:
            raise DataError(f"{path} holds no array 'y' (found {sorted(arrays)})")
        try:
            meta = json.loads(str(arrays["meta"])) if "meta" in arrays else {}
        except ValueError as exc:
            raise DataError(f"cannot read data file {path}: {exc}") from None
        y, u, Ts = arrays["y"], arrays.get("u"), meta.get("Ts")
        if Ts is None and "Ts" in arrays:  # np.savez(path, y=..., u=..., Ts=0.1): it was ignored
            # MATLAB's and scipy.io's scalars arrive as (1, 1) arrays: one number all the same
            kind = np.asarray(arrays["Ts"]).dtype
            if np.size(arrays["Ts"]) != 1 or not (np.issubdtype(kind, np.integer) or np.issubdtype(kind, np.floating)):
                raise DataError(f"{path} holds an array 'Ts' of shape {np.shape(arrays['Ts'])} and dtype "
                                f"{np.asarray(arrays['Ts']).dtype}: the sample time is one real number")
            Ts = np.asarray(arrays["Ts"]).item()
        if Ts is None and np.ndim(y) == 3:
            raise DataError(
                f"{path} holds frames but no sample time (no sysid_deep metadata and no array 'Ts'): "
                "build the data yourself, IdData(np.load(path)['y'], u, Ts=...), or save it with "
                "np.savez(path, y=..., u=..., Ts=...)"
            )
        return cls(
            y, u, Ts, y_names=meta.get("y_names"),
            u_names=meta.get("u_names") or None, name=meta.get("name"),
            unit_range=meta.get("unit_range", True),
        )

    def __repr__(self):
        out = f"frames {self.frame_shape}" if self.frame_shape else f"ny={self.ny}"
        if self._int_range is not None:
            low, high = self._int_range
            out += f" {self._y.dtype} scaled {low}..{high} -> 0..1"
        return f"IdData(N={self.N}, {out}, nu={self.nu}, Ts={self.Ts:g})"


class MultiExperiment:
    """Several records (experiments) of one system: MATLAB's multi-experiment ``iddata``.

    Built by :func:`merge`; every model's ``fit`` (and :func:`~sysid_deep.identify`)
    takes it as training or validation data and learns from every record without
    joining them: no prediction window, lag or Hankel column spans two records.
    It behaves as a read-only sequence of its records (``len``, indexing, iteration).

    Parameters
    ----------
    records : sequence of IdData
        The experiments, at least one; they must agree on the output shape (frame
        shape or number of outputs), the number of inputs, the sample time and the
        signal names (see :func:`merge`).
    name : str, default "records"
        How the errors name the sequence (``records[k]``; ``fit`` says ``data[k]``).

    Attributes
    ----------
    experiments : tuple of IdData
        The records, as given (IdData objects are read-only, so they are shared, not
        copied).
    Ne : int
        Number of experiments (MATLAB's ``size(data, 4)``).
    lengths : tuple of int
        Samples of each record.
    ny, nu, Ts, frame_shape, y_names, u_names
        Those of every record.

    Raises
    ------
    TypeError
        A record is not an :class:`IdData`.
    DataError
        No records, or records that disagree (the message names the record by its
        index and what differs).

    Examples
    --------
    >>> import numpy as np
    >>> a = IdData(np.zeros((10, 2)), np.ones((10, 1)), Ts=0.1)
    >>> b = IdData(np.ones((6, 2)), np.zeros((6, 1)), Ts=0.1)
    >>> data = merge(a, b)
    >>> data.Ne, data.lengths, data.n_samples
    (2, (10, 6), 16)
    >>> data.getexp(1).N
    6
    """

    def __init__(self, records, name="records"):
        if isinstance(records, (IdData, MultiExperiment)):
            records = [records]
        elif isinstance(records, (str, bytes)) or not hasattr(records, "__iter__"):
            raise TypeError(f"{name} must be a sequence of sysid_deep.IdData, got {type(records).__name__}")
        flat = []
        for k, rec in enumerate(records):
            if isinstance(rec, MultiExperiment):
                flat.extend(rec.experiments)
            elif isinstance(rec, IdData):
                flat.append(rec)
            else:
                raise TypeError(
                    f"{name}[{k}] must be a sysid_deep.IdData, got {type(rec).__name__}; "
                    "wrap arrays with IdData(y, u, Ts)"
                )
        if not flat:
            raise DataError(f"{name} must hold at least one record, got none")
        first = flat[0]
        for k, rec in enumerate(flat[1:], start=1):
            _check_same_system(rec, first, f"{name}[{k}]", f"{name}[0]")
        self.experiments = tuple(flat)

    # -- what every record shares -------------------------------------------------------
    @property
    def Ne(self):
        """Number of experiments."""
        return len(self.experiments)

    @property
    def lengths(self):
        """Samples of each record."""
        return tuple(rec.N for rec in self.experiments)

    @property
    def n_samples(self):
        """Samples of all records together."""
        return sum(self.lengths)

    @property
    def ny(self):
        """Number of output channels (pixels for frames)."""
        return self.experiments[0].ny

    @property
    def nu(self):
        """Number of inputs (0 for a time series)."""
        return self.experiments[0].nu

    @property
    def Ts(self):
        """Sample time in seconds."""
        return self.experiments[0].Ts

    @property
    def frame_shape(self):
        """``(H, W)`` for image data, else None."""
        return self.experiments[0].frame_shape

    @property
    def is_image(self):
        """True when the outputs are frames."""
        return self.experiments[0].is_image

    @property
    def y_names(self):
        """Output names (None for frames)."""
        return self.experiments[0].y_names

    @property
    def u_names(self):
        """Input names."""
        return self.experiments[0].u_names

    # -- a read-only sequence of records -----------------------------------------------
    def __len__(self):
        return self.Ne

    def __iter__(self):
        return iter(self.experiments)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return MultiExperiment(self.experiments[k])
        return self.getexp(k)

    def getexp(self, k):
        """One experiment, or several as a new MultiExperiment (MATLAB's ``getexp``).

        Parameters
        ----------
        k : int or sequence of int
            Index (from 0) of the experiment, or indices of several.

        Returns
        -------
        IdData or MultiExperiment
            The record ``k``, or the records ``k`` in that order.

        Raises
        ------
        TypeError
            ``k`` is not an int or a sequence of ints.
        IndexError
            An index is out of range.
        """
        if isinstance(k, numbers.Integral) and not isinstance(k, bool):
            if not -self.Ne <= k < self.Ne:
                raise IndexError(f"experiment index {k} is out of range for Ne={self.Ne} experiments")
            return self.experiments[int(k)]
        if isinstance(k, (str, bytes, bool)) or not hasattr(k, "__iter__"):
            raise TypeError(f"k must be an int or a sequence of ints, got {type(k).__name__}")
        return MultiExperiment([self.getexp(i) for i in k])

    def joined(self):
        """Every sample of every record, end to end, as one :class:`IdData`.

        For what does not depend on the order of the samples (the PCA of the frames,
        the inputs' scale); a model trained on this would see false windows across
        the joins, which is what passing the MultiExperiment itself avoids.

        Returns
        -------
        IdData
            ``n_samples`` samples (integer frames stay in their dtype when every
            record stores the same one).
        """
        recs = self.experiments
        if len(recs) == 1:
            return recs[0]
        stored = {(rec.y_stored.dtype, rec.scale) for rec in recs}
        y = np.concatenate([rec.y_stored if len(stored) == 1 else rec.y for rec in recs])
        u = None if recs[0].u is None else np.concatenate([rec.u for rec in recs])
        first = recs[0]
        return IdData._trusted(y, u, first.Ts, y_names=first.y_names, u_names=first.u_names or None,
                               name=first.name)

    def __repr__(self):
        first = self.experiments[0]
        out = f"frames {first.frame_shape}" if first.frame_shape else f"ny={first.ny}"
        return f"MultiExperiment(Ne={self.Ne}, N={list(self.lengths)}, {out}, nu={first.nu}, Ts={first.Ts:g})"


def check_same_system(data, name, ref_name, ny, frame_shape, nu, Ts):
    """Refuse data of another system than a reference: output shape, inputs, sample time.

    The one check of both places that need it: :class:`MultiExperiment` (every record
    against the first) and a model given data (against its training data); the
    message names both and what each has.

    Parameters
    ----------
    data : IdData
        The data checked.
    name : str
        Its name in the message (``"validation_data"``, ``"records[1]"``).
    ref_name : str
        The reference's name in the message (``"records[0]"``, ``"the model's training data"``).
    ny : int
        The reference's number of outputs (pixels for frames).
    frame_shape : tuple of int or None
        Its frame shape, None for signals.
    nu : int
        Its number of inputs.
    Ts : float
        Its sample time.

    Raises
    ------
    DataError
        ``data`` differs from the reference in one of them.
    """
    if data.ny != ny or data.frame_shape != frame_shape:
        outputs = lambda n, shape: f"frames {shape}" if shape else f"{n} output{'s' if n != 1 else ''}"  # noqa: E731
        raise DataError(f"{name} has {outputs(data.ny, data.frame_shape)}, {ref_name} has "
                        f"{outputs(ny, frame_shape)}: data of one system have the same outputs")
    if data.nu != nu:
        inputs = lambda n: f"nu={n} inputs" if n else "no inputs"  # noqa: E731
        raise DataError(f"{name} has {inputs(data.nu)}, {ref_name} has {inputs(nu)}: data of one system "
                        "have the same inputs")
    if not np.isclose(data.Ts, Ts, rtol=1e-9, atol=0.0):
        k = round(Ts / data.Ts)
        # faster by a whole factor: every k-th sample is the record a slower camera takes
        every = (f" ({name}[::{k}] keeps every {k}{_ordinal(k)} sample, at Ts={Ts:g} s)"
                 if k > 1 and np.isclose(k * data.Ts, Ts, rtol=1e-9, atol=0.0) else "")
        raise DataError(f"{name} has sample time Ts={data.Ts:g} s, {ref_name} has Ts={Ts:g} s: "
                        f"data of one system share one sample time; resample {name} to Ts={Ts:g} s{every}")


def _ordinal(k):
    """The English suffix of the ordinal of ``k``: ``"nd"`` for 2 (2nd), ``"th"`` for 11."""
    return "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")


def _check_same_system(rec, first, name, first_name):
    """Refuse a record that is not of the same system as the first (:func:`check_same_system`, and names)."""
    check_same_system(rec, name, first_name, first.ny, first.frame_shape, first.nu, first.Ts)
    if rec.y_names != first.y_names or tuple(rec.u_names) != tuple(first.u_names):
        # a record built without names has the defaults (y1.., u1..): say how to give it the others'
        unnamed = [(r, n, other) for r, n, other in ((rec, name, first), (first, first_name, rec))
                   if _default_names(r) and not _default_names(other)]
        fix = ""
        if unnamed:
            r, n, other = unnamed[0]
            given = ", ".join(f"{k}={v!r}" for k, v in (("y_names", other.y_names), ("u_names", tuple(other.u_names)))
                              if v)
            fix = f"; {n} has the default names: if its signals are the same, build it with IdData(y, u, Ts, {given})"
        raise DataError(f"{name} names its signals {rec.y_names or ()} / {tuple(rec.u_names)}, {first_name} "
                        f"{first.y_names or ()} / {tuple(first.u_names)}: every record must name its signals "
                        f"alike (signals in another order would be mixed up){fix}")


def _default_names(rec):
    """Whether a record's signal names are the defaults of IdData built without them."""
    return (rec.y_names in (None, _check_names(None, rec.ny, "y", "y_names"))
            and tuple(rec.u_names) == _check_names(None, rec.nu, "u", "u_names"))


def merge(*records):
    """Several records of one system as one multi-experiment data set (MATLAB's ``merge``).

    Parameters
    ----------
    *records : IdData or MultiExperiment
        The experiments (a MultiExperiment contributes its records); a single list of
        records is taken as the records.

    Returns
    -------
    MultiExperiment
        The records in the order given; nothing is copied or changed.

    Raises
    ------
    TypeError
        A record is not an :class:`IdData`.
    DataError
        No records, or records that disagree on the output shape, the number of
        inputs, the sample time or the signal names (the message names
        ``records[k]``).

    See Also
    --------
    MultiExperiment.getexp : One experiment back.

    Examples
    --------
    >>> import numpy as np
    >>> import sysid_deep as sd
    >>> a = sd.IdData(np.random.default_rng(0).random((20, 1)), np.arange(20.0), Ts=1.0)
    >>> b = sd.IdData(np.random.default_rng(1).random((30, 1)), np.arange(30.0), Ts=1.0)
    >>> sd.merge(a, b)
    MultiExperiment(Ne=2, N=[20, 30], ny=1, nu=1, Ts=1)
    """
    if len(records) == 1 and isinstance(records[0], (list, tuple)):
        records = records[0]
    return MultiExperiment(records)


def as_record(data, name="data"):
    """The one record a prediction or a score takes, checked.

    Parameters
    ----------
    data : IdData
        The record.
    name : str, default "data"
        The argument's name in error messages.

    Returns
    -------
    IdData
        ``data`` itself.

    Raises
    ------
    TypeError
        ``data`` is not an :class:`IdData`; several records are told to pass one of them.
    """
    if not isinstance(data, IdData):
        several = isinstance(data, (MultiExperiment, list, tuple))
        hint = (f"pass one record ({name}.getexp(k) of a MultiExperiment)" if several
                else "wrap arrays with IdData(y, u, Ts)")
        raise TypeError(f"{name} must be a sysid_deep.IdData (one record), got {type(data).__name__}; {hint}")
    return data


def record_list(data):
    """The records of ``data`` as a list, for loops over records.

    Parameters
    ----------
    data : IdData or MultiExperiment
        One record, or several.

    Returns
    -------
    list of IdData
        A MultiExperiment's records, or ``[data]``.
    """
    return list(data.experiments) if isinstance(data, MultiExperiment) else [data]


def as_records(data, name="data"):
    """The data a model trains on: one :class:`IdData`, or a :class:`MultiExperiment` of several.

    Parameters
    ----------
    data : IdData, MultiExperiment or sequence of IdData
        One record, or several (a list or tuple is merged as by :func:`merge`).
    name : str, default "data"
        The argument's name in error messages (``data[k]`` names a record).

    Returns
    -------
    IdData or MultiExperiment
        The record itself when there is one (a MultiExperiment of one record gives
        that record), else a MultiExperiment of two or more.

    Raises
    ------
    TypeError
        ``data`` is neither, or holds something that is not an IdData.
    DataError
        Records that disagree (see :func:`merge`).
    """
    if isinstance(data, IdData):
        return data
    if isinstance(data, MultiExperiment) or (isinstance(data, (list, tuple))):
        multi = data if isinstance(data, MultiExperiment) else MultiExperiment(data, name)
        return multi.experiments[0] if multi.Ne == 1 else multi
    raise TypeError(
        f"{name} must be a sysid_deep.IdData (or several, merged with sysid_deep.merge or given as "
        f"a list), got {type(data).__name__}; wrap arrays with IdData(y, u, Ts)"
    )
