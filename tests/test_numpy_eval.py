"""Tests of the numpy evaluator of CasADi MX Functions (``sysid_deep.numpy_eval``)."""

import casadi as ca
import numpy as np
import pytest

from sysid_deep.numpy_eval import (
    CasadiFunction,
    NumpyFunction,
    UnsupportedOperation,
    numpy_or_casadi,
    supports,
)

RTOL = 1e-12


# ---------------------------------------------------------------------------
# Graph builders.  Each returns (casadi.Function, make_args(rng) -> list).
# ---------------------------------------------------------------------------


def _randn_args(f, scale=1.0):
    def make(rng):
        return [scale * rng.standard_normal(f.size_in(i)) for i in range(f.n_in())]

    return make


def _mlp(p, X, sizes, act=ca.tanh, linear_layers=()):
    """MLP whose weights are reshaped slices of the flat parameter vector p."""
    h, k = X, 0
    n = X.size2()
    for j, (i, o) in enumerate(zip(sizes[:-1], sizes[1:])):
        W = ca.reshape(p[k : k + o * i], o, i)
        k += o * i
        b = p[k : k + o]
        k += o
        h = ca.mtimes(W, h) + ca.repmat(b, 1, n)
        if j != len(sizes) - 2 and j not in linear_layers:
            h = act(h)
    return h, k


def _n_params(sizes):
    return sum(o * i + o for i, o in zip(sizes[:-1], sizes[1:]))


def g_mlp_loss_grad():
    sizes = [5, 7, 3]
    X = ca.MX.sym("X", 5, 30)
    T = ca.MX.sym("T", 3, 30)
    p = ca.MX.sym("p", _n_params(sizes))
    Y, _ = _mlp(p, X, sizes)
    loss = ca.log(ca.sumsqr(Y - T) / (3 * 30))
    f = ca.Function("mlp_loss_grad", [X, T, p], [loss, ca.gradient(loss, p)])
    return f, _randn_args(f)


def g_autoencoder():
    sizes = [6, 5, 3, 2, 3, 5, 6]
    X = ca.MX.sym("X", 6, 25)
    p = ca.MX.sym("p", _n_params(sizes))
    Y, _ = _mlp(p, X, sizes, linear_layers=(2,))
    loss = ca.log(ca.sumsqr(Y - X) / X.numel())
    g = ca.gradient(loss, p)
    f = ca.Function("autoencoder", [X, p], [loss, g, Y])
    return f, _randn_args(f)


def g_mlp_jacobians():
    sizes = [3, 4, 2]
    X = ca.MX.sym("X", 3, 5)
    p = ca.MX.sym("p", _n_params(sizes))
    Y, _ = _mlp(p, X, sizes)
    y = ca.vec(Y)
    f = ca.Function("mlp_jac", [X, p], [ca.jacobian(y, p), ca.jacobian(y, X), ca.jacobian(Y[:, 2], p)])
    return f, _randn_args(f)


def g_hessian_vector():
    sizes = [3, 4, 2]
    X = ca.MX.sym("X", 3, 6)
    p = ca.MX.sym("p", _n_params(sizes))
    v = ca.MX.sym("v", p.numel())
    w = ca.MX.sym("w", 2 * 6)
    Y, _ = _mlp(p, X, sizes)
    loss = ca.sumsqr(Y) / 12
    g = ca.gradient(loss, p)
    f = ca.Function(
        "hess_vec",
        [X, p, v, w],
        [ca.jtimes(g, p, v), ca.jtimes(ca.vec(Y), p, w, True), ca.jtimes(ca.vec(Y), p, v)],
    )
    return f, _randn_args(f)


def g_sparse_slicing():
    x = ca.MX.sym("x", 6, 5)
    a = x[[0, 2, 4], :]
    b = x[1:6:2, [0, 3]]
    c = x[[5, 0, 5], 1]
    d = x[:, 2].T
    e = x[2, :]
    sc = x[3, 4]
    loss = ca.sumsqr(b) + ca.sum1(c) * sc + ca.sum2(e) ** 2 + ca.sumsqr(a * a)
    f = ca.Function(
        "sparse_slicing",
        [x],
        [a, b, c, d, e, ca.gradient(loss, x), ca.jacobian(c, x), ca.jacobian(ca.vec(b), x), ca.hessian(loss, x)[0]],
    )
    return f, _randn_args(f)


def _sparse_const(rng, n, m, density):
    mask = rng.random((n, m)) < density
    vals = rng.standard_normal((n, m)) * mask
    return ca.DM(ca.sparsify(ca.DM(vals)))


