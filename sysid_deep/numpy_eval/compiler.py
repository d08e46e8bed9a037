"""The compiler of :mod:`sysid_deep.numpy_eval`: a CasADi MX Function's instructions to numpy.

CasADi's virtual machine evaluates dense matrix products without BLAS and
elementwise transcendental functions one scalar at a time, which dominates
the cost of loss/gradient evaluations of neural-network models defined as MX
graphs.  :class:`NumpyFunction` walks the algorithm of an ``MXFunction``
(``f.n_instructions()``, ``f.instruction_id(k)``, ...) once, translates every
instruction into a numpy statement and compiles the result into a single
straight-line Python function, so a call costs one numpy/BLAS operation per
instruction and no per-instruction interpreter dispatch.

Value representation
--------------------
Every work value is held as a dense, 2-D ``float64`` numpy array with the
full shape of its MX node.  Entries outside the node's sparsity pattern
(structural zeros) are kept at exactly ``0.0``; this invariant is what makes
dense numpy operations agree with CasADi's sparse ones.  Operations whose
dense evaluation could create a nonzero at a structural zero (e.g. ``0/0``,
a sparse ``mtimes`` whose product pattern exceeds the accumulator's pattern,
``project``) re-apply the pattern explicitly.

Nonzero indices (``GETNONZEROS``, ``ADDNONZEROS``, ``SETNONZEROS``, input and
output segments) refer to the column-major ordering of a pattern's nonzeros;
they are translated at construction to (row, column) positions in the dense
arrays, and to plain basic slices whenever they describe a rectangular
(strided) block, so that the common cases run as views or slice assignments.

Aliasing
--------
CasADi reuses work slots, and many numpy translations (transpose, reshape,
slicing) return views.  The compiler therefore tracks, for every value, which
underlying buffers it may share memory with, and only writes in place into
buffers that the evaluator allocated itself during the call and that no live
value (including returned outputs) still refers to.  Input arrays and
constants are never written.

Functions that are not ``MXFunction`` (e.g. ``SXFunction``) and graphs with
unsupported operations are served by :class:`CasadiFunction`, a thin wrapper
with the same numpy-in/numpy-out interface; :func:`numpy_or_casadi` picks
the right one.
"""

from __future__ import annotations

import math
import os

import casadi as ca
import numpy as np

__all__ = ["UnsupportedOperation", "tanh_kernel"]

_OP_NAMES: dict[int, str] = {}
for _name in sorted(dir(ca)):
    if _name.startswith("OP_"):
        _OP_NAMES.setdefault(getattr(ca, _name), _name)
del _name

_NEVER = -1
_FOREVER = 1 << 62

# Elementwise operations.  Each entry gives the numpy callable and whether it
# is a ufunc that accepts ``out=`` (needed for in-place evaluation).  CasADi
# guarantees that a unary op with f(0) != 0 is applied to a densified
# argument, and that matrix-matrix binary ops see operands with the result's
# sparsity; the structural-zero invariant is re-checked numerically at
# construction (see ``_needs_mask``) rather than trusted.
_UNARY_UFUNCS = {
    ca.OP_NEG: "negative",
    ca.OP_EXP: "exp",
    ca.OP_LOG: "log",
    ca.OP_SQRT: "sqrt",
    ca.OP_SQ: "square",
    ca.OP_SIN: "sin",
    ca.OP_COS: "cos",
    ca.OP_TAN: "tan",
    ca.OP_ASIN: "arcsin",
    ca.OP_ACOS: "arccos",
    ca.OP_ATAN: "arctan",
    ca.OP_FLOOR: "floor",
    ca.OP_CEIL: "ceil",
    ca.OP_FABS: "absolute",
    ca.OP_SIGN: "sign",
    ca.OP_SINH: "sinh",
    ca.OP_COSH: "cosh",
    ca.OP_TANH: "tanh",
    ca.OP_ASINH: "arcsinh",
    ca.OP_ACOSH: "arccosh",
    ca.OP_ATANH: "arctanh",
    ca.OP_INV: "reciprocal",
    ca.OP_LOG1P: "log1p",
    ca.OP_EXPM1: "expm1",
}
_BINARY_UFUNCS = {
    ca.OP_ADD: "add",
    ca.OP_SUB: "subtract",
    ca.OP_MUL: "multiply",
    ca.OP_DIV: "divide",
    ca.OP_POW: "power",
    ca.OP_CONSTPOW: "power",
    ca.OP_FMIN: "fmin",
    ca.OP_FMAX: "fmax",
    ca.OP_ATAN2: "arctan2",
    ca.OP_FMOD: "fmod",
    ca.OP_COPYSIGN: "copysign",
    ca.OP_HYPOT: "hypot",
}
# Logical results are returned as bool arrays by numpy: cast to float64.
_BINARY_LOGICAL = {
    ca.OP_LT: "less",
    ca.OP_LE: "less_equal",
    ca.OP_EQ: "equal",
    ca.OP_NE: "not_equal",
    ca.OP_AND: "logical_and",
    ca.OP_OR: "logical_or",
}

try:  # scipy is a dependency of sysid_deep; the evaluator works without it
    from scipy.linalg.blas import dger as _dger
except ImportError:  # pragma: no cover
    _dger = None

# Smallest (width x batch) for which the BLAS bias update beats broadcasting.
_GER_MIN = 256
# Smallest batch for which row sums run as a BLAS matrix-vector product.
_GEMV_MIN = 64
# Smallest array whose scalar multiples are deferred (see _Compiler._scale_chain).
_SCALE_MIN = 1024
# Largest array whose known-zero entries are tracked at compile time (_setnz).
_TRACK_ZEROS_MAX = 1 << 20

_erf_obj = np.frompyfunc(math.erf, 1, 1)
_remainder_obj = np.frompyfunc(math.remainder, 2, 1)


# -- tanh kernels ---------------------------------------------------------------
# numpy's float64 tanh is vectorised only for some targets: measured on one
# Xeon with numpy 2.4.6 for a 25 x 1600 block (the targets forced with
# NPY_DISABLE_CPU_FEATURES), numpy's tanh takes 56 us on X86_V4 (AVX-512),
# 351 us on X86_V3 (AVX2) and 629 us on the baseline; the exp form below
# 79, 173 and 170 us (docs/performance.md).
def _tanh_exp(x, out=None):
    """``tanh(x) = 1 - 2 / (exp(2 x) + 1)`` in five vectorised passes.

    The absolute error is within 2 ulp of 1 (the scale of tanh's range) for
    every x; near 0 the relative error is larger than np.tanh's, which adds
    nothing to a network's products of activations of size one.
    ``exp`` overflows to inf for x > 354, giving exactly 1 (callers run under
    ``np.errstate(all="ignore")``); tanh(0) is exactly 0, NaN stays NaN.
    """
    out = np.multiply(x, 2.0, out=out)
    np.exp(out, out=out)
    np.add(out, 1.0, out=out)
    np.divide(2.0, out, out=out)
    return np.subtract(1.0, out, out=out)


_TANH_KERNELS = {"numpy": np.tanh, "exp": _tanh_exp}
_tanh_choice = None


