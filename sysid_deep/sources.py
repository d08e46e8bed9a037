"""Your own data in: frames from arrays, image folders, video files and Gymnasium.

Every function returns an :class:`~sysid_deep.data.IdData` of gray frames in [0, 1],
``(N, H, W)``, with the inputs ``u`` ``(N, nu)`` and the sample time ``Ts``, ready for
:func:`sysid_deep.identify`. The steps, in order, are the same everywhere:

1. **gray**: colour frames are converted with the ITU-R BT.601 luma weights
   ``0.299 R + 0.587 G + 0.114 B`` (MATLAB's ``rgb2gray``, Pillow's ``"L"`` mode); an
   alpha channel is dropped;
2. **crop** (optional): ``crop=(top, left, height, width)`` in pixels of the frame as
   given, so a student can keep just the region where the system moves;
3. **resize** (optional): ``size=(H, W)`` (rows, columns, as numpy shapes) by area
   averaging when shrinking (every input pixel counts, no aliasing) and bilinear
   interpolation when enlarging; both are convex combinations of pixels, so the
   range is kept;
4. **scale to [0, 1]**: unsigned integers by their full scale (``uint8`` / 255,
   ``uint16`` / 65535, as MATLAB's ``im2double``); booleans as 0 / 1; floats
   already in [0, 1] as they are; anything else (floats outside [0, 1], signed
   integers) by the record's minimum and maximum (one affine map for the whole
   record, so brightness changes between frames are kept), except signed integers
   within [0, 255], which are taken as 8-bit values. ``value_range=(lo, hi)``
   overrides the rule: ``(y - lo) / (hi - lo)``, clipped to [0, 1].

The sample convention is the package's: frame ``y[t]`` is
taken at ``t Ts`` and ``u[t]`` is the input held over ``[t Ts, (t + 1) Ts)``, so
``u[t]`` first shows in ``y[t + 1]``.

Bad arguments raise ``TypeError`` or :class:`~sysid_deep.DataError` (a ``ValueError``)
naming the argument. Reading image files needs the ``video`` extra (``pip install sysid_deep[video]``:
imageio with its FFMPEG plugin, and Pillow); GIF, animated PNG/WebP and multi-page TIFF
are read by Pillow, other video containers (MP4, AVI, MOV, ...) by the FFMPEG plugin
(``pip install imageio[ffmpeg]`` adds it to an existing imageio).
:func:`from_gymnasium` needs the ``gym`` extra.
"""

import glob
import numbers
import os
import re
import warnings

import numpy as np

from .data import IdData, integer_scale, transposed_hint
from .exceptions import DataError, DataWarning, warn_external

__all__ = ["from_frames", "from_image_folder", "from_video", "from_gymnasium", "to_gray", "resize_frames",
           "prepare_frames", "check_frame_settings", "LUMA_WEIGHTS"]

#: ITU-R BT.601 weights of R, G, B in the gray value (MATLAB ``rgb2gray``, Pillow ``"L"``).
LUMA_WEIGHTS = (0.299, 0.587, 0.114)

#: file endings imageio reads only through its FFMPEG (or pyav) plugin
_VIDEO_CONTAINERS = (".mp4", ".m4v", ".avi", ".mov", ".mkv", ".webm", ".wmv", ".mpg", ".mpeg", ".flv",
                     ".ogv", ".3gp", ".mts", ".ts")
#: animated or multi-page formats imageio reads without FFMPEG (named in its install hint)
_WITHOUT_FFMPEG = (".gif", ".png", ".apng", ".webp", ".tif", ".tiff")


# -- argument checks -------------------------------------------------------------------
def _check_size(size, name="size"):
    """``None``, an int ``s`` (``(s, s)``) or ``(H, W)`` of positive ints."""
    if size is None:
        return None
    if isinstance(size, numbers.Integral) and not isinstance(size, bool):
        size = (size, size)
    try:
        h, w = size
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be None, an int or a pair (H, W) of ints, got {size!r}") from None
    for v in (h, w):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            raise TypeError(f"{name} must be None, an int or a pair (H, W) of ints, got {size!r}")
        if v < 1:
            raise DataError(f"{name} must be positive, got {size!r}")
    return int(h), int(w)


def _check_crop(crop):
    """``None`` or ``(top, left, height, width)`` of ints (top, left >= 0; height, width >= 1)."""
    if crop is None:
        return None
    try:
        vals = tuple(crop)
    except TypeError:
        raise TypeError(f"crop must be None or (top, left, height, width), got {crop!r}") from None
    if len(vals) != 4 or any(isinstance(v, bool) or not isinstance(v, numbers.Integral) for v in vals):
        raise TypeError(f"crop must be None or four ints (top, left, height, width), got {crop!r}")
    top, left, h, w = (int(v) for v in vals)
    if top < 0 or left < 0 or h < 1 or w < 1:
        raise DataError(f"crop must have top, left >= 0 and height, width >= 1, got {crop!r}")
    return top, left, h, w