def g_sparse_constants():
    rng = np.random.default_rng(123)
    S = _sparse_const(rng, 5, 5, 0.35)
    x = ca.MX.sym("x", 5, 5)
    y = ca.MX.sym("y", 5)
    Sm = ca.MX(S)
    u = ca.triu(x)
    out = [
        ca.mtimes(Sm, x),
        ca.mtimes(x.T, Sm),
        Sm * x,
        ca.mtimes(Sm, y),
        u / ca.triu(x + 3.0),  # 0/0 at structural zeros must stay 0
        ca.tril(ca.mtimes(x, x.T)),
        ca.diag(x),
        ca.sin(u) * 2.0,
        ca.exp(u),  # exp(0)=1: CasADi densifies, so must we
        ca.gradient(ca.sumsqr(ca.triu(ca.mtimes(x, Sm))) + ca.dot(y, ca.mtimes(Sm, y)), x),
        ca.jacobian(ca.mtimes(Sm, y), y),
        ca.jacobian(ca.vec(ca.tril(x)), x),
        ca.mac(x, x, ca.MX(ca.Sparsity.diag(5), 1.0)),  # accumulator pattern < product pattern
    ]
    f = ca.Function("sparse_consts", [x, y], out)
    return f, _randn_args(f)


def g_concat_split():
    x = ca.MX.sym("x", 4, 3)
    y = ca.MX.sym("y", 3)
    h = ca.horzcat(x, 2 * x[:, 0], ca.sin(x))
    v = ca.vertcat(x, y.T, ca.cos(y).T)
    hs = ca.horzsplit(h, [0, 1, 4, 7])
    vs = ca.vertsplit(v, [0, 2, 6])
    r = ca.repmat(y, 2, 3)
    dc = ca.diagcat(x, y, y.T)
    loss = ca.sumsqr(h) + ca.sumsqr(v) + ca.sumsqr(hs[1] * hs[2][:, :3]) + ca.sum1(ca.sum2(r * r)) + ca.sumsqr(dc)
    f = ca.Function(
        "concat",
        [x, y],
        [h, v, hs[0], hs[2], vs[1], r, dc, ca.diagsplit(dc, [0, 4, 7, 8], [0, 3, 4, 7])[1], ca.gradient(loss, x), ca.gradient(loss, y)],
    )
    return f, _randn_args(f)


def g_narx():
    nz, N, n, hidden = 3, 40, 4, 6
    Z = ca.MX.sym("Z", nz, N)
    sizes = [nz * n, hidden, nz]
    p = ca.MX.sym("p", _n_params(sizes))
    # Stack shifted windows: column j of Phi holds Z[:, j], ..., Z[:, j+n-1].
    Phi = ca.vertcat(*[Z[:, k : N - n + k] for k in range(n)])
    pred, _ = _mlp(p, Phi, sizes)
    err = Z[:, n:] - pred
    loss = ca.log(ca.sumsqr(err) / err.numel())
    f = ca.Function("narx", [Z, p], [loss, ca.gradient(loss, p), ca.gradient(loss, Z), pred])
    return f, _randn_args(f, 0.7)


def g_elementwise():
    x = ca.MX.sym("x", 4, 6)
    y = ca.MX.sym("y", 4, 6)
    s = ca.MX.sym("s")
    q = 1 + x**2
    t = ca.tanh(x)
    terms = [
        ca.exp(x), ca.log(q), ca.sqrt(q), ca.sin(x), ca.cos(x), ca.tan(0.5 * x),
        ca.asin(t), ca.acos(t), ca.atan(x), ca.sinh(x), ca.cosh(x), ca.asinh(x),
        ca.acosh(q), ca.atanh(0.5 * t), 1 / q, ca.fabs(x), ca.sign(x), ca.floor(x),
        ca.ceil(x), x**3, x**-2, ca.fmin(x, y), ca.fmax(x, 0.3), ca.atan2(x, y), ca.fmod(x, 0.7),
        ca.erf(x), ca.log1p(x**2), ca.expm1(x), ca.power(q, y), ca.copysign(x, y), ca.hypot(x, y),
        ca.remainder(x, 0.8), x * s, s / q, x - y, -x, x / y,
        ca.if_else(x > y, x, y * 2), ca.if_else(x <= 0.1, 1.0, q), (x >= y) + (x < 0) + (x == x) + (x != y),
        ca.logic_and(x > 0, y < 0) + ca.logic_or(x > 1, y > 1) + ca.logic_not(x > 0),
    ]
    total = 0
    for term in terms:
        total = total + ca.sum1(ca.sum2(term))
    diff = [ca.sumsqr(tm) for tm in terms if tm is not terms[17] and tm is not terms[18]]
    smooth = sum(diff[:16]) + ca.sumsqr(x * s) + ca.sumsqr(ca.power(q, y))
    f = ca.Function("elementwise", [x, y, s], terms + [total, ca.gradient(smooth, x), ca.gradient(smooth, y), ca.gradient(smooth, s)])
    return f, _randn_args(f)


