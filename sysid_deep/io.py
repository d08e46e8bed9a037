"""Saving and loading fitted models: arrays in ``.npz`` plus JSON metadata, no pickle.

Loading never executes code from the file: the class is looked up in the fixed table
:data:`sysid_deep.registry.METHODS`, settings and fitted scalars come from JSON, arrays are
read with ``allow_pickle=False``. Files are versioned; a file from another format
version, a truncated or corrupt file, or a file that is not a model raises
:class:`~sysid_deep.exceptions.ModelFormatError`. Compatibility runs one way: a
file loads in the version that wrote it and in every later one (settings and fitted
attributes added since take the values that reproduce the older model), never in an
earlier version that lacks one of its settings, which is refused by name rather than
dropped, since a setting changes what the model computes (docs/design.md, "Model
files"). Writing is atomic: the file is
written under a temporary name in the target folder and renamed, so an interrupted
save never leaves a half-written file under the final name.
"""

import inspect
import json
import os

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ._version import __version__
from .checks import check_save_path
from .data import IdData, npz_kind, read_npz, write_npz_atomic
from .exceptions import ModelFormatError
from .registry import METHODS, class_from_key, class_key

__all__ = ["save", "load", "read", "from_npz", "FORMAT", "FORMAT_VERSION"]

#: what a file saved by this version says wrote it
_WRITTEN_BY = f"sysid_deep {__version__}"

#: The ``format`` field of a model file's metadata.
FORMAT = "sysid_deep.model"
#: The model-file version this package writes and reads.
FORMAT_VERSION = 1


def _to_json(v):
    """JSON form of settings and fitted scalars, keeping tuples distinguishable."""
    if isinstance(v, tuple):
        return {"__tuple__": [_to_json(x) for x in v]}
    if isinstance(v, list):
        return [_to_json(x) for x in v]
    if isinstance(v, dict):
        return {"__dict__": [[_to_json(k), _to_json(x)] for k, x in v.items()]}
    if isinstance(v, np.generic):
        return v.item()
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    raise TypeError(f"cannot store a {type(v).__name__} in model metadata")


def _from_json(v):
    if isinstance(v, dict):
        if "__tuple__" in v:
            return tuple(_from_json(x) for x in v["__tuple__"])
        if "__dict__" in v:
            return {_from_json(k): _from_json(x) for k, x in v["__dict__"]}
        raise ModelFormatError(f"unexpected object in model metadata: {sorted(v)}")
    if isinstance(v, list):
        return [_from_json(x) for x in v]
    return v


def save(model, path):
    """Write a fitted model to ``path`` (``.npz``).

    Parameters
    ----------
    model : DynamicModel
        A fitted model of the package.
    path : str or os.PathLike
        The file to write, in a folder that exists; written atomically.

    Returns
    -------
    str
        The path written.

    Raises
    ------
    NotFittedError
        ``model`` is not fitted.
    TypeError
        ``model`` is not one of the package's estimators, or ``path`` is not a path.
    ValueError
        A setting and what was fitted for it disagree (a setting changed by
        ``set_params`` after fit), which :func:`load` would refuse.
    FileNotFoundError
        The folder of ``path`` does not exist.

    Notes
    -----
    The file loads in this version and every later one; an earlier version that
    lacks one of the model's settings refuses it (see :func:`load`).
    """
    check_is_fitted(model)
    path = check_save_path(path, "the model ")
    key = class_key(model)  # a model of one's own is refused as such, before its state is read
    try:
        model._check_state()  # what load would refuse is not written
    except ValueError as exc:
        raise ValueError(f"cannot save this {type(model).__name__}: {exc}; load would refuse the file "
                         "(a setting changed by set_params after fit is fitted by fit only)") from None
    arrays, attrs = model._get_state()
    params = model.get_params(deep=False)
    if "random_state" in params and not isinstance(params["random_state"], (int, type(None))):
        params["random_state"] = None  # a Generator is not storable; the fitted arrays are
    meta = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "written_by": _WRITTEN_BY,  # read only to name it when a file is refused
        "class": key,
        "params": _to_json(params),
        "attrs": _to_json(attrs),
    }
    arrays = {f"a:{k}": v for k, v in arrays.items()}
    return write_npz_atomic(path, {"__meta__": np.array(json.dumps(meta)), **arrays})


def load(path):
    """Read a model written by :func:`save` (or ``model.save``).

    Parameters
    ----------
    path : str or os.PathLike
        The model file.

    Returns
    -------
    DynamicModel
        The fitted model, its settings and fitted arrays as they were saved (bit for
        bit).

    Raises
    ------
    ModelFormatError
        Not a model file, another format version, a truncated or corrupt file, or a
        file written by a later version with a setting this version does not have.
    FileNotFoundError
        No such file.
    TypeError
        ``path`` is not a path.

    Notes
    -----
    Files of earlier versions load (their predictions unchanged: the test suite
    keeps such files); files of later versions load only while every setting they
    hold exists here. A setting this version lacks is refused by name, not
    dropped: the model it describes may compute something this version cannot.
    """
    return from_npz(read_npz(path, "model", ModelFormatError), path)


