"""The runtime of :mod:`sysid_deep.numpy_eval`: compiled graphs as numpy callables.

:class:`NumpyFunction` compiles an ``MXFunction`` once (:mod:`.compiler`) and is
then called like the CasADi function, numpy arrays in and out;
:class:`CasadiFunction` gives any other ``casadi.Function`` the same interface, and
:func:`numpy_or_casadi` picks between them.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .compiler import _OP_NAMES, UnsupportedOperation, _Compiler, _convert_input, _zero_mask

__all__ = ["CasadiFunction", "NumpyFunction", "numpy_or_casadi", "supports"]


class _MapCall:
    """Serial evaluation of a casadi ``Map`` with an inner numpy callable."""

    def __init__(self, inner, n, in_cols, out_shapes):
        self.inner = inner
        self.n = n
        self.in_cols = in_cols
        self.out_shapes = out_shapes

    def __call__(self, *args):
        results = []
        for j in range(self.n):
            sub = [a[:, j * c : (j + 1) * c] for a, c in zip(args, self.in_cols)]
            results.append(self.inner(*sub))
        outs = []
        for i, shape in enumerate(self.out_shapes):
            if self.n == 0:
                outs.append(np.zeros(shape))
            else:
                outs.append(np.concatenate([r[i] for r in results], axis=1))
        return tuple(outs)


def _callable_for(fn, check, max_dense):
    """Numpy-in/numpy-out callable for a function called inside a graph."""
    cls = fn.class_name()
    if cls == "MXFunction":
        try:
            return NumpyFunction(fn, check=check, max_dense=max_dense)
        except UnsupportedOperation:
            return CasadiFunction(fn)
    if cls in ("Map", "OmpMap", "ThreadMap"):
        info = fn.info()
        inner_fn, n = info["f"], int(info["n"])
        inner = _callable_for(inner_fn, check, max_dense)
        in_cols = [inner_fn.size2_in(i) for i in range(inner_fn.n_in())]
        out_shapes = [(fn.size1_out(i), fn.size2_out(i)) for i in range(fn.n_out())]
        return _MapCall(inner, n, in_cols, out_shapes)
    return CasadiFunction(fn)


class NumpyFunction:
    """Evaluate a ``casadi.Function`` (MX) with numpy by executing its instruction list.

    The instruction list is translated once, at construction, into a
    straight-line Python function; calls then execute one numpy/BLAS
    operation per CasADi instruction.

    Parameters
    ----------
    f : casadi.Function
        An ``MXFunction``.
    check : bool, optional
        Insert a shape/dtype/structural-zero check after every instruction
        (slow; for testing).
    max_dense : int, optional
        Largest number of elements of a *sparse* node that is accepted in
        the dense representation; larger graphs raise
        :class:`UnsupportedOperation` so callers fall back to CasADi.
    bound : dict of int to array_like, optional
        Inputs fixed at compilation (input index -> value, e.g. a record's data):
        compiled as constants, so they are not arguments of the call, and what the
        graph derives from them alone (a transpose of the data) is stored once. The
        values are copied, so later changes to the arrays given (even to a read-only
        one whose owner turns writing back on) cannot make the stored transpose
        disagree with the value.

    Attributes
    ----------
    name : str
        Name of the wrapped function.
    n_in, n_out : int
        Number of inputs (not counting the bound ones) and outputs.
    shapes_in, shapes_out : list of tuple of int
        Shapes of the inputs (not the bound ones) and outputs.
    source : str
        The generated Python source (for inspection).
    ops : set of str
        ``OP_*`` names of the instructions used by ``f``.

    Raises
    ------
    TypeError
        If ``f`` is not a ``casadi.Function``.
    ValueError
        A bound input is not an input index of ``f`` or its value has the wrong shape.
    UnsupportedOperation
        If ``f`` is not an ``MXFunction`` or contains an instruction that is
        not supported; the message and ``op_name`` attribute name the
        CasADi ``OP_*`` code.

    Notes
    -----
    Inputs may be scalars (broadcast), 1-D arrays with ``numel`` elements
    (column-major, as CasADi), or 2-D arrays of the input's shape; they are
    never modified.  Outputs are returned as a tuple of dense 2-D float64
    arrays of the outputs' shapes, freshly allocated on every call (never
    views of inputs, constants, or of each other).
    """

    def __init__(self, f, *, check=False, max_dense=1 << 24, bound=None):
        if not isinstance(f, ca.Function):
            raise TypeError(f"expected a casadi.Function, got {type(f).__name__}")
        if f.class_name() != "MXFunction":
            raise UnsupportedOperation(
                None, f"NumpyFunction needs an MXFunction, got {f.class_name()} '{f.name()}'"
            )
        fixed = {}
        for i, value in (bound or {}).items():
            if not (isinstance(i, (int, np.integer)) and 0 <= i < f.n_in()):
                raise ValueError(f"bound: {i!r} is not an input index of '{f.name()}' (0..{f.n_in() - 1})")
            shape = (f.size1_in(i), f.size2_in(i))
            a = np.asarray(value)
            if a.shape != shape:
                raise ValueError(f"bound: input {i} of '{f.name()}' has shape {shape}, got {a.shape}")
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"bound: input {i} of '{f.name()}' is sparse; only dense inputs can be bound")
            a = np.array(a, dtype=np.float64)
            a.setflags(write=False)
            fixed[int(i)] = a
        comp = _Compiler(f, check, max_dense, _callable_for, fixed)
        self._run, self.source = comp.compile()
        self.function = f
        self.name = f.name()
        self.n_in = f.n_in() - len(fixed)
        self.n_out = f.n_out()
        self.shapes_in = [s for i, s in enumerate(comp.in_shapes) if i not in fixed]
        self.shapes_out = comp.out_shapes
        self.ops = {_OP_NAMES.get(op, str(op)) for op in comp.used_ops}

    @classmethod
    def supports(cls, f):
        """Return True if ``f`` can be evaluated by :class:`NumpyFunction`.

        Parameters
        ----------
        f : casadi.Function
            The function to try.

        Returns
        -------
        bool
            Whether it compiles (it is compiled once to find out).
        """
        try:
            cls(f)
        except UnsupportedOperation:
            return False
        return True

    def __call__(self, *args):
        """Evaluate the function.

        Parameters
        ----------
        *args : array_like
            One argument per input.

        Returns
        -------
        tuple of numpy.ndarray
            Dense float64 arrays of shape ``shapes_out[i]``.
        """
        if len(args) != self.n_in:
            raise TypeError(f"{self.name}: expected {self.n_in} arguments, got {len(args)}")
        # CasADi propagates inf/nan silently; so do we.
        with np.errstate(all="ignore"):
            return self._run(*args)

    def __repr__(self):
        return f"NumpyFunction({self.name!r}, n_in={self.n_in}, n_out={self.n_out})"


def supports(f):
    """Return True if ``f`` can be evaluated by :class:`NumpyFunction`.

    Parameters
    ----------
    f : casadi.Function
        The function to try.

    Returns
    -------
    bool
        Whether it compiles (it is compiled once to find out).
    """
    return NumpyFunction.supports(f)


class CasadiFunction:
    """Call a ``casadi.Function`` with the numpy interface of :class:`NumpyFunction`.

    Used as the fallback for functions :class:`NumpyFunction` cannot run
    (SX functions, unsupported operations).  Arguments are converted to
    ``casadi.DM`` and outputs back to dense numpy arrays on every call.

    Parameters
    ----------
    f : casadi.Function
        Any CasADi function.

    Attributes
    ----------
    function : casadi.Function
        The function given.
    name : str
        Its name.
    n_in, n_out : int
        Number of inputs and outputs.
    shapes_in, shapes_out : list of tuple of int
        Shapes of the inputs and outputs.
    """

    def __init__(self, f):
        self.function = f
        self.name = f.name()
        self.n_in = f.n_in()
        self.n_out = f.n_out()
        self.shapes_in = [(f.size1_in(i), f.size2_in(i)) for i in range(self.n_in)]
        self.shapes_out = [(f.size1_out(i), f.size2_out(i)) for i in range(self.n_out)]
        self._sp_in = [f.sparsity_in(i) for i in range(self.n_in)]
        self._masks = [None if sp.is_dense() else _zero_mask(sp) for sp in self._sp_in]

    def __call__(self, *args):
        """Evaluate the function; same conventions as :meth:`NumpyFunction.__call__`."""
        if len(args) != self.n_in:
            raise TypeError(f"{self.name}: expected {self.n_in} arguments, got {len(args)}")
        dms = []
        for i, a in enumerate(args):
            arr = _convert_input(a, self.shapes_in[i], self._masks[i], i)
            dm = ca.DM(arr)
            if not self._sp_in[i].is_dense():
                dm = ca.project(dm, self._sp_in[i])
            dms.append(dm)
        res = self.function.call(dms)
        return tuple(np.array(r.full(), dtype=np.float64).reshape(s) for r, s in zip(res, self.shapes_out))

    def __repr__(self):
        return f"CasadiFunction({self.name!r}, n_in={self.n_in}, n_out={self.n_out})"


def numpy_or_casadi(f, **kwargs):
    """Return a :class:`NumpyFunction` for ``f`` if supported, else a :class:`CasadiFunction`.

    Parameters
    ----------
    f : casadi.Function
        The function to evaluate.
    **kwargs
        Passed to :class:`NumpyFunction`.

    Returns
    -------
    NumpyFunction or CasadiFunction
        Both take numpy arrays and return a tuple of dense 2-D float64 arrays.
    """
    try:
        return NumpyFunction(f, **kwargs)
    except UnsupportedOperation:
        return CasadiFunction(f)