def g_reductions():
    x = ca.MX.sym("x", 5)
    A = ca.MX.sym("A", 4, 4)
    M = ca.MX.sym("M", 3, 6)
    Ad = A + 4 * ca.DM.eye(4)  # well conditioned
    out = [
        ca.norm_1(x), ca.norm_2(x), ca.norm_fro(M), ca.norm_inf(x), ca.mmin(M), ca.mmax(M),
        ca.sum1(M), ca.sum2(M), ca.dot(M, M), ca.bilin(A, x[:4], x[1:]), ca.trace(A), ca.logsumexp(x),
        ca.det(Ad), ca.inv(Ad), ca.solve(Ad, x[:4]), ca.kron(A[:2, :2], M), ca.norm_1(M),
        ca.repsum(M, 1, 3), ca.mtimes(M.T, M), ca.reshape(M.T, 2, 9),
    ]
    loss = ca.sumsqr(ca.solve(Ad, x[:4])) + ca.det(Ad) + ca.norm_2(x) + ca.bilin(A, x[:4], x[1:]) + ca.logsumexp(x)
    out += [ca.gradient(loss, x), ca.gradient(loss, A), ca.gradient(ca.norm_fro(M) + ca.mmax(M) + ca.norm_inf(x), M)]
    f = ca.Function("reductions", [x, A, M], out)
    return f, _randn_args(f)


def g_calls():
    a = ca.MX.sym("a", 3)
    B = ca.MX.sym("B", 2, 2)
    g = ca.Function("g", [a, B], [ca.sin(a) * B[0, 1], ca.mtimes(B, B), ca.sumsqr(a)])
    sa = ca.SX.sym("sa", 3)
    gs = ca.Function("gs", [sa], [ca.exp(sa) * sa[0]])
    x = ca.MX.sym("x", 3)
    Y = ca.MX.sym("Y", 2, 2)
    X = ca.MX.sym("X", 3, 4)
    r = g(x, Y)
    m = g.map(4)(X, ca.repmat(Y, 1, 4))
    e = gs(x)
    loss = ca.sumsqr(m[0]) + r[2] + ca.sumsqr(e) + ca.sumsqr(m[1])
    f = ca.Function("calls", [x, Y, X], [r[0], r[1], m[0], m[1], m[2], e, ca.gradient(loss, X), ca.gradient(loss, x), ca.gradient(loss, Y)])
    return f, _randn_args(f)


def g_segments():
    a = ca.MX.sym("a", 2)
    b = ca.MX.sym("b", 3)
    x = ca.MX.sym("x", 2, 2)
    y = ca.MX.sym("y", 3)
    ab = ca.vertcat(a, b)
    f = ca.Function(
        "segments",
        [ab, x, y],
        [ca.vertcat(ca.sin(a), b), ca.diagcat(x, y), ca.horzcat(x, 2 * x), ca.vertcat(x, 2 * x), a * b[0], ca.gradient(ca.sumsqr(ab * ab), ab)],
    )
    return f, _randn_args(f)


def g_sparse_input():
    S = ca.MX.sym("S", ca.Sparsity.lower(4))
    v = ca.MX.sym("v", ca.Sparsity.triplet(5, 1, [0, 3], [0, 0]))
    f = ca.Function(
        "sparse_input",
        [S, v],
        [ca.mtimes(S, S), ca.sum1(S), S, v, ca.gradient(ca.sumsqr(ca.mtimes(S, S.T)) + ca.sumsqr(v) * S[1, 0], S), ca.sin(S)],
    )
    return f, _randn_args(f)


def g_identity_and_constants():
    x = ca.MX.sym("x", 3, 2)
    y = ca.MX.sym("y", 2)
    f = ca.Function("ident", [x, y], [x, y, ca.DM([[1.0, 2.0], [3.0, 4.0]]), x, ca.reshape(x, 2, 3), x.T, ca.MX.zeros(2, 2)])
    return f, _randn_args(f)


def g_misc_nodes():
    x = ca.MX.sym("x", 3, 2)
    A = ca.MX.sym("A", 3, 3)
    c = ca.sparsity_cast(ca.triu(A) * 2, ca.Sparsity.lower(3))
    e = [
        ca.sin(c) + c,
        ca.mtimes(ca.sparsity_cast(x * 2, ca.Sparsity.dense(2, 3)), A),
        x.attachAssert(ca.mmin(x) > 0, "x must be positive") * 1.5,
        x * 2,
        ca.rank1(A, 0.5, A[:, 0], A[1, :].T),
    ]
    f = ca.Function("misc", [x, A], e + [ca.gradient(ca.sumsqr(e[0]) + ca.sumsqr(e[1]) + ca.sumsqr(e[4]), A)])

    def make(rng):
        return [np.abs(rng.standard_normal((3, 2))) + 0.1, rng.standard_normal((3, 3))]

    return f, make