def read(path):
    """Read a file of the package, whatever it holds: data or a fitted model.

    The file is opened once; :func:`~sysid_deep.data.npz_kind` of its arrays says
    which it is (the command line's ``compare`` and ``show`` take their files in
    either order this way).

    Parameters
    ----------
    path : str or os.PathLike
        A file written by :meth:`IdData.save <sysid_deep.IdData.save>` or :func:`save`.

    Returns
    -------
    IdData or DynamicModel
        The data, or the fitted model (as :func:`load` returns it).

    Raises
    ------
    ModelFormatError
        Neither (as :func:`load` says it), or a model file that does not load.
    DataError
        A data file that does not load (as :meth:`IdData.load <sysid_deep.IdData.load>`).
    FileNotFoundError
        No such file.
    TypeError
        ``path`` is not a path.
    """
    arrays = read_npz(path, "data or model", ModelFormatError)
    return IdData.from_npz(arrays, os.fsdecode(path)) if npz_kind(arrays) == "data" else from_npz(arrays, path)


def _writer(meta):
    """The version that wrote a model file, as the refusal of its settings names it."""
    written_by = meta.get("written_by")
    if written_by is None:  # files saved before it was stored
        return "the version that wrote it"
    if written_by == _WRITTEN_BY:  # a development copy newer than this one, same number
        return f"the copy of {written_by} that wrote it (a newer development copy of this version)"
    return written_by


def from_npz(arrays, path="the arrays"):
    """Build the model from the arrays of a model file, as :func:`load` does.

    The model-file counterpart of :meth:`IdData.from_npz
    <sysid_deep.IdData.from_npz>`: for a caller that has read a file once with
    :func:`~sysid_deep.data.read_npz` and asked :func:`~sysid_deep.data.npz_kind`
    what it holds (the command line's ``compare`` and ``show`` do).

    Parameters
    ----------
    arrays : mapping of str -> ndarray
        What :func:`~sysid_deep.data.read_npz` returns for a file written by
        :func:`save`: ``__meta__`` (JSON: format, class, settings, fitted scalars)
        and the fitted arrays.
    path : str or os.PathLike, optional
        Names the file in error messages.

    Returns
    -------
    DynamicModel
        The fitted model, bit for bit the one :func:`load` returns for the file.

    Raises
    ------
    ModelFormatError
        The arrays are a data file's or no model's, another format version, or an
        incomplete, inconsistent or later version's model (as :func:`load` says it).
    """
    path = os.fsdecode(path)
    kind = npz_kind(arrays)
    if kind != "model":
        if kind == "data":  # what IdData.save writes: the arguments swapped, as a rule
            raise ModelFormatError(
                f"{path} is a data file (arrays {sorted(arrays)}), not a model: read it with "
                "sysid_deep.IdData.load, or identify a model from it first")
        raise ModelFormatError(f"{path} is not a sysid_deep model file (no metadata)")
    try:
        meta = json.loads(str(arrays["__meta__"]))
    except ValueError as exc:
        raise ModelFormatError(f"{path} is not a readable sysid_deep model file: {exc}") from None
    # copies: the model owns its arrays, as IdData owns its own (the caller's stay theirs)
    arrays = {k[2:]: np.array(v, copy=True) for k, v in arrays.items() if k.startswith("a:")}
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        fmt = meta.get("format") if isinstance(meta, dict) else None
        raise ModelFormatError(f"{path} is not a sysid_deep model file (format {fmt!r})")
    if meta.get("version") != FORMAT_VERSION:
        raise ModelFormatError(
            f"{path} was written in model format version {meta.get('version')!r}; this version of "
            f"sysid_deep reads version {FORMAT_VERSION}"
        )
    key = meta.get("class")
    if key not in METHODS.values():
        raise ModelFormatError(f"{path} names an unknown model class {key!r}")
    cls = class_from_key(key)
    name = cls.__name__
    try:
        params = _from_json(meta["params"])
        if not isinstance(params, dict):
            raise TypeError(f"settings must be a mapping, got {type(params).__name__}")
        unknown = sorted(set(params) - set(inspect.signature(cls).parameters))
        if unknown:
            # not dropped: a setting this version lacks changes what the model computes
            raise ModelFormatError(
                f"{path} holds {name} settings this version of sysid_deep does not have: {', '.join(unknown)}. "
                "A model file loads in the version that wrote it and in later ones, not in earlier ones "
                f"(a file of a later version that added a setting); load it with {_writer(meta)} or a later one")
        # a setting whose default changed since the file was written: the value it was fitted with
        model = cls(**{**cls._defaults_before, **params})
    except (KeyError, TypeError) as exc:
        raise ModelFormatError(f"{path} holds unusable {name} settings: {exc}") from None
    try:
        model._set_state(arrays, _from_json(meta["attrs"]))
    except (KeyError, ValueError, TypeError, AttributeError, IndexError) as exc:
        raise ModelFormatError(f"{path} holds an incomplete {name}: {exc}") from None
    try:
        model._check_state()
    except ValueError as exc:
        raise ModelFormatError(f"{path} holds an inconsistent {name}: {exc}") from None
    return model