def _check_value_range(value_range):
    if value_range is None:
        return None
    try:
        lo, hi = (float(v) for v in value_range)
    except (TypeError, ValueError):
        raise TypeError(f"value_range must be None or a pair (lo, hi) of numbers, got {value_range!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise DataError(f"value_range must be finite with hi > lo, got {value_range!r}")
    return lo, hi


def check_frame_settings(*, crop=None, size=None, value_range=None):
    """Check the frame pipeline's settings, as every data source does before reading a frame.

    For code that keeps settings to apply to frames later (a plant that renders, a
    camera in a control loop), so bad settings are refused when they are given, not at
    the first frame.

    Parameters
    ----------
    crop : (int, int, int, int), optional
        ``(top, left, height, width)`` in pixels: ``top, left >= 0``, ``height, width >= 1``.
    size : int or (int, int), optional
        The frame size ``(H, W)`` after resizing (an int is a square), positive.
    value_range : (float, float), optional
        Pixel values mapped to 0 and 1: finite, ``hi > lo``.

    Returns
    -------
    crop : tuple of 4 int or None
        ``(top, left, height, width)`` as Python ints.
    size : tuple of 2 int or None
        ``(H, W)`` as Python ints (an int given is a square).
    value_range : tuple of 2 float or None
        ``(lo, hi)`` as Python floats.

    Raises
    ------
    TypeError
        A setting of the wrong type (named in the message).
    DataError
        A setting out of its range (named in the message).

    Examples
    --------
    >>> check_frame_settings(crop=(10, 20, 400, 400), size=51)
    ((10, 20, 400, 400), (51, 51), None)
    """
    return _check_crop(crop), _check_size(size), _check_value_range(value_range)


def _check_Ts(Ts, where):
    if Ts is None:
        raise TypeError(f"Ts is required: {where}; pass the sample time in seconds, e.g. Ts=0.05")
    if isinstance(Ts, bool) or not isinstance(Ts, numbers.Real):
        raise TypeError(f"Ts must be a positive number of seconds, got {type(Ts).__name__}")
    Ts = float(Ts)
    if not np.isfinite(Ts) or Ts <= 0:
        raise DataError(f"Ts must be a positive finite sample time in seconds, got {Ts}")
    return Ts


def _check_u(u, N, name="u", cut=False):
    """``u`` as ``(N, nu)`` float, or None. ``cut`` allows a longer ``u`` (it is cut to N)."""
    if u is None:
        return None
    if isinstance(u, (str, bytes, os.PathLike)):
        raise TypeError(
            f"{name} must be an array of inputs, got a path {u!r}; read the file first, "
            "e.g. u = numpy.loadtxt('inputs.csv', delimiter=',')"
        )
    try:
        U = np.array(u, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array of shape (N,) or (N, nu): {exc}") from None
    if U.ndim == 1:
        U = U[:, None]
    if U.ndim != 2:
        raise DataError(f"{name} must have shape (N,) or (N, nu), got shape {U.shape}")
    if U.shape[0] != N and not (cut and U.shape[0] > N):
        # with cut, any u of at least N rows is taken (its first N), so a transposed u has >= N columns
        fits_transposed = U.shape[1] >= N if cut else True
        raise DataError(
            f"{name} must have shape (N, nu) with {'at least ' if cut else ''}N={N}, one row per frame, "
            f"got shape {np.shape(u)}"
            f"{transposed_hint(name, np.shape(u), rows=None if cut else N) if fits_transposed else ''}"
        )
    return U[:N]


# -- pixel operations --------------------------------------------------------------------
def _to_gray_native(a, has_channels, name):
    if not has_channels:
        return a.astype(np.float64, copy=False) if a.dtype != bool else a.astype(np.float64)
    c = a.shape[-1]
    if c in (1, 2):  # gray, gray + alpha
        return a[..., 0].astype(np.float64)
    if c in (3, 4):  # RGB, RGBA
        r, g, b = LUMA_WEIGHTS
        a = a.astype(np.float64, copy=False)
        return r * a[..., 0] + g * a[..., 1] + b * a[..., 2]
    raise DataError(f"{name} must have 1, 2 (gray + alpha), 3 (RGB) or 4 (RGBA) channels, got {c}")


def to_gray(frames):
    """Gray values of frames in their own units (no scaling): ``(N, H, W[, C]) -> (N, H, W)``.

    Colour frames ``(N, H, W, 3)`` (or ``4``, the alpha dropped) are weighted by
    :data:`LUMA_WEIGHTS`; ``(N, H, W, 1)`` and gray + alpha ``(N, H, W, 2)`` keep their
    first channel; ``(N, H, W)`` is returned as float.

    Parameters
    ----------
    frames : array_like, shape (N, H, W) or (N, H, W, C)
        Gray or colour frames of any real numeric type.

    Returns
    -------
    ndarray, shape (N, H, W)
        The gray values, float, in the units of ``frames``.

    Raises
    ------
    TypeError
        ``frames`` is not a real numeric array.
    DataError
        ``frames`` is not 3-D or 4-D, or has an unsupported number of channels.

    Examples
    --------
    >>> import numpy as np
    >>> to_gray(np.array([[[[255, 0, 0]]]], dtype=np.uint8))
    array([[[76.245]]])
    """
    a = _numeric(frames, "frames")
    if a.ndim not in (3, 4):
        raise DataError(f"frames must have shape (N, H, W) or (N, H, W, C), got shape {a.shape}")
    return _to_gray_native(a, a.ndim == 4, "frames")


def _resize_matrix(n_in, n_out):
    """``(n_out, n_in)`` row-stochastic weights: area averaging down, bilinear up."""
    if n_out == n_in:
        return np.eye(n_in)
    M = np.zeros((n_out, n_in))
    if n_out < n_in:
        # output pixel i covers [i, i + 1) * n_in / n_out of the input axis
        edges = np.arange(n_out + 1) * (n_in / n_out)
        lo, hi = edges[:-1], edges[1:]
        j = np.arange(n_in)
        overlap = np.clip(np.minimum(hi[:, None], j[None, :] + 1) - np.maximum(lo[:, None], j[None, :]), 0, None)
        M = overlap / overlap.sum(axis=1, keepdims=True)
    else:
        # pixel centres: output i sits at (i + 0.5) n_in / n_out - 0.5 on the input axis
        x = np.clip((np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5, 0, n_in - 1)
        j0 = np.minimum(np.floor(x).astype(int), n_in - 1)
        j1 = np.minimum(j0 + 1, n_in - 1)
        f = x - j0
        rows = np.arange(n_out)
        np.add.at(M, (rows, j0), 1 - f)
        np.add.at(M, (rows, j1), f)
    return M


def resize_frames(frames, size):
    """Resize gray frames ``(N, H, W)`` to ``size = (H', W')``.

    Shrinking averages over the area each output pixel covers (as OpenCV's
    ``INTER_AREA``); enlarging interpolates bilinearly. Every output pixel is a convex
    combination of input pixels, so constant frames stay constant and values stay in
    their range.

    Parameters
    ----------
    frames : array_like, shape (N, H, W)
        Gray frames.
    size : int or (int, int) or None
        The new frame size ``(H', W')`` (an int is a square); None keeps the size.

    Returns
    -------
    ndarray, shape (N, H', W')
        The resized frames (a new array).

    Raises
    ------
    TypeError
        ``size`` is not None, an int or a pair of ints.
    DataError
        ``frames`` is not 3-D, or ``size`` is not positive.

    Examples
    --------
    >>> import numpy as np
    >>> resize_frames(np.arange(16.0).reshape(1, 4, 4), (2, 2))
    array([[[ 2.5,  4.5],
            [10.5, 12.5]]])
    """
    size = _check_size(size)
    a = np.asarray(frames, dtype=np.float64)
    if a.ndim != 3:
        raise DataError(f"frames must have shape (N, H, W), got shape {a.shape}")
    if size is None or size == a.shape[1:]:
        return a.copy()
    Rh = _resize_matrix(a.shape[1], size[0])
    Rw = _resize_matrix(a.shape[2], size[1])
    return np.matmul(np.matmul(Rh, a), Rw.T)


def _numeric(x, name):
    if isinstance(x, (str, bytes, dict)) or x is None:
        raise TypeError(f"{name} must be a numeric array, got {type(x).__name__}")
    a = np.asarray(x)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise TypeError(f"{name} must be a numeric array, got dtype {a.dtype}")
    if np.issubdtype(a.dtype, np.complexfloating):
        raise TypeError(f"{name} must be real, got dtype {a.dtype}")
    return a


class _Frames:
    """Collects frames one at a time or in blocks: gray, crop, resize; scales at the end.

    Only the small (cropped, resized) frames are kept, so a long video never sits in
    memory at full resolution. Scaling is affine and the resizing weights sum to one,
    so scaling after resizing equals scaling before it.
    """

    def __init__(self, name, crop=None, size=None, value_range=None):
        self.name = name
        self.crop = crop
        self.size = size
        self.value_range = value_range
        self.blocks = []
        self.shape = None  # gray frame shape before crop
        self.kind = None
        self.lo, self.hi = np.inf, -np.inf

    def add(self, block, has_channels, where=None):
        """Add frames ``(K, H, W[, C])``."""
        what = self.name if where is None else where
        a = _numeric(block, what)
        kind = "bool" if a.dtype == bool else a.dtype.kind  # b, u, i, f
        if self.kind is None:
            self.kind, self.dtype = kind, a.dtype
        elif (kind, a.dtype) != (self.kind, self.dtype):
            raise DataError(f"{what} has dtype {a.dtype}, earlier frames have {self.dtype}: frames must share one type")
        g = _to_gray_native(a, has_channels, what)
        if g.shape[1:] != self.shape:
            if self.shape is not None:
                if self.size is None or self.crop is not None:
                    raise DataError(
                        f"{what} has frames of {g.shape[1]} x {g.shape[2]} pixels, earlier frames "
                        f"{self.shape[0]} x {self.shape[1]}: every frame must have the same size "
                        "(or pass size=(H, W) to resize each one)"
                    )
            else:
                self.shape = g.shape[1:]
        if self.crop is not None:
            top, left, h, w = self.crop
            H, W = g.shape[1:]
            if top + h > H or left + w > W:
                raise DataError(
                    f"crop={self.crop} (top, left, height, width) does not fit in frames of "
                    f"{H} x {W} pixels (H x W)"
                )
            g = g[:, top:top + h, left:left + w]
        if g.size and not np.all(np.isfinite(g)):
            raise DataError(f"{what} contains NaN or inf values; all pixel values must be finite")
        if g.size:
            self.lo, self.hi = min(self.lo, float(g.min())), max(self.hi, float(g.max()))
        self.blocks.append(resize_frames(g, self.size) if self.size is not None else g)

    def result(self):
        if not self.blocks or sum(b.shape[0] for b in self.blocks) == 0:
            raise DataError(f"{self.name} holds no frames")
        Y = np.concatenate(self.blocks) if len(self.blocks) > 1 else self.blocks[0]
        lo, hi = self._range()
        scaled = (lo, hi) != (0.0, 1.0)
        if scaled:
            Y = (Y - lo) / (hi - lo) if hi > lo else np.zeros_like(Y)
        if scaled or len(self.blocks) > 1:  # an array made here: clipped in place
            return np.clip(Y, 0.0, 1.0, out=Y)
        # one block as given, which may be the caller's frames (or a view of them, read-only
        # ones too): never written to, copied only if there is something to clip. Y's own
        # range, not the frames' before resizing: a resize overshoots [0, 1] by rounding
        return Y if Y.min() >= 0.0 and Y.max() <= 1.0 else np.clip(Y, 0.0, 1.0)

    def _range(self):
        if self.value_range is not None:
            return self.value_range
        if self.kind == "bool":
            return 0.0, 1.0
        scale = integer_scale(self.dtype, self.lo, self.hi)  # None unless integer frames
        if scale is not None:
            return scale
        if self.kind == "f" and self.lo >= 0 and self.hi <= 1:
            return 0.0, 1.0
        return self.lo, self.hi


def prepare_frames(frames, size=None, *, crop=None, value_range=None, name="frames"):
    """Frames of any type as the data sources make them: gray, cropped, resized, in [0, 1].

    The pipeline of :func:`from_frames` without the data object, for code that gets
    frames one at a time (a plant's renderer, a camera in a control loop) and must
    convert them exactly as the frames a model was identified on.

    Parameters
    ----------
    frames : array_like, shape (N, H, W) or (N, H, W, C)
        Gray or colour (``C = 3`` or ``4``) frames of any numeric type, time first.
    size : int or (int, int), optional
        Resize every frame to ``(H, W)`` pixels; None keeps the size.
    crop : (int, int, int, int), optional
        ``(top, left, height, width)`` in pixels, applied before resizing.
    value_range : (float, float), optional
        Pixel values mapped to 0 and 1 (default as in :func:`from_frames`).
    name : str, default "frames"
        The argument's name in error messages.

    Returns
    -------
    ndarray, shape (N, H', W')
        Float gray frames in [0, 1].

    Raises
    ------
    TypeError
        ``frames`` not numeric, or a bad ``size``, ``crop`` or ``value_range``.
    DataError
        Wrong shapes, no frames, a crop outside the frames, NaN or inf.

    Examples
    --------
    >>> import numpy as np
    >>> prepare_frames(np.full((2, 100, 80, 3), 255, dtype=np.uint8), size=(51, 51)).shape
    (2, 51, 51)
    """
    crop, size, value_range = check_frame_settings(crop=crop, size=size, value_range=value_range)
    return _gray_frames(frames, crop, size, value_range, name)


def _gray_frames(frames, crop, size, value_range, name="frames"):
    a = _numeric(frames, name)
    if a.ndim not in (3, 4):
        raise DataError(
            f"{name} must have shape (N, H, W) (gray) or (N, H, W, C) (colour, C = 3 or 4), "
            f"got shape {a.shape}; a single frame needs a leading time axis, frames[None]"
        )
    if a.shape[0] == 0:
        raise DataError(f"{name} holds no frames (N = 0)")
    acc = _Frames(name, crop, size, value_range)
    acc.add(a, a.ndim == 4)
    return acc.result()


# -- public functions --------------------------------------------------------------------
def from_frames(frames, u, Ts, size=None, *, crop=None, value_range=None, u_names=None, name=None):
    """Identification data from a stack of frames in memory.

    Parameters
    ----------
    frames : array_like, shape (N, H, W) or (N, H, W, C)
        Gray frames, or colour frames with ``C = 3`` (RGB) or ``4`` (RGBA), of any
        numeric type (``uint8`` camera frames, floats, ...). Time first.
    u : array_like, shape (N,) or (N, nu), or None
        The input applied at each frame (``u[t]`` held from frame ``t`` to ``t + 1``);
        None for a system without inputs.
    Ts : float
        Sample time in seconds (the time between frames).
    size : int or (int, int), optional
        Resize every frame to ``(H, W)`` pixels (rows, columns); an int is a square.
        None keeps the size.
    crop : (int, int, int, int), optional
        ``(top, left, height, width)`` in pixels of the given frames, applied before
        resizing.
    value_range : (float, float), optional
        Pixel values mapped to 0 and 1 (default: see the module notes, e.g. 0..255
        for ``uint8``).
    u_names : sequence of str, optional
        Names of the inputs.
    name : str, optional
        A label for the data set.

    Returns
    -------
    IdData
        Gray frames ``(N, H, W)`` in [0, 1] with ``u`` and ``Ts``.

    Raises
    ------
    TypeError
        ``frames`` or ``u`` is not numeric, ``Ts`` is not a number.
    DataError
        (a ``ValueError``) Wrong shapes, ``u`` not of length ``N``, a crop outside the frames.

    Examples
    --------
    >>> import numpy as np
    >>> rgb = np.zeros((10, 120, 160, 3), dtype=np.uint8)
    >>> data = from_frames(rgb, u=np.ones(10), Ts=0.05, size=(51, 51))
    >>> data.frames.shape, data.u.shape, data.Ts
    ((10, 51, 51), (10, 1), 0.05)
    """
    crop, size, value_range = check_frame_settings(crop=crop, size=size, value_range=value_range)
    Ts = _check_Ts(Ts, "from_frames cannot know the time between frames")
    Y = _gray_frames(frames, crop, size, value_range)
    U = _check_u(u, Y.shape[0])
    return IdData(Y, U, Ts, u_names=u_names, name=name)


def _natural_key(path):
    name = os.path.basename(path)
    return [(0, int(t), "") if t.isdigit() else (1, 0, t.lower()) for t in re.split(r"(\d+)", name) if t]


def _imageio():
    try:
        import imageio.v3 as iio
    except ImportError as exc:
        raise ImportError(
            "reading image and video files needs imageio and Pillow: "
            "pip install sysid_deep[video]  (or: pip install imageio pillow)"
        ) from exc
    return iio


def from_image_folder(path, u=None, *, Ts, size=(51, 51), pattern="*.png", crop=None, value_range=None,
                      u_names=None, name=None):
    """Identification data from a folder of image files, one frame per file.

    Files matching ``pattern`` are read in name order, with numbers compared by value
    (``frame2.png`` before ``frame10.png``), converted to gray, cropped and resized.

    Parameters
    ----------
    path : str or os.PathLike
        The folder.
    u : array_like, shape (N,) or (N, nu), optional
        One input sample per file, in the same order.
    Ts : float
        Sample time in seconds (keyword; a folder of images carries no frame rate).
    size : int or (int, int) or None, default (51, 51)
        Frame size ``(H, W)`` after resizing (the paper's 51 x 51); None keeps the
        files' size, which must then be the same for every file.
    pattern : str, default ``"*.png"``
        Glob pattern of the frame files inside ``path`` (e.g. ``"*.jpg"``, ``"img_*.tif"``).
    crop : (int, int, int, int), optional
        ``(top, left, height, width)`` applied before resizing, as in :func:`from_frames`.
    value_range : (float, float), optional
        Pixel values mapped to 0 and 1, as in :func:`from_frames`.
    u_names : sequence of str, optional
        Names of the inputs.
    name : str, optional
        A label for the data set; default the folder's name.

    Returns
    -------
    IdData
        Gray frames ``(N, H, W)`` in [0, 1], one per file, with ``u`` and ``Ts``.

    Raises
    ------
    ImportError
        imageio is not installed (the ``video`` extra).
    DataError
        (a ``ValueError``) No file matches, files of different sizes without ``size``, ``u`` of another
        length than the number of files.
    """
    crop, size, value_range = check_frame_settings(crop=crop, size=size, value_range=value_range)
    Ts = _check_Ts(Ts, "a folder of images carries no frame rate")
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a folder path (str or os.PathLike), got {type(path).__name__}")
    if not isinstance(pattern, str) or not pattern:
        raise TypeError(f"pattern must be a non-empty glob pattern string, got {pattern!r}")
    folder = os.fspath(path)
    if not os.path.isdir(folder):
        raise DataError(f"path {folder!r} is not a folder" + (" (it is a file: use from_video for a video)"
                                                             if os.path.isfile(folder) else ""))
    files = sorted((f for f in glob.glob(os.path.join(glob.escape(folder), pattern)) if os.path.isfile(f)),
                   key=_natural_key)
    if not files:
        raise DataError(f"no file in {folder!r} matches pattern={pattern!r}")
    iio = _imageio()
    acc = _Frames("frames", crop, size, value_range)
    for f in files:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)  # imageio's legacy plugin notices
                img = iio.imread(f)
        except Exception as exc:  # noqa: BLE001 - any reader failure is reported with its file
            raise DataError(f"cannot read image {f!r}: {exc}") from None
        if img.ndim not in (2, 3):
            raise DataError(f"image {f!r} has shape {img.shape}: one gray or colour frame per file is expected")
        acc.add(img[None], img.ndim == 3, where=f"image {f!r}")
    Y = acc.result()
    U = _check_u(u, Y.shape[0])
    return IdData(Y, U, Ts, u_names=u_names, name=name or os.path.basename(os.path.normpath(folder)))


def _has_video_plugin():
    for module in ("imageio_ffmpeg", "av"):
        try:
            __import__(module)
            return True
        except ImportError:
            continue
    return False


def _ffmpeg_error(path):
    ext = os.path.splitext(path)[1] or "this"
    return ImportError(
        f"reading {ext} video {path!r} needs imageio's FFMPEG plugin: pip install imageio[ffmpeg] "
        "(or pip install av). Without it, GIF, animated PNG/WebP and multi-page TIFF files "
        "can be read, or a folder of frames with from_image_folder"
    )


def from_video(path, u=None, Ts=None, size=(51, 51), max_frames=None, *, crop=None, value_range=None,
               u_names=None, name=None):
    """Identification data from a video file (every frame, in order).

    Parameters
    ----------
    path : str or os.PathLike
        The video. GIF, animated PNG and WebP and multi-page TIFF are read with the
        ``video`` extra alone; MP4, AVI, MOV and other containers need
        ``pip install imageio[ffmpeg]``.
    u : array_like, shape (N,) or (N, nu), optional
        One input sample per frame. With ``max_frames``, a longer ``u`` is cut to the
        frames read.
    Ts : float, optional
        Sample time in seconds. Default: from the file, ``1 / fps`` (or the frame
        duration of a GIF); an error when the file does not say, or when its frames
        are not equally spaced in time. A GIF frame lasting ``k`` times the shortest
        is read as ``k`` samples, with a :class:`~sysid_deep.DataWarning` (GIF
        writers, Pillow among them, merge identical consecutive frames). Give ``Ts``
        to override the file (a slowed-down recording, a GIF whose 10 ms resolution
        rounds the frame time); the frames are then read as stored.
    size : int or (int, int) or None, default (51, 51)
        Frame size ``(H, W)`` after resizing; None keeps the video's size.
    max_frames : int, optional
        Read at most this many samples from the start. The sample time read from the
        file is still the whole file's (a GIF's frame durations are read to its end).
    crop : (int, int, int, int), optional
        ``(top, left, height, width)`` applied before resizing, as in :func:`from_frames`.
    value_range : (float, float), optional
        Pixel values mapped to 0 and 1, as in :func:`from_frames`.
    u_names : sequence of str, optional
        Names of the inputs.
    name : str, optional
        A label for the data set; default the file's name.

    Returns
    -------
    IdData
        Gray frames ``(N, H, W)`` in [0, 1] with ``u`` and ``Ts``.

    Raises
    ------
    ImportError
        imageio is missing (``pip install sysid_deep[video]``), or the container needs
        the FFMPEG plugin (``pip install imageio[ffmpeg]``).
    DataError
        (a ``ValueError``) The file cannot be read, holds no frames, has no frame rate and ``Ts`` is not
        given, or ``u`` does not match the frames.
    """
    crop, size, value_range = check_frame_settings(crop=crop, size=size, value_range=value_range)
    if Ts is not None:
        Ts = _check_Ts(Ts, "")
    if max_frames is not None:
        if isinstance(max_frames, bool) or not isinstance(max_frames, numbers.Integral):
            raise TypeError(f"max_frames must be None or a positive int, got {max_frames!r}")
        if max_frames < 1:
            raise DataError(f"max_frames must be >= 1, got {max_frames}")
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a file path (str or os.PathLike), got {type(path).__name__}")
    path = os.fspath(path)
    if os.path.isdir(path):
        raise DataError(f"path {path!r} is a folder: use from_image_folder for a folder of frames")
    if not os.path.isfile(path):
        raise DataError(f"path {path!r}: no such file")
    iio = _imageio()
    if path.lower().endswith(_VIDEO_CONTAINERS) and not _has_video_plugin():
        raise _ffmpeg_error(path)

    acc = _Frames("frames", crop, size, value_range)
    durations, count = [], 0
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # imageio's legacy plugin notices
            reader = iio.imopen(path, "r")
    except Exception as exc:  # noqa: BLE001 - any reader failure is reported with its file
        # no reader for it: FFMPEG might read it, unless it is installed or the format needs none
        if ("Could not find a backend" in str(exc) and not _has_video_plugin()
                and not path.lower().endswith(_WITHOUT_FFMPEG)):
            raise _ffmpeg_error(path) from None
        raise DataError(f"cannot read video {path!r}: {exc}") from None
    with reader:
        try:
            meta = dict(reader.metadata())
        except Exception:  # noqa: BLE001 - metadata is optional
            meta = {}
        fps = meta.get("fps")
        per_frame = Ts is None and fps is None and "duration" in meta
        frames = reader.iter()
        while max_frames is None or count < max_frames:
            try:
                frame = next(frames)
                if per_frame:
                    durations.append(reader.metadata(index=count).get("duration") if count else meta["duration"])
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 - a corrupt file fails inside the reader
                raise DataError(f"cannot read frame {count} of video {path!r}: {exc}") from None
            frame = np.asarray(frame)
            if frame.ndim not in (2, 3):
                raise DataError(f"frame {count} of {path!r} has shape {frame.shape}, expected (H, W) or (H, W, C)")
            acc.add(frame[None], frame.ndim == 3, where=f"frame {count} of {path!r}")
            count += 1
        if per_frame and count == max_frames:
            # the sample time is the whole file's: the frames before the cut may all be
            # merged ones, lasting several sample times, and the last one read is no hold frame
            durations += _durations_after(reader, count)
    if count == 0:
        raise DataError(f"video {path!r} holds no frames")
    repeats = None
    if Ts is None:
        Ts, repeats = _file_sample_time(path, fps, durations)
    Y = acc.result()
    if repeats is not None:
        Y = np.repeat(Y, repeats[:count], axis=0)[:max_frames]
    U = _check_u(u, Y.shape[0], cut=max_frames is not None)
    return IdData(Y, U, Ts, u_names=u_names, name=name or os.path.basename(path))


def _durations_after(reader, start):
    """The frame durations of a video's frames from ``start`` to its end (metadata only)."""
    out = []
    while True:
        try:
            out.append(reader.metadata(index=start + len(out)).get("duration"))
        except (EOFError, IndexError):
            return out
        except Exception as exc:  # noqa: BLE001 - a corrupt file fails inside the reader
            raise DataError(f"cannot read the duration of frame {start + len(out)}: {exc}") from None


def _file_sample_time(path, fps, durations):
    """``(Ts, repeats)`` of a video: its frame rate, or the per-frame durations of a GIF.

    ``repeats`` is None, or how many samples each frame stands for: GIF writers
    (Pillow, so imageio) merge identical consecutive frames into one frame of twice
    the duration, so a frame lasting ``k`` sample times is what a camera at ``Ts`` saw
    ``k`` times, and repeating it restores the record, one frame per input sample.
    """
    if fps:
        return 1.0 / float(fps), None
    d = np.array([np.nan if v is None else v for v in durations], dtype=float)
    # the last frame of a GIF often carries a longer "hold" duration: it is not a sample
    d_used = d[:-1] if d.size > 1 else d
    if d_used.size == 0 or not np.all(np.isfinite(d_used)) or np.any(d_used <= 0):
        raise DataError(f"video {path!r} does not give its frame rate: pass Ts (the sample time in seconds)")
    if np.ptp(d_used) <= 1e-9:
        return float(d_used[0]) / 1000.0, None
    step = d_used.min()
    k = np.rint(d_used / step)
    if np.any(np.abs(d_used - k * step) > 1e-6 * step):
        raise DataError(
            f"the frames of {path!r} are not equally spaced in time (durations from "
            f"{d_used.min():g} to {d_used.max():g} ms, not multiples of one sample time): pass Ts "
            "if the frames are samples at a fixed rate"
        )
    repeats = np.append(k.astype(int), 1)  # the last, "hold" frame stands for one sample
    held = int(np.count_nonzero(repeats > 1))
    warn_external(
        f"{held} of the {d.size} frames in the whole of {path!r} last several sample times of {step:g} ms (up to "
        f"{int(k.max())}): GIF writers merge identical consecutive frames, so each is repeated for every "
        f"sample time it lasts ({int(repeats.sum())} frames); pass Ts to read the frames as stored",
        DataWarning,
    )
    return float(step) / 1000.0, repeats


def _env_sample_time(env):
    base = getattr(env, "unwrapped", env)
    for attr in ("dt", "tau"):
        v = getattr(base, attr, None)
        if isinstance(v, numbers.Real) and not isinstance(v, bool) and v > 0:
            return float(v)
    return None


def from_gymnasium(env, policy=None, n_steps=400, size=(51, 51), seed=0, *, Ts=None, crop=None,
                   value_range=None, name=None):
    """Record a Gymnasium environment: rendered frames and the actions taken.

    At each of ``n_steps`` samples the frame ``env.render()`` is recorded, then the
    action ``u[t]`` is chosen and applied with ``env.step``: so ``u[t]`` first shows in
    frame ``t + 1``, the package's convention.

    Parameters
    ----------
    env : gymnasium.Env or str
        An environment made with ``render_mode="rgb_array"``, e.g.
        ``gymnasium.make("Pendulum-v1", render_mode="rgb_array")``; or an environment
        id, made so (and closed afterwards) here.
    policy : callable, array_like or None
        ``policy(observation) -> action``; or the actions themselves, shape
        ``(n_steps,)`` or ``(n_steps, nu)``; None draws uniformly random actions from
        ``env.action_space`` (a white input, seeded by ``seed``).
    n_steps : int, default 400
        Number of samples ``N`` (the paper's 400).
    size : int or (int, int) or None, default (51, 51)
        Frame size after gray conversion and resizing.
    seed : int, default 0
        Seeds ``env.reset`` and the random actions.
    Ts : float, optional
        Sample time; default the environment's ``dt`` (or ``tau``) attribute.
    crop : (int, int, int, int), optional
        ``(top, left, height, width)`` applied before resizing, as in :func:`from_frames`.
    value_range : (float, float), optional
        Pixel values mapped to 0 and 1, as in :func:`from_frames`.
    name : str, optional
        A label for the data set.

    Returns
    -------
    IdData
        Frames ``(N, H, W)`` in [0, 1] and the actions ``(N, nu)`` (a discrete action
        is one column of its index).

    Raises
    ------
    TypeError
        ``n_steps`` or ``seed`` is not an int, ``env`` does not step and render
        frames, or there is no ``policy`` and no ``action_space`` to sample from.
    DataError
        ``n_steps < 1``, the environment does not render RGB frames, or it gives no
        sample time and ``Ts`` is not given.
    ImportError
        ``env`` is an id and Gymnasium is not installed (the ``gym`` extra).

    Notes
    -----
    An episode's time limit (``truncated``) is ignored, so one record can be longer
    than an episode of the registered environment (Pendulum-v1 stops at 200 steps):
    the dynamics go on. A true end (``terminated``, e.g. a pole that fell) stops the
    record with a warning, shorter than ``n_steps``, since the system cannot go on.
    Requires the ``gym`` extra (``pip install sysid_deep[gym]``, which brings
    ``gymnasium[classic-control]`` and pygame).

    Examples
    --------
    >>> import gymnasium                                                  # doctest: +SKIP
    >>> env = gymnasium.make("Pendulum-v1", render_mode="rgb_array")      # doctest: +SKIP
    >>> data = from_gymnasium(env, n_steps=400)                           # doctest: +SKIP
    >>> data.frames.shape, data.Ts                                        # doctest: +SKIP
    ((400, 51, 51), 0.05)
    """
    crop, size, value_range = check_frame_settings(crop=crop, size=size, value_range=value_range)
    if isinstance(n_steps, bool) or not isinstance(n_steps, numbers.Integral):
        raise TypeError(f"n_steps must be an int, got {type(n_steps).__name__}")
    if n_steps < 1:
        raise DataError(f"n_steps must be >= 1, got {n_steps}")
    n_steps = int(n_steps)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, numbers.Integral)):
        raise TypeError(f"seed must be an int or None, got {type(seed).__name__}")
    own = isinstance(env, str)
    if own:
        env, name = _make_env(env), name or env
    try:
        Ts = _check_env(env, Ts)
        actions = None
        if policy is not None and not callable(policy):
            actions = _check_u(policy, n_steps, name="policy")
        space = getattr(env, "action_space", None)
        if policy is None:
            if space is None or not callable(getattr(space, "sample", None)):
                raise TypeError("env has no action_space to sample from: pass policy (a callable or the actions)")
            if seed is not None and callable(getattr(space, "seed", None)):
                space.seed(int(seed))
        acc = _Frames("frames", crop, size, value_range)
        us = _record(env, policy, actions, space, n_steps, seed, acc)
    finally:
        if own:
            env.close()
    Y = acc.result()
    U = np.array(us, dtype=float)
    if U.shape[1] == 0:
        U = None
    return IdData(Y, U, Ts, name=name)