GRAPHS = {
    "mlp_loss_grad": g_mlp_loss_grad,
    "autoencoder": g_autoencoder,
    "mlp_jacobians": g_mlp_jacobians,
    "hessian_vector": g_hessian_vector,
    "sparse_slicing": g_sparse_slicing,
    "sparse_constants": g_sparse_constants,
    "concat_split": g_concat_split,
    "narx": g_narx,
    "elementwise": g_elementwise,
    "reductions": g_reductions,
    "calls": g_calls,
    "segments": g_segments,
    "sparse_input": g_sparse_input,
    "identity_and_constants": g_identity_and_constants,
    "misc_nodes": g_misc_nodes,
}


def _reference(f, args):
    return [np.array(r.full()) for r in f.call([ca.DM(a) for a in args])]


def _assert_close(out, ref, rtol=RTOL, label=""):
    assert len(out) == len(ref)
    for i, (o, r) in enumerate(zip(out, ref)):
        assert isinstance(o, np.ndarray) and o.dtype == np.float64, f"{label} output {i}"
        assert o.shape == r.shape, f"{label} output {i}: shape {o.shape} != {r.shape}"
        nan_r, nan_o = np.isnan(r), np.isnan(o)
        np.testing.assert_array_equal(nan_o, nan_r, err_msg=f"{label} output {i}: nan pattern")
        if r.size == 0 or nan_r.all():
            continue
        finite = ~nan_r
        scale = np.abs(r[finite]).max()
        err = np.abs(o[finite] - r[finite]).max()
        assert err <= rtol * max(scale, 1e-300), f"{label} output {i}: max abs error {err:.3e}, scale {scale:.3e}"


# ---------------------------------------------------------------------------
# Agreement with CasADi
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(GRAPHS))
@pytest.mark.parametrize("check", [False, True], ids=["fast", "checked"])
def test_matches_casadi(name, check):
    f, make_args = GRAPHS[name]()
    nf = NumpyFunction(f, check=check)
    assert (nf.name, nf.n_in, nf.n_out) == (f.name(), f.n_in(), f.n_out())
    rng = np.random.default_rng(2024)
    for trial in range(3):
        args = make_args(rng)
        _assert_close(nf(*args), _reference(f, args), label=f"{name}[{trial}]")


def test_graphs_cover_expected_ops():
    used = set()
    for build in GRAPHS.values():
        used |= NumpyFunction(build()[0]).ops
    expected = {
        "OP_INPUT", "OP_OUTPUT", "OP_CONST", "OP_GETNONZEROS", "OP_RESHAPE", "OP_MTIMES",
        "OP_HORZREPMAT", "OP_HORZREPSUM", "OP_ADD", "OP_SUB", "OP_MUL", "OP_DIV", "OP_TANH",
        "OP_SQ", "OP_TWICE", "OP_DOT", "OP_TRANSPOSE", "OP_ADDNONZEROS", "OP_SETNONZEROS",
        "OP_NEG", "OP_LOG", "OP_EXP", "OP_HORZCAT", "OP_VERTCAT", "OP_HORZSPLIT", "OP_VERTSPLIT",
        "OP_DIAGCAT", "OP_DIAGSPLIT", "OP_PROJECT", "OP_CALL", "OP_BILIN", "OP_RANK1", "OP_SOLVE",
        "OP_DETERMINANT", "OP_INV", "OP_POW", "OP_CONSTPOW", "OP_SQRT", "OP_IF_ELSE_ZERO",
        "OP_NORM1", "OP_NORMF", "OP_NORMINF", "OP_MMIN", "OP_MMAX", "OP_LOGSUMEXP", "OP_KRON",
        "OP_SPARSITY_CAST", "OP_ASSERTION", "OP_ERF", "OP_REMAINDER", "OP_LT", "OP_LE", "OP_EQ",
        "OP_NE", "OP_AND", "OP_OR", "OP_NOT", "OP_FMIN", "OP_FMAX", "OP_ATAN2", "OP_FMOD",
        "OP_HYPOT", "OP_COPYSIGN",
    }
    assert expected <= used, sorted(expected - used)


def test_sparse_gather_scatter_against_dense_semantics():
    # Nonzero indices of sparse nodes refer to the pattern's nonzeros, not to
    # flat positions: index a sparse expression by nonzero number.
    rng = np.random.default_rng(7)
    S = _sparse_const(rng, 6, 4, 0.4)
    x = ca.MX.sym("x", 6, 4)
    s = ca.MX(S) * x  # pattern of S
    nnz = S.nnz()
    picked = s.nz[[nnz - 1, 0, 2, 2]]
    assigned = ca.MX(s)
    assigned.nz[[1, 3]] = ca.vertcat(x[0, 0], x[5, 3])
    f = ca.Function("sp", [x], [picked, s.nz[1:nnz:2], assigned, ca.gradient(ca.sumsqr(picked) + ca.sumsqr(assigned), x)])
    nf = NumpyFunction(f, check=True)
    for _ in range(3):
        X = rng.standard_normal((6, 4))
        _assert_close(nf(X), _reference(f, [X]), label="sparse nz")