def _numpy_tanh_target():
    """numpy's dispatch target for float64 tanh on this CPU, or None if unknown."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # pragma: no cover - numpy < 2
        return None
    info = getattr(umath, "__cpu_targets_info__", None) or {}
    return info.get("tanh", {}).get("dd", {}).get("current")


def tanh_kernel(name=None):
    """The tanh kernel compiled into new :class:`NumpyFunction` objects.

    Parameters
    ----------
    name : {"numpy", "exp"}, optional
        Select a kernel for functions compiled from now on (for tests and
        benchmarks); None keeps the current choice.

    Returns
    -------
    str
        The kernel in use. By default ``"numpy"`` (``np.tanh``) where numpy
        runs float64 tanh with AVX-512, ``"exp"`` (``1 - 2 / (exp(2x) + 1)``
        on numpy's vectorised exp) elsewhere; the environment variable
        ``SYSID_DEEP_TANH`` overrides the default.

    Raises
    ------
    ValueError
        ``name`` is not a known kernel.
    """
    global _tanh_choice
    if name is not None:
        if name not in _TANH_KERNELS:
            raise ValueError(f"name must be one of {sorted(_TANH_KERNELS)}, got {name!r}")
        _tanh_choice = name
    if _tanh_choice is None:
        env = os.environ.get("SYSID_DEEP_TANH", "")
        if env in _TANH_KERNELS:
            _tanh_choice = env
        else:
            target = _numpy_tanh_target() or ""
            _tanh_choice = "numpy" if ("AVX512" in target or "X86_V4" in target) else "exp"
    return _tanh_choice


def _erf(x):
    # numpy has no erf; math.erf is the C library's, i.e. what CasADi uses.
    return _erf_obj(x).astype(np.float64)


def _remainder(x, y):
    # C remainder (round-half-even quotient) differs from np.remainder.
    return _remainder_obj(x, y).astype(np.float64)


def _dot(a, b):
    """Inner product of two equally shaped 2-D arrays, as a (1, 1) array."""
    # np.vdot flattens in C order; transposing two F-ordered operands lets it
    # run without copies on the common column-major layouts.
    if a.flags.f_contiguous and b.flags.f_contiguous:
        return np.array([[np.vdot(a.T, b.T)]])
    return np.array([[np.vdot(a, b)]])


def _bilin(A, x, y):
    return _dot(x, A @ y)


def _repsum(x, r, c, n):
    """Sum of ``n`` horizontal blocks of width ``c`` of the (r, n*c) array x."""
    if x.flags.f_contiguous:
        return x.reshape((r, c, n), order="F").sum(axis=2)
    return x.reshape((r, n, c)).sum(axis=1)


def _logsumexp(x):
    m = x.max() if x.size else 0.0
    if not np.isfinite(m):
        return np.array([[np.log(np.exp(x).sum())]])
    return np.array([[m + np.log(np.exp(x - m).sum())]])


def _scalar(v):
    return np.array([[v]], dtype=np.float64)


# dense constants with more entries than this are copied by CasADi into numpy memory
_BUFFER_MIN = 1 << 14


def _constant_value(node, v):
    """The value of a constant MX node as a C-ordered float64 array of ``v.shape``.

    ``DM.full()`` builds a Python list of every entry first (four times the array's
    memory, and seconds for the data of a long record); a large dense constant is
    instead written by a CasADi Function straight into numpy memory (column-major,
    then one reordering copy).
    """
    if not v.sp.is_dense() or v.sp.nnz() < _BUFFER_MIN:
        return np.array(ca.evalf(node).full(), dtype=np.float64).reshape(v.shape)
    flat = np.empty(v.sp.nnz())
    buf, trigger = ca.Function("constant", [], [node]).buffer()
    buf.set_res(0, memoryview(flat))
    trigger()
    return np.ascontiguousarray(flat.reshape(v.shape, order="F"))


def _convert_input(arg, shape, zero_mask, index):
    """Bring a user argument to a float64 array of ``shape``.

    Accepts scalars (broadcast, like CasADi), 1-D arrays of length
    ``numel`` (interpreted column-major, like CasADi's vec), transposed
    vectors and 2-D arrays of the exact shape.  Structural zeros of sparse
    inputs are cleared on a copy, never on the caller's array.
    """
    a = np.asarray(arg, dtype=np.float64)
    if a.shape != shape:
        n, m = shape
        if a.size == 1:
            a = np.full(shape, a.reshape(()).item())
        elif a.size == n * m and (a.ndim == 1 or (a.ndim == 2 and 1 in a.shape and 1 in shape)):
            a = a.reshape(shape, order="F")
        else:
            raise ValueError(
                f"input {index}: expected shape {shape} (or a scalar / vector of "
                f"{n * m} elements), got array of shape {a.shape}"
            )
    if zero_mask is not None:
        a = np.where(zero_mask, 0.0, a)
    return a


class UnsupportedOperation(NotImplementedError):
    """An MX instruction (or function class) the numpy evaluator cannot run.

    Parameters
    ----------
    op_name : str or None
        The CasADi ``OP_*`` name of the instruction, or None.
    message : str, optional
        The message (default: names ``op_name``).

    Attributes
    ----------
    op_name : str or None
        The CasADi ``OP_*`` name of the offending instruction, or ``None``
        when the function itself is not an ``MXFunction``.
    """

    def __init__(self, op_name, message=None):
        self.op_name = op_name
        super().__init__(message or f"operation {op_name} is not supported by NumpyFunction")


class _Value:
    """Compile-time description of one work value (SSA)."""

    __slots__ = (
        "vid", "var", "sp", "shape", "roots", "zero", "last_read", "lazy_n", "uniform",
        "scale", "scale_general", "const", "known_zero",
    )

    def __init__(self, vid, var):
        self.vid = vid
        self.var = var
        self.sp = None
        self.shape = None
        self.roots = frozenset()
        self.zero = False
        self.last_read = _NEVER
        # A horizontally repeated column held compactly as its (n, 1) column;
        # lazy_n is the repeat count, 0 once materialised.
        self.lazy_n = 0
        # For a dense constant whose entries are all equal: the name of that
        # value as a float64 scalar, so elementwise ops can use it unbroadcast.
        self.uniform = None
        # A scalar multiple of another array, not yet multiplied out: the value
        # is ``scale * var``, ``scale`` naming a run-time float.  scale_general
        # is False while the factor is a product of exact ones (2, -1).
        self.scale = None
        self.scale_general = False
        # The numpy array of a constant (OP_CONST) value, else None.
        self.const = None
        # Boolean array, True where the entry is known to be exactly 0.0 at run
        # time (arrays assembled from blocks by SET/ADDNONZEROS), else None.
        self.known_zero = None


def _positions(sp):
    """(rows, cols) int arrays of the nonzeros of ``sp`` in nonzero order."""
    n, m = sp.shape
    if sp.is_dense():
        return np.tile(np.arange(n, dtype=np.intp), m), np.repeat(np.arange(m, dtype=np.intp), n)
    r, c = sp.get_triplet()
    return np.asarray(r, dtype=np.intp), np.asarray(c, dtype=np.intp)


def _zero_mask(sp):
    """Boolean array that is True at the structural zeros of ``sp``."""
    mask = np.ones(sp.shape, dtype=bool)
    r, c = _positions(sp)
    mask[r, c] = False
    return mask


def _pattern(sp):
    """Boolean array that is True at the nonzeros of ``sp``."""
    return ~_zero_mask(sp)


def _arith(idx):
    """Step of the arithmetic progression ``idx`` (positive), else None."""
    if len(idx) == 1:
        return 1
    d = np.diff(idx)
    step = int(d[0])
    if step <= 0 or not np.all(d == step):
        return None
    return step


def _fmt_slice(start, count, step, dim):
    if start == 0 and count == dim and step == 1:
        return ":"
    stop = start + (count - 1) * step + 1
    return f"{start}:{stop}" if step == 1 else f"{start}:{stop}:{step}"


def _block(R, C, src_shape):
    """Describe positions (R, C) as a rectangular strided block, if they are.

    The positions must enumerate the block in column-major order.  Returns
    ``(row_slice_text, col_slice_text, bp, bq, whole)`` or None.
    """
    K = len(R)
    if K == 0:
        return None
    other = np.nonzero(C != C[0])[0]
    bp = int(other[0]) if len(other) else K
    if K % bp:
        return None
    bq = K // bp
    Rm = R.reshape(bq, bp)
    Cm = C.reshape(bq, bp)
    if not (np.all(Rm == Rm[0]) and np.all(Cm == Cm[:, :1])):
        return None
    rows, cols = Rm[0], Cm[:, 0]
    sr, sc = _arith(rows), _arith(cols)
    if sr is None or sc is None:
        return None
    rs = _fmt_slice(int(rows[0]), bp, sr, src_shape[0])
    cs = _fmt_slice(int(cols[0]), bq, sc, src_shape[1])
    return rs, cs, bp, bq, (rs == ":" and cs == ":")


class _Compiler:
    """Translate the algorithm of an MXFunction into Python source."""

    def __init__(self, f, check, max_dense, callable_for, bound=None):
        self.f = f
        # inputs fixed at compile time (index -> read-only float64 array): constants of
        # the generated code, not arguments
        self.bound = dict(bound or {})
        self.check = check
        self.max_dense = max_dense
        # numpy-in/numpy-out callable of a function called inside the graph (the
        # runtime's choice of NumpyFunction or CasadiFunction)
        self.callable_for = callable_for
        self.lines = []
        self.env = {"np": np, "_ndarray": np.ndarray, "_f64": np.float64}
        self.values = []
        self.n_roots = 0
        self.external = set()
        self.root_members = {}
        self._const_cache = {}
        self.used_ops = set()

    # -- bookkeeping -------------------------------------------------------
    def emit(self, line):
        self.lines.append("    " + line)

    def const(self, obj, prefix="_c"):
        """Bind ``obj`` to a fresh global name of the generated code."""
        name = f"{prefix}{len(self.env)}"
        self.env[name] = obj
        return name

    def ufunc(self, name):
        key = "_u_" + name
        self.env[key] = _TANH_KERNELS[tanh_kernel()] if name == "tanh" else getattr(np, name)
        return key

    def new_root(self, external=False):
        r = self.n_roots
        self.n_roots += 1
        if external:
            self.external.add(r)
        self.root_members[r] = []
        return r

    def set_roots(self, v, roots):
        v.roots = frozenset(roots)
        for r in v.roots:
            self.root_members[r].append(v.vid)

    def fresh(self, v):
        self.set_roots(v, [self.new_root()])

    def alias(self, v, *srcs):
        roots = set()
        for s in srcs:
            roots |= s.roots
        self.set_roots(v, roots)

    def can_inplace(self, k, v, shape):
        """True if value ``v`` may be overwritten by instruction ``k``."""
        if v.lazy_n or v.shape != shape or not v.roots or (v.roots & self.external):
            return False
        for r in v.roots:
            for w in self.root_members[r]:
                if self.values[w].last_read > k:
                    return False
        return True

    def set_sparsity(self, v, sp):
        v.sp = sp
        v.shape = (sp.size1(), sp.size2())
        if not sp.is_dense() and v.shape[0] * v.shape[1] > self.max_dense:
            raise UnsupportedOperation(
                None,
                f"sparse node of shape {v.shape} is too large for the dense "
                f"representation (max_dense={self.max_dense})",
            )

    def mask_line(self, var, sp):
        if not sp.is_dense():
            self.emit(f"{var}[{self.const(_zero_mask(sp), '_z')}] = 0.0")

    # -- main --------------------------------------------------------------
    def compile(self):
        """Translate the Function: returns ``(run, source)``, the callable and its code."""
        recs = self._records()
        self._plan_io(recs)
        self._prologue()
        for rec in recs:
            self._translate(rec)
        self.env["_check"] = _check_value
        self.emit("return (" + "".join(f"o{i}, " for i in range(self.f.n_out())) + ")")
        source = "\n".join(self.lines) + "\n"
        code = compile(source, f"<NumpyFunction {self.f.name()}>", "exec")
        exec(code, self.env)
        return self.env["_run"], source

    def _records(self):
        """One record per instruction, ``(k, op, ins, outs, in_values, out_values)``.

        Walking the instructions once first gives every value its last reader, which
        decides later whether an instruction may overwrite it.
        """
        f = self.f
        recs = []
        slot_val = {}
        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            ins = list(f.instruction_input(k))
            outs = list(f.instruction_output(k))
            if op == ca.OP_INPUT:
                in_v = []
            else:
                in_v = [self.values[slot_val[s]] if s >= 0 else None for s in ins]
            for v in in_v:
                if v is not None:
                    v.last_read = max(v.last_read, _FOREVER if op == ca.OP_OUTPUT else k)
            out_v = []
            if op != ca.OP_OUTPUT:
                for s in outs:
                    if s < 0:
                        out_v.append(None)
                        continue
                    v = _Value(len(self.values), f"w{s}")
                    self.values.append(v)
                    slot_val[s] = v.vid
                    out_v.append(v)
            recs.append((k, op, ins, outs, in_v, out_v))
        return recs

    def _plan_io(self, recs):
        """Shapes and masks of the inputs and outputs; which outputs are returned as is."""
        f = self.f
        n_in, n_out = f.n_in(), f.n_out()
        self.in_shapes = [(f.size1_in(i), f.size2_in(i)) for i in range(n_in)]
        self.out_shapes = [(f.size1_out(i), f.size2_out(i)) for i in range(n_out)]
        self.in_masks = [
            None if f.sparsity_in(i).is_dense() else _zero_mask(f.sparsity_in(i))
            for i in range(n_in)
        ]
        self.input_roots = [self.new_root(external=True) for _ in range(n_in)]
        out_segments = {}
        for k, op, ins, outs, in_v, out_v in recs:
            if op == ca.OP_OUTPUT:
                out_segments.setdefault(outs[0], []).append(f.instruction_MX(k).info())
        # Outputs written by a single OUTPUT instruction can be returned
        # directly; segmented (or missing) ones are assembled in a new array.
        self.direct_out = set()
        for i in range(n_out):
            segs = out_segments.get(i, [])
            if len(segs) == 1 and segs[0]["offset"] == 0:
                self.direct_out.add(i)
        self.out_claimed = set()

    def _prologue(self):
        """The generated function's signature, input conversions and output buffers."""
        n_in, n_out = self.f.n_in(), self.f.n_out()
        args = ", ".join(f"a{i}" for i in range(n_in) if i not in self.bound)
        self.lines.append(f"def _run({args}):")
        for i, val in self.bound.items():
            self.env[f"a{i}"] = val
        for i in range(n_in):
            if i in self.bound:
                continue
            shape = self.in_shapes[i]
            self.env["_conv"] = _convert_input
            if self.in_masks[i] is None:
                # Fast path: a float64 array of the right shape is used as is.
                self.emit(
                    f"if a{i}.__class__ is not _ndarray or a{i}.shape != {shape} "
                    f"or a{i}.dtype != _f64: a{i} = _conv(a{i}, {shape}, None, {i})"
                )
            else:
                mask = self.const(self.in_masks[i], "_im")
                self.emit(f"a{i} = _conv(a{i}, {shape}, {mask}, {i})")
        for i in range(n_out):
            if i not in self.direct_out:
                self.emit(f"o{i} = np.zeros({self.out_shapes[i]})")

    def _translate(self, rec):
        """Emit the code of one instruction (and its check, with ``check=True``)."""
        k, op = rec[0], rec[1]
        self.used_ops.add(op)
        name = _OP_NAMES.get(op, str(op))
        if self._scale_chain(k, op, rec[4], rec[5]):
            pass
        elif op in _UNARY_UFUNCS:
            self.materialize(k, op, rec[4])
            self._unary(k, op, rec[4], rec[5])
        elif op in _BINARY_UFUNCS:
            self.materialize(k, op, rec[4])
            self._binary(k, op, rec[4], rec[5], _BINARY_UFUNCS[op])
        elif op in _BINARY_LOGICAL:
            self.materialize(k, op, rec[4])
            self._logical(k, op, rec[4], rec[5])
        else:
            # Dedicated handlers are the methods named op_<casadi op name>.
            handler = getattr(self, "op_" + name[3:].lower(), None)
            if handler is None:
                raise UnsupportedOperation(name)
            # a scattered block may keep its pending scale: _setnz folds it in
            keep = (rec[4][1],) if op in (ca.OP_ADDNONZEROS, ca.OP_SETNONZEROS) else ()
            self.materialize(k, op, rec[4], keep)
            handler(*rec)
        if self.check:
            for v in rec[5]:
                if v is not None:
                    zm = None if v.sp.is_dense() else self.const(_zero_mask(v.sp), "_z")
                    shape = (v.shape[0], 1) if v.lazy_n else v.shape
                    self.emit(f"_check({v.var}, {shape}, {zm}, {k}, {name!r})")

    # -- generic helpers -----------------------------------------------------
    def materialize(self, k, op, in_v, keep=()):
        """Expand lazy values before instruction ``k`` reads them.

        Pending scalar multiples are multiplied out (in place when nothing
        else still needs the unscaled array).  Lazily repeated columns are
        expanded unless ``op`` can broadcast them: a bias ``repmat(b, 1, N)``
        feeding an elementwise binary op with a full-size other operand is
        evaluated without allocating and filling the repeated matrix.
        """
        for v in in_v:
            if v is not None and v.scale is not None and not any(v is w for w in keep):
                self._apply_scale(k, v)
        if op in _BINARY_UFUNCS or op in _BINARY_LOGICAL:
            x, y = in_v
            if x.lazy_n and not y.lazy_n and y.shape == x.shape:
                return
            if y.lazy_n and not x.lazy_n and x.shape == y.shape:
                return
        for v in in_v:
            if v is not None and v.lazy_n:
                self.emit(f"{v.var} = np.tile({v.var}, (1, {v.lazy_n}))")
                v.lazy_n = 0
                self.fresh(v)

    def _apply_scale(self, k, v):
        """Multiply out the pending scale of ``v`` before instruction ``k``."""
        u = self.ufunc("multiply")
        others = [
            w for r in v.roots for w in self.root_members[r] if w != v.vid
        ]
        if v.roots and not (v.roots & self.external) and all(self.values[w].last_read < k for w in others):
            self.emit(f"{v.var} = {u}({v.var}, {v.scale}, out={v.var})")
        else:
            self.emit(f"{v.var} = {u}({v.var}, {v.scale})")
            self.fresh(v)
        v.scale = None
        v.scale_general = False

    def _scale_chain(self, k, op, in_v, out_v):
        """Defer ``s * X``, ``X + X`` and ``-X`` of a large array ``X``.

        The gradient of ``sumsqr(E)`` arrives as ``-(2 * (s * E))`` (three
        passes over ``E``); keeping the scalar factor aside until ``E`` is
        read by anything else does it in one.  Only one factor that is not
        exact (2 or -1) is folded, so the result is bitwise what the chain
        of operations gives (barring overflow of the folded factor).
        """
        if op == ca.OP_MUL:
            x, y = in_v
            if x.shape == (1, 1) and y.shape != (1, 1):
                s, X = x, y
            elif y.shape == (1, 1) and x.shape != (1, 1):
                s, X = y, x
            else:
                return False
            if s.lazy_n or X.lazy_n or not s.sp.is_dense() or not X.sp.is_dense():
                return False
            if X.scale_general or X.shape[0] * X.shape[1] < _SCALE_MIN:
                return False
            factor = s.uniform if s.uniform is not None else f"{s.var}[0, 0]"
            general = True
        elif op == ca.OP_TWICE or (op == ca.OP_ADD and in_v[0] is in_v[1]):
            X = in_v[0]
            if X.scale is None:
                return False
            factor, general = "2.0", False
        elif op == ca.OP_NEG:
            X = in_v[0]
            if X.scale is None:
                return False
            factor, general = "-1.0", False
        else:
            return False
        v = self.out1(k, out_v)
        if v.shape != X.shape or not v.sp.is_dense():
            return False
        name = f"_sc{v.vid}"
        self.emit(f"{name} = {factor}" if X.scale is None else f"{name} = {factor} * {X.scale}")
        if v.var != X.var:
            self.emit(f"{v.var} = {X.var}")
        self.alias(v, X)
        v.scale = name
        v.scale_general = general or X.scale_general
        return True

    def node(self, k):
        return self.f.instruction_MX(k)

    def out1(self, k, out_v):
        """The single output value of instruction k, with its sparsity set."""
        v = out_v[0]
        self.set_sparsity(v, self.node(k).sparsity())
        return v

    def gather(self, k, target, src, sR, sC, dst_sp):
        """Emit ``target = dense(dst_sp) whose nonzeros are src[sR, sC]``.

        ``sR`` may contain -1 for nonzeros that are zero (CasADi's nz=-1).
        """
        p, q = target.shape
        valid = sR >= 0
        if len(sR) == 0:
            self.emit(f"{target.var} = np.zeros({(p, q)})")
            self.fresh(target)
            return
        if dst_sp.is_dense() and valid.all():
            blk = _block(sR, sC, src.shape)
            if blk is not None:
                rs, cs, bp, bq, whole = blk
                expr = src.var if whole else f"{src.var}[{rs}, {cs}]"
                if (bp, bq) != (p, q):
                    expr += f".reshape({(p, q)}, order='F')"
                self.emit(f"{target.var} = {expr}")
                self.alias(target, src)
                return
            R2 = self.const(sR.reshape((p, q), order="F"), "_r")
            C2 = self.const(sC.reshape((p, q), order="F"), "_k")
            self.emit(f"{target.var} = {src.var}[{R2}, {C2}]")
            self.fresh(target)
            return
        dR, dC = _positions(dst_sp)
        tmp = "_t"
        self.emit(f"{tmp} = np.zeros({(p, q)})")
        if valid.any():
            a = self.const(dR[valid], "_r")
            b = self.const(dC[valid], "_k")
            c = self.const(sR[valid], "_r")
            d = self.const(sC[valid], "_k")
            self.emit(f"{tmp}[{a}, {b}] = {src.var}[{c}, {d}]")
        self.emit(f"{target.var} = {tmp}")
        self.fresh(target)

    def scatter(self, out_var, out_shape, tR, tC, y, yR, yC, add, scale=None):
        """Emit ``out[tR, tC] (+)= y[yR, yC]`` on an array the caller owns.

        tR/tC may contain -1 (skipped entries).  ``scale`` (only for an
        assignment of a dense ``y`` to a rectangular block) multiplies ``y`` by
        that run-time factor on the way.
        """
        valid = tR >= 0
        if not valid.any():
            return
        opr = "+=" if add else "="
        if valid.all() and y.sp.is_dense() and len(yR) == y.shape[0] * y.shape[1]:
            blk = _block(tR, tC, out_shape)
            if blk is not None:
                rs, cs, bp, bq, whole = blk
                rhs = y.var if (bp, bq) == y.shape else f"{y.var}.reshape({(bp, bq)}, order='F')"
                lhs = f"{out_var}[...]" if whole else f"{out_var}[{rs}, {cs}]"
                if scale is not None:
                    self.emit(f"{self.ufunc('multiply')}({rhs}, {scale}, out={lhs})")
                else:
                    self.emit(f"{lhs} {opr} {rhs}")
                return
        if scale is not None:  # pragma: no cover - _setnz only fuses rectangular blocks
            raise AssertionError("scale given for a non-rectangular scatter")
        tR, tC, yR, yC = tR[valid], tC[valid], yR[valid], yC[valid]
        flat = tR * out_shape[1] + tC
        if add:
            dup = len(np.unique(flat)) != len(flat)
        else:
            # Assignment with repeated targets: CasADi's loop keeps the last.
            _, first_rev = np.unique(flat[::-1], return_index=True)
            keep = np.sort(len(flat) - 1 - first_rev)
            tR, tC, yR, yC = tR[keep], tC[keep], yR[keep], yC[keep]
            dup = False
        a, b = self.const(tR, "_r"), self.const(tC, "_k")
        c, d = self.const(yR, "_r"), self.const(yC, "_k")
        if dup:
            self.emit(f"np.add.at({out_var}, ({a}, {b}), {y.var}[{c}, {d}])")
        else:
            self.emit(f"{out_var}[{a}, {b}] {opr} {y.var}[{c}, {d}]")

    # -- I/O -----------------------------------------------------------------
    def op_input(self, k, op, ins, outs, in_v, out_v):
        i = ins[0]
        v = self.out1(k, out_v)
        info = self.node(k).info()
        offset = info["offset"]
        full_sp = self.f.sparsity_in(i)
        if offset == 0 and v.sp == full_sp:
            self.emit(f"{v.var} = a{i}")
            self.set_roots(v, [self.input_roots[i]])
            if i in self.bound:
                # a bound input is a constant of the generated code (its transpose,
                # e.g. the data of a weight gradient, is stored contiguous once)
                v.const = self.bound[i]
            return
        src = _Value(-1, f"a{i}")
        src.sp, src.shape = full_sp, (full_sp.size1(), full_sp.size2())
        src.roots = frozenset([self.input_roots[i]])
        R, C = _positions(full_sp)
        nnz = v.sp.nnz()
        self.gather(k, v, src, R[offset : offset + nnz], C[offset : offset + nnz], v.sp)

    def op_output(self, k, op, ins, outs, in_v, out_v):
        i = outs[0]
        v = in_v[0]
        info = self.node(k).info()
        sp_out = self.f.sparsity_out(i)
        if i in self.direct_out and (
            v.sp == sp_out or (v.sp.is_dense() and sp_out.is_dense() and v.sp.nnz() == sp_out.nnz())
        ):
            # Outputs must be exclusively owned by the caller: copy anything
            # that could be an input, a constant, or another output.
            shared = v.roots & (self.external | self.out_claimed)
            expr = v.var
            if v.shape != self.out_shapes[i]:
                expr += f".reshape({self.out_shapes[i]}, order='F')"
            if shared or not v.roots:
                self.emit(f"o{i} = np.array({expr})")
            else:
                self.emit(f"o{i} = {expr}")
                self.out_claimed |= v.roots
            return
        if i in self.direct_out:
            # Same nonzeros in a different pattern: scatter into a new array.
            self.direct_out.discard(i)
            self.emit(f"o{i} = np.zeros({self.out_shapes[i]})")
        R, C = _positions(sp_out)
        nnz = v.sp.nnz()
        off = info["offset"]
        yR, yC = _positions(v.sp)
        self.scatter(f"o{i}", self.out_shapes[i], R[off : off + nnz], C[off : off + nnz], v, yR, yC, add=False)

    def op_const(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        val = _constant_value(self.node(k), v)
        val.setflags(write=False)
        v.zero = not np.any(val)
        if val.size and v.sp.is_dense() and np.all(val == val.flat[0]):
            v.uniform = self.const(np.float64(val.flat[0]), "_s")
            # a read-only view of one number: the ones of every tanh derivative are as
            # large as the layer's activations (for long records most of the constants)
            val = np.broadcast_to(np.float64(val.flat[0]), v.shape)
        v.const = val
        self.emit(f"{v.var} = {self.const(val)}")
        self.set_roots(v, [self.new_root(external=True)])

    # -- elementwise -----------------------------------------------------------
    def _needs_mask(self, fn, nargs, v, in_v):
        if v.sp.is_dense():
            return False
        if any(a.shape != v.shape or a.lazy_n for a in in_v):
            # Broadcast scalars may be inf/nan, giving nonzero at structural zeros.
            return True
        with np.errstate(all="ignore"):
            z = fn(*([np.zeros((1, 1))] * nargs))
        return not (np.asarray(z) == 0).all()

    def _unary(self, k, op, in_v, out_v):
        v = self.out1(k, out_v)
        x = in_v[0]
        name = _UNARY_UFUNCS[op]
        u = self.ufunc(name)
        if self.can_inplace(k, x, v.shape):
            self.emit(f"{v.var} = {u}({x.var}, out={x.var})")
            self.alias(v, x)
        else:
            self.emit(f"{v.var} = {u}({x.var})")
            self.fresh(v)
        if self._needs_mask(getattr(np, name), 1, v, [x]):
            self.mask_line(v.var, v.sp)

    def _binary(self, k, op, in_v, out_v, ufunc_name):
        v = self.out1(k, out_v)
        x, y = in_v
        if self._bias_ger(k, op, v, x, y):
            return
        u = self.ufunc(ufunc_name)
        xs, ys = self._operand(x, y, v), self._operand(y, x, v)
        target = None
        for cand in (x, y):
            if self.can_inplace(k, cand, v.shape):
                target = cand
                break
        if target is not None:
            self.emit(f"{v.var} = {u}({xs}, {ys}, out={target.var})")
            self.alias(v, target)
        else:
            self.emit(f"{v.var} = {u}({xs}, {ys})")
            self.fresh(v)
        if self._needs_mask(getattr(np, ufunc_name), 2, v, [x, y]):
            self.mask_line(v.var, v.sp)

    def _operand(self, x, other, v):
        """How ``x`` is spelt as an operand of an elementwise op with ``other``.

        A constant with all entries equal is passed as a scalar when ``other``
        alone has the result's shape: the same values, without streaming a
        constant matrix (e.g. the ones of ``1 - tanh(x)^2``) through memory.
        """
        if (
            x.uniform is not None
            and other.uniform is None
            and not other.lazy_n
            and other.shape == v.shape
            and other.sp.is_dense()
        ):
            return x.uniform
        return x.var

    def _bias_ger(self, k, op, v, x, y):
        """``A + repmat(b, 1, N)`` (or ``A - ...``) as a BLAS rank-1 update.

        numpy's broadcasting loop over a repeated column is about three times
        slower than a contiguous add for the (width, batch) activations of a
        network; ``dger`` adds ``alpha * ones(N) b^T`` to ``A^T`` in place at
        memory speed, with the same rounding (``a + 1.0 * b``).
        """
        if _dger is None or op not in (ca.OP_ADD, ca.OP_SUB) or not v.sp.is_dense():
            return False
        if y.lazy_n and not x.lazy_n:
            big, col, alpha = x, y, 1.0
        elif x.lazy_n and not y.lazy_n and op == ca.OP_ADD:
            big, col, alpha = y, x, 1.0
        else:
            return False
        if op == ca.OP_SUB:
            alpha = -1.0
        r, n = v.shape
        if big.shape != v.shape or not big.sp.is_dense() or r * n < _GER_MIN or n < 2:
            return False
        self.env["_dger"] = _dger
        ones = self._ones(n)
        if self.can_inplace(k, big, v.shape):
            self.emit(f"{v.var} = _dger({alpha}, {ones}, {col.var}[:, 0], a={big.var}.T, overwrite_a=1).T")
            self.alias(v, big)
        else:
            self.emit(f"_t = np.array({big.var}, order='C')")
            self.emit(f"{v.var} = _dger({alpha}, {ones}, {col.var}[:, 0], a=_t.T, overwrite_a=1).T")
            self.fresh(v)
        return True

    def _ones(self, n, col=False):
        """Name of a read-only constant vector of ``n`` ones (``(n, 1)`` if ``col``)."""
        key = ("ones", n, col)
        if key not in self._const_cache:
            val = np.ones((n, 1) if col else n)
            val.setflags(write=False)
            self._const_cache[key] = self.const(val, "_one")
        return self._const_cache[key]

    def _logical(self, k, op, in_v, out_v):
        v = self.out1(k, out_v)
        x, y = in_v
        name = _BINARY_LOGICAL[op]
        self.emit(f"{v.var} = {self.ufunc(name)}({x.var}, {y.var}).astype(_f64)")
        self.fresh(v)
        if self._needs_mask(getattr(np, name), 2, v, [x, y]):
            self.mask_line(v.var, v.sp)

    def op_twice(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        x = in_v[0]
        u = self.ufunc("add")
        if self.can_inplace(k, x, v.shape):
            self.emit(f"{v.var} = {u}({x.var}, {x.var}, out={x.var})")
            self.alias(v, x)
        else:
            self.emit(f"{v.var} = {u}({x.var}, {x.var})")
            self.fresh(v)

    def op_not(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.emit(f"{v.var} = ({in_v[0].var} == 0.0).astype(_f64)")
        self.fresh(v)
        self.mask_line(v.var, v.sp)

    def op_erf(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.env["_erf"] = _erf
        self.emit(f"{v.var} = _erf({in_v[0].var})")
        self.fresh(v)

    def op_remainder(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.env["_remainder"] = _remainder
        self.emit(f"{v.var} = _remainder({in_v[0].var}, {in_v[1].var})")
        self.fresh(v)
        self.mask_line(v.var, v.sp)

    def op_if_else_zero(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        c, x = in_v
        # A false condition yields exactly 0, so structural zeros stay zero.
        self.emit(f"{v.var} = np.where({c.var} != 0.0, {x.var}, 0.0)")
        self.fresh(v)

    def passthrough(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.emit(f"{v.var} = {in_v[0].var}")
        self.alias(v, in_v[0])

    op_assign = op_monitor = op_printme = op_lift = passthrough

    def op_assertion(self, k, op, ins, outs, in_v, out_v):
        x, cond = in_v
        # Same test as CasADi's Assertion::eval: the condition must be 1.
        err = self.const(f"assertion failed in '{self.f.name()}' (instruction {k})", "_msg")
        self.env["_AssertionFailed"] = RuntimeError
        self.emit(f"if {cond.var}[0, 0] != 1.0: raise _AssertionFailed({err})")
        self.passthrough(k, op, ins, outs, in_v, out_v)

    # -- linear algebra ------------------------------------------------------
    def op_mtimes(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        z, x, y = in_v
        prod = f"{x.var} @ {y.var}"
        if z.zero:
            self.emit(f"{v.var} = {prod}")
            self.fresh(v)
        elif self.can_inplace(k, z, v.shape):
            self.emit(f"{v.var} = {self.ufunc('add')}({z.var}, {prod}, out={z.var})")
            self.alias(v, z)
        else:
            self.emit(f"{v.var} = {z.var} + {prod}")
            self.fresh(v)
        if not v.sp.is_dense():
            # casadi_mtimes only accumulates into the nonzeros of z.
            reach = (_pattern(x.sp).astype(np.int64) @ _pattern(y.sp).astype(np.int64)) > 0
            if np.any(reach & ~_pattern(v.sp)):
                self.mask_line(v.var, v.sp)

    def op_dot(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.env["_dot"] = _dot
        self.emit(f"{v.var} = _dot({in_v[0].var}, {in_v[1].var})")
        self.fresh(v)

    def op_bilin(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.env["_bilin"] = _bilin
        A, x, y = in_v
        self.emit(f"{v.var} = _bilin({A.var}, {x.var}, {y.var})")
        self.fresh(v)

    def op_rank1(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        A, alpha, x, y = in_v
        upd = f"{alpha.var} * ({x.var} @ {y.var}.T)"
        if self.can_inplace(k, A, v.shape):
            self.emit(f"{v.var} = {self.ufunc('add')}({A.var}, {upd}, out={A.var})")
            self.alias(v, A)
        else:
            self.emit(f"{v.var} = {A.var} + {upd}")
            self.fresh(v)
        # casadi_rank1 only updates the nonzeros of A.
        self.mask_line(v.var, v.sp)

    def op_transpose(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        x = in_v[0]
        if x.const is not None and x.shape[0] > 1 and x.shape[1] > 1:
            # A transposed constant (the data in a weight gradient X^T) is
            # stored contiguous once: BLAS multiplies by it faster than by a
            # transposed view (~30% for a 400 x 50 operand).
            val = np.ascontiguousarray(x.const.T)
            val.setflags(write=False)
            v.const = val
            self.emit(f"{v.var} = {self.const(val)}")
            self.set_roots(v, [self.new_root(external=True)])
            return
        self.emit(f"{v.var} = {x.var}.T")
        self.alias(v, x)

    def op_reshape(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        x = in_v[0]
        if x.shape == v.shape:
            self.emit(f"{v.var} = {x.var}")
        else:
            self.emit(f"{v.var} = {x.var}.reshape({v.shape}, order='F')")
        self.alias(v, x)

    def op_solve(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        b, A = in_v
        tr = self.node(k).info().get("tr", False)
        self.emit(f"{v.var} = np.linalg.solve({A.var}{'.T' if tr else ''}, {b.var})")
        self.fresh(v)
        self.mask_line(v.var, v.sp)

    def op_inverse(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.emit(f"{v.var} = np.linalg.inv({in_v[0].var})")
        self.fresh(v)
        self.mask_line(v.var, v.sp)

    def op_determinant(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.env["_scalar"] = _scalar
        self.emit(f"{v.var} = _scalar(np.linalg.det({in_v[0].var}))")
        self.fresh(v)

    def op_kron(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.emit(f"{v.var} = np.kron({in_v[0].var}, {in_v[1].var})")
        self.fresh(v)

    def _reduction(self, k, out_v, expr):
        v = self.out1(k, out_v)
        self.env["_scalar"] = _scalar
        self.emit(f"{v.var} = _scalar({expr})")
        self.fresh(v)

    def op_norm2(self, k, op, ins, outs, in_v, out_v):
        x = in_v[0]
        if 1 not in x.shape:
            # CasADi itself cannot evaluate the spectral norm of an MX matrix.
            raise UnsupportedOperation("OP_NORM2", "OP_NORM2 of a non-vector is not supported")
        self.env["_dot"] = _dot
        self._reduction(k, out_v, f"np.sqrt(_dot({x.var}, {x.var})[0, 0])")

    def op_normf(self, k, op, ins, outs, in_v, out_v):
        x = in_v[0]
        self.env["_dot"] = _dot
        self._reduction(k, out_v, f"np.sqrt(_dot({x.var}, {x.var})[0, 0])")

    def op_norm1(self, k, op, ins, outs, in_v, out_v):
        self._reduction(k, out_v, f"np.abs({in_v[0].var}).sum()")

    def op_norminf(self, k, op, ins, outs, in_v, out_v):
        x = in_v[0]
        expr = f"np.abs({x.var}).max()" if x.shape[0] * x.shape[1] else "0.0"
        self._reduction(k, out_v, expr)

    def op_mmin(self, k, op, ins, outs, in_v, out_v):
        x = in_v[0]
        if x.sp.nnz() == 0:
            self._reduction(k, out_v, "0.0" if x.shape[0] * x.shape[1] else "np.inf")
        else:
            self._reduction(k, out_v, f"{x.var}.min()")

    def op_mmax(self, k, op, ins, outs, in_v, out_v):
        x = in_v[0]
        if x.sp.nnz() == 0:
            self._reduction(k, out_v, "0.0" if x.shape[0] * x.shape[1] else "-np.inf")
        else:
            self._reduction(k, out_v, f"{x.var}.max()")

    def op_logsumexp(self, k, op, ins, outs, in_v, out_v):
        x = in_v[0]
        if not x.sp.is_dense():
            raise UnsupportedOperation("OP_LOGSUMEXP", "OP_LOGSUMEXP of a sparse argument is not supported")
        v = self.out1(k, out_v)
        self.env["_logsumexp"] = _logsumexp
        self.emit(f"{v.var} = _logsumexp({x.var})")
        self.fresh(v)

    # -- repmat / concatenation / splitting -------------------------------------
    def op_horzrepmat(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        x = in_v[0]
        n = v.shape[1] // x.shape[1] if x.shape[1] else 0
        if n == 1:
            self.emit(f"{v.var} = {x.var}")
            self.alias(v, x)
            return
        if x.shape[1] == 1 and x.sp.is_dense():
            self.emit(f"{v.var} = {x.var}")
            v.lazy_n = n
            self.alias(v, x)
            return
        self.emit(f"{v.var} = np.tile({x.var}, (1, {n}))")
        self.fresh(v)

    def op_horzrepsum(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        x = in_v[0]
        r, c = v.shape
        n = x.shape[1] // c if c else 0
        if n == 1:
            self.emit(f"{v.var} = {x.var}")
            self.alias(v, x)
            return
        if c == 0 or n == 0:
            self.emit(f"{v.var} = np.zeros({v.shape})")
        elif c == 1 and n >= _GEMV_MIN:
            # row sums (bias gradients) as one gemv: about twice numpy's reduction
            self.emit(f"{v.var} = {x.var} @ {self._ones(n, col=True)}")
        elif c == 1:
            self.emit(f"{v.var} = {x.var}.sum(axis=1, keepdims=True)")
        else:
            self.env["_repsum"] = _repsum
            self.emit(f"{v.var} = _repsum({x.var}, {r}, {c}, {n})")
        self.fresh(v)

    def op_horzcat(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        parts = ", ".join(x.var for x in in_v if x.shape[1] > 0)
        if not parts:
            self.emit(f"{v.var} = np.zeros({v.shape})")
        else:
            self.emit(f"{v.var} = np.concatenate(({parts},), axis=1)")
        self.fresh(v)

    def op_vertcat(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        parts = ", ".join(x.var for x in in_v if x.shape[0] > 0)
        if not parts:
            self.emit(f"{v.var} = np.zeros({v.shape})")
        else:
            self.emit(f"{v.var} = np.concatenate(({parts},), axis=0)")
        self.fresh(v)

    def op_diagcat(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        self.emit(f"_t = np.zeros({v.shape})")
        r = c = 0
        for x in in_v:
            p, q = x.shape
            if p and q:
                self.emit(f"_t[{r}:{r + p}, {c}:{c + q}] = {x.var}")
            r += p
            c += q
        self.emit(f"{v.var} = _t")
        self.fresh(v)

    def _split(self, k, in_v, out_v, rows, cols):
        x = in_v[0]
        out_fn = self.node(k).info()["output"]
        r = c = 0
        for i, v in enumerate(out_v):
            sp = out_fn.sparsity_out(i)
            p, q = sp.size1(), sp.size2()
            if v is not None:
                self.set_sparsity(v, sp)
                rs = f"{r}:{r + p}" if rows else ":"
                cs = f"{c}:{c + q}" if cols else ":"
                self.emit(f"{v.var} = {x.var}[{rs}, {cs}]")
                self.alias(v, x)
            r += p if rows else 0
            c += q if cols else 0

    def op_horzsplit(self, k, op, ins, outs, in_v, out_v):
        self._split(k, in_v, out_v, rows=False, cols=True)

    def op_vertsplit(self, k, op, ins, outs, in_v, out_v):
        self._split(k, in_v, out_v, rows=True, cols=False)

    def op_diagsplit(self, k, op, ins, outs, in_v, out_v):
        self._split(k, in_v, out_v, rows=True, cols=True)

    # -- nonzero access --------------------------------------------------------
    def _nz(self, info):
        if "nz" in info:
            return np.asarray(info["nz"], dtype=np.intp)
        if "slice" in info:
            s = info["slice"]
            return np.arange(s["start"], s["stop"], s["step"], dtype=np.intp)
        if "inner" in info and "outer" in info:
            i, o = info["inner"], info["outer"]
            inner = np.arange(i["start"], i["stop"], i["step"], dtype=np.intp)
            outer = np.arange(o["start"], o["stop"], o["step"], dtype=np.intp)
            return (outer[:, None] + inner[None, :]).ravel()
        raise UnsupportedOperation(None, f"unrecognised nonzero index description {sorted(info)}")

    @staticmethod
    def _lookup(R, C, nz):
        """Positions of nonzeros ``nz`` (entries -1 stay -1)."""
        ok = nz >= 0
        nzc = np.where(ok, nz, 0)
        return np.where(ok, R[nzc], -1), np.where(ok, C[nzc], -1)

    def op_getnonzeros(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        x = in_v[0]
        nz = self._nz(self.node(k).info())
        if len(nz) != v.sp.nnz():
            raise UnsupportedOperation("OP_GETNONZEROS", "nonzero count mismatch")
        R, C = _positions(x.sp)
        sR, sC = self._lookup(R, C, nz)
        self.gather(k, v, x, sR, sC, v.sp)

    def _setnz(self, k, in_v, out_v, add):
        v = self.out1(k, out_v)
        x, y = in_v
        nz = self._nz(self.node(k).info())
        if len(nz) != y.sp.nnz():
            raise UnsupportedOperation("OP_SETNONZEROS", "nonzero count mismatch")
        R, C = _positions(x.sp)
        tR, tC = self._lookup(R, C, nz)
        yR, yC = _positions(y.sp)
        valid = tR >= 0
        inplace = not x.zero and self.can_inplace(k, x, v.shape)
        # Adding into entries known to be zero is assigning: gradients assembled
        # from blocks (one per horizon, say) are written once instead of zeroed
        # and accumulated, and a block's pending scale goes in with the copy.
        if add and valid.any() and v.sp.is_dense():
            flat = tR[valid] * v.shape[1] + tC[valid]
            if len(np.unique(flat)) == len(flat) and (
                x.zero or (inplace and x.known_zero is not None and x.known_zero[tR[valid], tC[valid]].all())
            ):
                add = False
        fuse = (
            y.scale is not None
            and not add
            and valid.all()
            and y.sp.is_dense()
            and len(yR) == y.shape[0] * y.shape[1]
            and _block(tR, tC, v.shape) is not None
            and not (x.zero and len(nz) == v.shape[0] * v.shape[1])
        )
        if y.scale is not None and not fuse:
            self._apply_scale(k, y)
        # Whole-array overwrite/accumulate of a known zero: just reshape y.
        if (
            x.zero
            and y.sp.is_dense()
            and x.sp.is_dense()
            and len(nz) == v.shape[0] * v.shape[1]
            and np.array_equal(nz, np.arange(len(nz)))
        ):
            expr = y.var if y.shape == v.shape else f"{y.var}.reshape({v.shape}, order='F')"
            self.emit(f"{v.var} = {expr}")
            self.alias(v, y)
            return
        track = v.sp.is_dense() and v.shape[0] * v.shape[1] <= _TRACK_ZEROS_MAX
        if x.zero:
            self.emit(f"_t = np.zeros({v.shape})")
            self.fresh(v)
            zeros = np.ones(v.shape, dtype=bool) if track else None
        elif inplace:
            self.emit(f"_t = {x.var}")
            self.alias(v, x)
            zeros = None if x.known_zero is None or not track else x.known_zero.copy()
        else:
            self.emit(f"_t = {x.var}.copy()")
            self.fresh(v)
            zeros = None if x.known_zero is None or not track else x.known_zero.copy()
        self.scatter("_t", v.shape, tR, tC, y, yR, yC, add, scale=y.scale if fuse else None)
        self.emit(f"{v.var} = _t")
        if zeros is not None:
            zeros[tR[valid], tC[valid]] = False
        v.known_zero = zeros

    def op_addnonzeros(self, k, op, ins, outs, in_v, out_v):
        self._setnz(k, in_v, out_v, add=True)

    def op_setnonzeros(self, k, op, ins, outs, in_v, out_v):
        self._setnz(k, in_v, out_v, add=False)

    def op_project(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        x = in_v[0]
        if not np.any(_pattern(x.sp) & ~_pattern(v.sp)):
            self.emit(f"{v.var} = {x.var}")
            self.alias(v, x)
            return
        m = self.const(_zero_mask(v.sp), "_z")
        self.emit(f"{v.var} = np.where({m}, 0.0, {x.var})")
        self.fresh(v)

    def op_sparsity_cast(self, k, op, ins, outs, in_v, out_v):
        v = self.out1(k, out_v)
        x = in_v[0]
        R, C = _positions(x.sp)
        self.gather(k, v, x, R, C, v.sp)

    # -- function calls ----------------------------------------------------------
    def op_call(self, k, op, ins, outs, in_v, out_v):
        fn = self.node(k).which_function()
        callee = self.callable_for(fn, self.check, self.max_dense)
        name = self.const(callee, "_fn")
        args = []
        for i, x in enumerate(in_v):
            if x is None:
                args.append(f"np.zeros({(fn.size1_in(i), fn.size2_in(i))})")
            else:
                args.append(x.var)
        targets = []
        for i, v in enumerate(out_v):
            if v is None:
                targets.append("_")
            else:
                self.set_sparsity(v, fn.sparsity_out(i))
                targets.append(v.var)
                self.fresh(v)
        self.emit(f"{', '.join(targets)}, = {name}({', '.join(args)})")


def _check_value(a, shape, zero_mask, k, name):
    """Debug check of the value invariants after instruction ``k``."""
    if not isinstance(a, np.ndarray) or a.dtype != np.float64 or a.shape != shape:
        raise AssertionError(
            f"instruction {k} ({name}): got {type(a).__name__} "
            f"{getattr(a, 'dtype', '')} {getattr(a, 'shape', '')}, expected float64 {shape}"
        )
    if zero_mask is not None and np.any(a[zero_mask] != 0):
        raise AssertionError(f"instruction {k} ({name}): nonzero value at a structural zero")