def _make_env(env_id):
    """``gymnasium.make(env_id)`` rendering RGB frames, with an install hint if needed."""
    try:
        import gymnasium
    except ImportError as exc:
        raise ImportError(
            'from_gymnasium needs gymnasium: pip install "sysid_deep[gym]"  (which brings '
            "gymnasium[classic-control] and pygame)"
        ) from exc
    return gymnasium.make(env_id, render_mode="rgb_array")


def _check_env(env, Ts):
    """Check that ``env`` steps and renders frames; returns the sample time."""
    for attr in ("reset", "step", "render"):
        if not callable(getattr(env, attr, None)):
            raise TypeError(f"env must be a gymnasium.Env (with reset, step and render), got {type(env).__name__}")
    mode = getattr(env, "render_mode", None)
    if mode != "rgb_array":
        raise DataError(
            f"env must render frames: make it with render_mode='rgb_array' (it has render_mode={mode!r}), "
            "e.g. gymnasium.make('Pendulum-v1', render_mode='rgb_array')"
        )
    if Ts is None:
        Ts = _env_sample_time(env)
        if Ts is None:
            raise DataError(f"env {type(getattr(env, 'unwrapped', env)).__name__} has no dt attribute: pass Ts")
    return _check_Ts(Ts, "")


def _record(env, policy, actions, space, n_steps, seed, acc):
    """Run one episode of ``n_steps``: frames into ``acc``, the actions returned as rows."""
    us = []
    obs, _ = env.reset(seed=None if seed is None else int(seed))
    for t in range(n_steps):
        frame = env.render()
        if frame is None:
            raise DataError("env.render() returned None: make the env with render_mode='rgb_array'")
        frame = np.asarray(frame)
        if frame.ndim not in (2, 3):
            raise DataError(f"env.render() returned shape {frame.shape}, expected (H, W, 3)")
        acc.add(frame[None], frame.ndim == 3, where="env.render()")
        if actions is not None:
            action = _as_env_action(actions[t], space)
        elif policy is None:
            action = space.sample()
        else:
            action = policy(obs)
        u_t = np.asarray(action, dtype=float).ravel()
        if us and u_t.size != us[0].size:
            raise DataError(f"policy returned {u_t.size} action values at step {t}, {us[0].size} before")
        us.append(u_t)
        obs, _, terminated, _truncated, _ = env.step(action)
        if terminated and t < n_steps - 1:
            warn_external(
                f"the episode terminated after {t + 1} of n_steps={n_steps} steps; the record "
                f"holds {t + 1} samples (the frames before each action taken)",
                RuntimeWarning)
            break
    return us


def _as_env_action(a, space):
    """An action row from a given action array, shaped for ``space``."""
    shape = getattr(space, "shape", None)
    dtype = getattr(space, "dtype", None)
    if shape == () or (shape is None and a.size == 1):
        # Discrete: an int index
        if dtype is not None and np.issubdtype(dtype, np.integer):
            return int(round(float(a[0])))
        return a[0] if shape is None else np.asarray(a[0], dtype=dtype)
    out = np.asarray(a, dtype=dtype if dtype is not None else float)
    return out.reshape(shape) if shape is not None else out