def test_repeated_calls_and_output_mutation_are_isolated():
    # In-place optimisations must not leak into constants or later calls.
    for name, build in GRAPHS.items():
        f, make_args = build()
        nf = NumpyFunction(f)
        rng = np.random.default_rng(5)
        args1, args2 = make_args(rng), make_args(rng)
        first = [o.copy() for o in nf(*args1)]
        for o in nf(*args2):
            o += 1e3  # outputs are owned by the caller
        again = nf(*args1)
        for i, (a, b) in enumerate(zip(first, again)):
            np.testing.assert_array_equal(a, b, err_msg=f"{name} output {i}")


def test_outputs_do_not_alias_inputs_or_each_other():
    f, make_args = g_identity_and_constants()
    nf = NumpyFunction(f)
    args = make_args(np.random.default_rng(0))
    args = [np.asarray(a, dtype=np.float64) for a in args]
    outs = nf(*args)
    for i, o in enumerate(outs):
        for a in args:
            assert not np.shares_memory(o, a), f"output {i} aliases an input"
        for j, p in enumerate(outs[:i]):
            assert not np.shares_memory(o, p), f"outputs {j} and {i} alias"


# ---------------------------------------------------------------------------
# Inputs are never modified
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(GRAPHS))
def test_inputs_not_mutated(name):
    f, make_args = GRAPHS[name]()
    nf = NumpyFunction(f)
    rng = np.random.default_rng(11)
    for layout in ("C", "F"):
        args = [np.asarray(np.asarray(a, dtype=np.float64).reshape(f.size_in(i)), order=layout) for i, a in enumerate(make_args(rng))]
        before = [a.copy() for a in args]
        for _ in range(2):
            nf(*args)
        for i, (a, b) in enumerate(zip(args, before)):
            np.testing.assert_array_equal(a, b, err_msg=f"{name}: input {i} mutated ({layout})")
        # Any attempted write into a caller's array would raise here.
        for a in args:
            a.setflags(write=False)
        nf(*args)


def test_read_only_inputs_are_accepted():
    f, make_args = g_autoencoder()
    args = make_args(np.random.default_rng(3))
    for a in args:
        a.setflags(write=False)
    _assert_close(NumpyFunction(f)(*args), _reference(f, args))


def test_assertion_node_raises_like_casadi():
    f, make_args = g_misc_nodes()
    nf = NumpyFunction(f)
    x, A = make_args(np.random.default_rng(0))
    nf(x, A)
    with pytest.raises(RuntimeError):
        f(-x, A)
    with pytest.raises(RuntimeError, match="assertion failed"):
        nf(-x, A)


def test_monitor_and_printme_pass_through():
    x = ca.MX.sym("x", 2)
    f = ca.Function("mon", [x], [x.monitor("x") * 2 + x.printme(ca.MX(1.0))])
    assert {"OP_MONITOR", "OP_PRINTME"} <= NumpyFunction(f).ops
    np.testing.assert_array_equal(NumpyFunction(f)([1.0, 2.0])[0], [[3.0], [6.0]])


def test_inverse_node():
    # CasADi cannot evaluate inv_node numerically; compare with numpy.
    A = ca.MX.sym("A", 3, 3)
    f = ca.Function("inv", [A], [ca.inv_node(A), ca.det(A)])
    nf = NumpyFunction(f)
    assert "OP_INVERSE" in nf.ops
    M = np.random.default_rng(4).standard_normal((3, 3)) + 3 * np.eye(3)
    inv, det = nf(M)
    np.testing.assert_allclose(inv, np.linalg.inv(M), rtol=1e-13)
    np.testing.assert_allclose(det[0, 0], np.linalg.det(M), rtol=1e-13)


# ---------------------------------------------------------------------------
# Input conventions
# ---------------------------------------------------------------------------


def test_input_conventions():
    x = ca.MX.sym("x", 3)
    M = ca.MX.sym("M", 2, 3)
    s = ca.MX.sym("s")
    f = ca.Function("conv", [x, M, s], [ca.mtimes(M, x) * s, M])
    nf = NumpyFunction(f)
    xv = np.array([1.0, 2.0, 3.0])
    Mm = np.arange(6.0).reshape(2, 3)
    ref = _reference(f, [xv, Mm, 2.0])
    _assert_close(nf(xv, Mm, 2.0), ref)  # 1-D vector, 2-D matrix, Python scalar
    _assert_close(nf(xv.reshape(3, 1), Mm, np.array([[2.0]])), ref)
    _assert_close(nf(xv.reshape(1, 3), Mm, np.array(2.0)), ref)  # transposed vector
    _assert_close(nf([1, 2, 3], Mm.ravel(order="F"), 2), ref)  # lists, ints, column-major vec
    _assert_close(nf(xv, 1.5, 2.0), _reference(f, [xv, np.full((2, 3), 1.5), 2.0]))  # scalar broadcast
    with pytest.raises(ValueError):
        nf(xv, Mm.T, 2.0)
    with pytest.raises(TypeError):
        nf(xv, Mm)
    out = nf(xv, Mm, 2.0)
    assert isinstance(out, tuple) and [o.shape for o in out] == [(2, 1), (2, 3)]


# ---------------------------------------------------------------------------
# Unsupported operations and the CasADi fallback
# ---------------------------------------------------------------------------


def _erfinv_function():
    x = ca.MX.sym("x", 3, 2)
    return ca.Function("with_erfinv", [x], [ca.erfinv(ca.tanh(x)) * 2, ca.sumsqr(x)])


def test_unsupported_op_raises_with_op_name():
    f = _erfinv_function()
    with pytest.raises(UnsupportedOperation, match="OP_ERFINV") as info:
        NumpyFunction(f)
    assert info.value.op_name == "OP_ERFINV"
    assert isinstance(info.value, NotImplementedError)
    assert not supports(f) and not NumpyFunction.supports(f)


def test_numpy_or_casadi_falls_back():
    f = _erfinv_function()
    ev = numpy_or_casadi(f)
    assert isinstance(ev, CasadiFunction)
    assert (ev.name, ev.n_in, ev.n_out) == (f.name(), 1, 2)
    X = np.random.default_rng(1).standard_normal((3, 2))
    out = ev(X)
    ref = _reference(f, [X])
    assert [o.shape for o in out] == [(3, 2), (1, 1)]
    for o, r in zip(out, ref):
        np.testing.assert_array_equal(o, r)
    _assert_close(ev(X.ravel(order="F")), ref)


def test_numpy_or_casadi_picks_numpy_when_supported():
    f, make_args = g_mlp_loss_grad()
    ev = numpy_or_casadi(f)
    assert isinstance(ev, NumpyFunction) and supports(f)
    args = make_args(np.random.default_rng(0))
    _assert_close(ev(*args), _reference(f, args))


def test_sx_function_uses_wrapper():
    x = ca.SX.sym("x", 2, 2)
    f = ca.Function("sx", [x], [ca.sin(x) @ x, ca.sum1(x)])
    with pytest.raises(UnsupportedOperation):
        NumpyFunction(f)
    ev = numpy_or_casadi(f)
    assert isinstance(ev, CasadiFunction)
    X = np.array([[1.0, 2.0], [3.0, 4.0]])
    for o, r in zip(ev(X), _reference(f, [X])):
        np.testing.assert_array_equal(o, r)


def test_sparse_input_wrapper_matches_numpy():
    f, make_args = g_sparse_input()
    args = make_args(np.random.default_rng(9))
    _assert_close(CasadiFunction(f)(*args), NumpyFunction(f)(*args))


# ---------------------------------------------------------------------------
# Random graphs: stress slot reuse, views and in-place evaluation
# ---------------------------------------------------------------------------


def _random_graph(seed):
    rng = np.random.default_rng(seed)
    syms = [ca.MX.sym("A", 4, 3), ca.MX.sym("B", 3, 4), ca.MX.sym("v", 4), ca.MX.sym("s")]
    pool = list(syms)

    def pick(pred=lambda e: True):
        cands = [e for e in pool if pred(e)]
        return cands[rng.integers(len(cands))] if cands else None

    for _ in range(40):
        kind = rng.integers(14)
        a = pick()
        if kind == 0:
            e = [ca.tanh, ca.sin, lambda z: ca.exp(0.1 * z), lambda z: -z, lambda z: z * z][rng.integers(5)](a)
        elif kind == 1:
            b = pick(lambda e: e.shape == a.shape or e.numel() == 1)
            e = [lambda p, q: p + q, lambda p, q: p - q, lambda p, q: p * q, lambda p, q: p / (1 + q * q)][rng.integers(4)](a, b)
        elif kind == 2:
            b = pick(lambda e: e.size1() == a.size2())
            e = ca.mtimes(a, b) if b is not None else a.T
        elif kind == 3:
            e = a.T
        elif kind == 4:
            n = a.numel()
            divs = [d for d in range(1, n + 1) if n % d == 0]
            d = divs[rng.integers(len(divs))]
            e = ca.reshape(a, d, n // d)
        elif kind == 5:
            r0 = int(rng.integers(a.size1()))
            c0 = int(rng.integers(a.size2()))
            e = a[r0:, c0:]
        elif kind == 6:
            if not a.nnz():
                continue
            # Nonzero indexing: on sparse nodes, nz k is the k-th stored entry.
            idx = [int(i) for i in rng.integers(a.nnz(), size=int(rng.integers(1, 5)))]
            e = a.nz[idx]
        elif kind == 7:
            b = pick(lambda e: e.size1() == a.size1())
            e = ca.horzcat(a, b)
        elif kind == 8:
            b = pick(lambda e: e.size2() == a.size2())
            e = ca.vertcat(b, a)
        elif kind == 9:
            col = pick(lambda e: e.size2() == 1)
            e = ca.repmat(col, 1, int(rng.integers(1, 4)))
        elif kind == 10:
            e = [ca.sum1, ca.sum2, ca.sumsqr][rng.integers(3)](a)
        elif kind == 11:
            e = ca.MX(a)
            i = int(rng.integers(a.nnz())) if a.nnz() else 0
            if a.nnz():
                e.nz[i] = pick(lambda z: z.numel() == 1 and z.nnz() == 1)
        elif kind == 12:
            # Sparse operands: elementwise product with a sparse constant.
            e = a * ca.MX(_sparse_const(rng, a.size1(), a.size2(), 0.5))
        else:
            keep = rng.random(a.shape) < 0.6
            r, c = np.nonzero(keep.T)[::-1]
            e = ca.project(a, ca.Sparsity.triplet(a.size1(), a.size2(), r.tolist(), c.tolist()))
        pool.append(e)
    outs = [pool[int(i)] for i in rng.choice(len(pool), size=6, replace=False)]
    loss = sum(ca.sumsqr(o) for o in outs[:3])
    grads = [ca.gradient(loss, x) for x in syms]
    jac = ca.jacobian(ca.vec(outs[0]), syms[int(rng.integers(len(syms)))])
    return ca.Function(f"random{seed}", syms, outs + grads + [pool[-1], jac])


@pytest.mark.parametrize("seed", range(60))
def test_random_graphs(seed):
    f = _random_graph(seed)
    nf = NumpyFunction(f, check=True)
    fast = NumpyFunction(f)
    rng = np.random.default_rng(seed)
    args = [0.5 * rng.standard_normal(f.size_in(i)) for i in range(f.n_in())]
    before = [a.copy() for a in args]
    ref = _reference(f, args)
    _assert_close(nf(*args), ref, label=f"random{seed} checked")
    _assert_close(fast(*args), ref, label=f"random{seed}")
    for a, b in zip(args, before):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------
# tanh kernels: numpy's (vectorised only with AVX-512 on x86) and the exp form
# ---------------------------------------------------------------------------


def test_tanh_kernels_agree_to_rounding():
    """The exp form is within 2 ulp of 1 (tanh's scale) of np.tanh everywhere, and
    within a few ulp relative where no cancellation occurs (|x| > 0.55)."""
    from sysid_deep.numpy_eval.compiler import _tanh_exp

    x = np.concatenate([np.linspace(-25, 25, 200001), np.geomspace(1e-300, 1e4, 20000),
                        -np.geomspace(1e-300, 1e4, 20000), [0.0, -0.0, np.inf, -np.inf, 710.0, -710.0]])
    with np.errstate(all="ignore"):
        fast = _tanh_exp(x)
    ref = np.tanh(x)
    err = np.abs(fast - ref)
    assert err.max() <= 2 * np.spacing(1.0)
    big = np.abs(x) > 0.55
    assert np.max(err[big] / np.spacing(np.abs(ref[big]))) <= 4
    assert fast[np.abs(x) >= 20].tolist() == np.sign(x[np.abs(x) >= 20]).tolist()  # saturates exactly
    assert np.all(fast[x == 0] == 0)  # structural zeros stay zero
    with np.errstate(all="ignore"):
        assert np.isnan(_tanh_exp(np.array([np.nan]))).all()
    out = np.array(x)
    with np.errstate(all="ignore"):
        assert _tanh_exp(out, out=out) is out
    assert np.array_equal(out, fast)


@pytest.mark.parametrize("kernel", ["numpy", "exp"])
def test_network_gradient_with_either_tanh_kernel(kernel):
    """Functions compiled with either kernel agree with CasADi's own evaluation."""
    from sysid_deep.numpy_eval import compiler as _mxeval

    before = _mxeval.tanh_kernel()
    try:
        assert _mxeval.tanh_kernel(kernel) == kernel
        f, make = g_mlp_loss_grad()
        nf = NumpyFunction(f)
        assert ("_tanh_exp" in repr(nf._run.__globals__.get("_u_tanh"))) == (kernel == "exp")
        args = make(np.random.default_rng(3))
        for got, want in zip(nf(*args), f(*args)):
            np.testing.assert_allclose(got, np.asarray(want), rtol=1e-13, atol=1e-15)
    finally:
        _mxeval.tanh_kernel(before)


def test_tanh_kernel_default_follows_numpys_dispatch(monkeypatch):
    from sysid_deep.numpy_eval import compiler as _mxeval

    with pytest.raises(ValueError, match="name must be one of"):
        _mxeval.tanh_kernel("fast")
    before = _mxeval._tanh_choice
    try:
        for target, want in [("X86_V4", "numpy"), ("AVX512_SKX", "numpy"), ("X86_V3", "exp"),
                             ("baseline(X86_V2)", "exp"), (None, "exp")]:
            monkeypatch.setattr(_mxeval, "_numpy_tanh_target", lambda t=target: t)
            monkeypatch.delenv("SYSID_DEEP_TANH", raising=False)
            _mxeval._tanh_choice = None
            assert _mxeval.tanh_kernel() == want
        monkeypatch.setenv("SYSID_DEEP_TANH", "numpy")
        _mxeval._tanh_choice = None
        assert _mxeval.tanh_kernel() == "numpy"
    finally:
        _mxeval._tanh_choice = before


def test_large_dense_constants_are_read_exactly_and_in_order():
    # above the size where CasADi writes a constant into numpy memory itself: the
    # values and their row/column order must be those of the DM
    rng = np.random.default_rng(5)
    C = rng.standard_normal((37, 601))
    x = ca.MX.sym("x", 37, 1)
    f = ca.Function("f", [x], [ca.mtimes(ca.DM(C).T, x) + ca.sum2(ca.DM(C) * x)[0]])
    xv = rng.standard_normal((37, 1))
    out = NumpyFunction(f)(xv)[0]
    # entries out of place would be off by O(1); products summed in another order by 1e-15
    np.testing.assert_allclose(out, C.T @ xv + (C * xv).sum(axis=1)[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out, np.array(f(xv)), rtol=1e-12, atol=1e-12)


def test_bound_data_gives_the_values_of_embedded_constants():
    # a weight gradient multiplies by the data's transpose: embedded as a CasADi
    # constant it is stored contiguous at compile time; bound at compilation (the
    # record of a training graph) it is too, so the two agree bit for bit; fed as an
    # argument (which may change between calls) it is the transposed view, equal to
    # rounding
    rng = np.random.default_rng(0)
    data = rng.standard_normal((5, 40))
    W = ca.MX.sym("W", 3, 5)
    D = ca.MX.sym("D", 5, 40)
    J = ca.sumsqr(ca.tanh(ca.mtimes(W, D)))
    f = ca.Function("fed", [W, D], [J, ca.gradient(J, W)])
    Jc = ca.sumsqr(ca.tanh(ca.mtimes(W, ca.DM(data))))
    w = rng.standard_normal((3, 5))
    ref = NumpyFunction(ca.Function("const", [W], [Jc, ca.gradient(Jc, W)]))(w)
    given = data.copy()
    bound = NumpyFunction(f, bound={1: given})
    assert bound.n_in == 1 and bound.shapes_in == [(3, 5)]
    for _ in range(2):
        assert all(np.array_equal(a, b) for a, b in zip(bound(w), ref))
    # the value was copied (it was writeable): changing the caller's array changes nothing
    given[:, 0] += 1.0
    assert all(np.array_equal(a, b) for a, b in zip(bound(w), ref))
    # fed as an argument: the view of whatever is passed, at every call
    fed = NumpyFunction(f)
    np.testing.assert_allclose(fed(w, data)[1], ref[1], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(fed(w, given)[1], np.array(f(w, given)[1]), rtol=1e-12, atol=1e-14)


def test_a_bound_value_is_copied_so_later_changes_do_not_reach_the_graph():
    # read-only is not unchanging: a read-only view shows every change of its
    # writeable base, and the owner of read-only data can turn writing back on; the
    # graph stores the value's transpose at compilation, so a kept array that changed
    # would make the gradient disagree with the value
    rng = np.random.default_rng(1)
    base = rng.standard_normal((5, 40))
    W, D = ca.MX.sym("W", 3, 5), ca.MX.sym("D", 5, 40)
    f = ca.Function("fed", [W, D], [ca.gradient(ca.sumsqr(ca.tanh(ca.mtimes(W, D))), W)])
    w = rng.standard_normal((3, 5))
    want = np.array(f(w, base))
    view = base.view()
    view.setflags(write=False)
    frozen = base.copy()
    frozen.setflags(write=False)
    from_view = NumpyFunction(f, bound={1: view})
    from_frozen = NumpyFunction(f, bound={1: frozen})
    base[:, 0] += 1.0  # the view changes with its base
    frozen.setflags(write=True)
    frozen *= 2.0  # the owner writes again
    np.testing.assert_allclose(from_view(w)[0], want, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(from_frozen(w)[0], want, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("bound, match", [
    ({2: np.zeros((5, 40))}, r"bound: 2 is not an input index of 'fed' \(0..1\)"),
    ({"D": np.zeros((5, 40))}, r"bound: 'D' is not an input index"),
    ({1: np.zeros((40, 5))}, r"bound: input 1 of 'fed' has shape \(5, 40\), got \(40, 5\)"),
])
def test_bad_bound_inputs_are_refused(bound, match):
    W, D = ca.MX.sym("W", 3, 5), ca.MX.sym("D", 5, 40)
    f = ca.Function("fed", [W, D], [ca.sumsqr(ca.mtimes(W, D))])
    with pytest.raises(ValueError, match=match):
        NumpyFunction(f, bound=bound)
