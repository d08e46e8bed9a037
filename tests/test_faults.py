"""Faults: non-finite costs, solver failures, Ctrl-C, divergence, damaged or interrupted
files, numerically hard data for N4SID, and reproducibility."""

import builtins
import errno
import json
import os
import re
import warnings
import zipfile
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import sysid_deep as sd
import sysid_deep.io as sdio
import sysid_deep.optimizers as opt
from sysid_deep import ConvergenceWarning, DataError, ModelFormatError, TrainingError
from sysid_deep.baselines.n4sid import N4SID
from sysid_deep.data import read_npz
from sysid_deep.optimizers import Problem, minimize

TINY_DEEP = dict(pca_components=4, hidden=(3,), narx_hidden=(3,), max_iter=3, verbose=0)


# -- hand-made problems ---------------------------------------------------------------------
def _problem(expr_of_x, n=2, cls=Problem, **kw):
    x = ca.MX.sym("x", n)
    J = expr_of_x(x)
    return cls(ca.Function("cost", [x], [J]), ca.Function("cost_grad", [x], [J, ca.gradient(J, x)]), **kw)


def nan_beyond_4(x):
    """Smooth for x0 < 4, NaN beyond (sqrt of a negative): the unconstrained minimiser of
    the quadratic part is at x0 = 5, so the optimiser walks into the NaN region."""
    return (x[0] - 5) ** 2 + (x[1] + 1) ** 2 + ca.sqrt(4 - x[0])


def rosenbrock(x):
    return (x[0] - 1) ** 2 + 10 * (x[1] - x[0] ** 2) ** 2


def _interrupt_after(k):
    """A Problem class whose cost raises KeyboardInterrupt once, on its k-th evaluation."""

    class Interrupted(Problem):
        calls = 0

        def fun_grad(self, x):
            type(self).calls += 1
            if type(self).calls == k:
                raise KeyboardInterrupt
            return super().fun_grad(x)

    return Interrupted


# -- non-finite costs -----------------------------------------------------------------------
def test_bfgs_steps_back_from_a_nan_cost_and_says_so():
    p = _problem(nan_beyond_4)
    f0 = p.fun_grad(np.zeros(2))[0]
    with pytest.warns(ConvergenceWarning, match=r"non-finite .*stepped back to the last finite iterate") as rec:
        res = minimize(p, np.zeros(2), verbose=0)
    assert rec[0].message.status == res.status == "nonfinite"
    assert res.recovered and not res.success
    assert np.all(np.isfinite(res.x)) and np.isfinite(res.fun) and res.fun < f0
    assert res.x[0] < 4  # a point where the cost is defined
    assert res.fun == p.fun_grad(res.x)[0]


def test_ipopt_backtracks_from_a_nan_cost_without_garbage(capfd):
    p = _problem(nan_beyond_4)
    f0 = p.fun_grad(np.zeros(2))[0]
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        res = minimize(p, np.zeros(2), solver="ipopt", verbose=0)
    assert np.all(np.isfinite(res.x)) and np.isfinite(res.fun) and res.fun < f0 and res.x[0] <= 4
    # a failure is reported with the solver's status, never silently
    if not res.success:
        w = [r.message for r in rec if isinstance(r.message, ConvergenceWarning)]
        assert w and w[0].status == res.status
    # CasADi's per-evaluation NaN notes are not printed at verbose=0
    assert "NaN detected" not in capfd.readouterr().err


def test_non_finite_returned_point_is_stepped_back(monkeypatch):
    """If a solver hands back a point whose cost is not finite, minimize returns the last
    iterate with a finite cost instead, flags it and warns."""
    p = _problem(nan_beyond_4)

    def bad_run(problem, x0, mon, *args):
        mon(np.array([1.0, 0.0]), problem.fun_grad(np.array([1.0, 0.0]))[0])  # one finite iterate
        return np.array([10.0, 0.0]), True, 0, "converged"

    monkeypatch.setattr(opt, "_run_bfgs", bad_run)
    with pytest.warns(ConvergenceWarning, match="stepped back to the last finite iterate"):
        res = minimize(p, np.zeros(2), verbose=0)
    assert res.recovered and np.array_equal(res.x, [1.0, 0.0]) and np.isfinite(res.fun)


def test_non_finite_initial_cost_is_a_clear_error():
    p = _problem(lambda x: ca.log(x[0]) + x[1] ** 2)
    with pytest.raises(TrainingError, match=r"training cost is -inf at the initial parameters"):
        minimize(p, np.zeros(2), verbose=0)
    assert issubclass(TrainingError, FloatingPointError)


def test_diverging_run_is_detected():
    """A cost that ends above where it started (here it drifts upwards with every
    evaluation, as a cost would whose data change under it) is a TrainingError."""

    class Drifting(Problem):
        def fun_grad(self, x):
            J, g = super().fun_grad(x)
            return J + 10.0 * self.nfev, g

    p = _problem(rosenbrock, cls=Drifting)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        with pytest.raises(TrainingError, match=r"training diverged: cost rose from .* \(bfgs, status"):
            minimize(p, np.zeros(2), max_iter=20, verbose=0)


# -- solver failures ------------------------------------------------------------------------
def test_ipopt_iteration_limit_is_a_warning_with_the_status():
    p = _problem(rosenbrock)
    with pytest.warns(ConvergenceWarning, match="Maximum_Iterations_Exceeded") as rec:
        res = minimize(p, np.zeros(2), solver="ipopt", max_iter=2, verbose=0)
    assert rec[0].message.status == res.status == "Maximum_Iterations_Exceeded"
    assert not res.success and np.all(np.isfinite(res.x)) and res.fun <= p.fun_grad(np.zeros(2))[0]


def test_deep_model_with_ipopt_failure_warns_and_is_usable(bar_small):
    train, val = bar_small
    m = sd.DeepDynamicalModel(solver="ipopt", random_state=0, **{**TINY_DEEP, "max_iter": 2})
    with pytest.warns(ConvergenceWarning) as rec:
        m.fit(train)
    assert any(getattr(r.message, "status", None) == "Maximum_Iterations_Exceeded" for r in rec)
    assert np.all(np.isfinite(m.predict(val, 1)[m.first_defined(1):]))


# -- Ctrl-C -----------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["bfgs", "ipopt"])
def test_ctrl_c_in_the_cost_returns_the_best_so_far(solver):
    p = _problem(rosenbrock, cls=_interrupt_after(8))
    f0 = _problem(rosenbrock).fun_grad(np.zeros(2))[0]
    with pytest.warns(ConvergenceWarning, match=r"training interrupted at iteration \d+: returning the best") as rec:
        res = minimize(p, np.zeros(2), solver=solver, verbose=0)
    assert rec[0].message.status == res.status == "interrupted"
    assert res.interrupted and not res.success
    assert np.all(np.isfinite(res.x)) and res.fun <= f0


@pytest.mark.parametrize("solver", ["bfgs", "ipopt"])
def test_ctrl_c_in_validation_returns_the_best_so_far(solver):
    calls = {"n": 0}

    def validation(x):
        calls["n"] += 1
        if calls["n"] == 5:  # call 1 scores the starting point, calls 2.. the iterations
            raise KeyboardInterrupt
        return float(np.sum((x - 1) ** 2)), -3.0

    p = _problem(rosenbrock, validation=validation)
    with pytest.warns(ConvergenceWarning, match="interrupted"):
        res = minimize(p, np.zeros(2), solver=solver, verbose=0, record_every=1)
    assert res.interrupted and res.nit == 4
    assert len(res.history["validation"]) == 3  # the recorded iterations before Ctrl-C


def test_ctrl_c_while_scoring_the_start_returns_the_start():
    def validation(x):
        raise KeyboardInterrupt

    p = _problem(rosenbrock, validation=validation)
    with pytest.warns(ConvergenceWarning, match="interrupted"):
        res = minimize(p, np.zeros(2), verbose=0)
    assert res.interrupted and res.nit == 0
    assert np.array_equal(res.x, np.zeros(2))


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_the_start_is_kept_when_no_iterate_beats_it_on_validation():
    # validation prefers the start: every iterate moves away from it
    p = _problem(rosenbrock, validation=lambda x: (float(np.sum(x**2)), -3.0))
    res = minimize(p, np.zeros(2), verbose=0, record_every=1, max_iter=20)
    assert np.array_equal(res.x, np.zeros(2))
    assert res.validation_cost == 0.0


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_the_start_is_kept_when_every_iterate_scores_nan_on_validation():
    def validation(x):
        return (0.0 if np.array_equal(x, np.zeros(2)) else np.nan), -3.0

    res = minimize(_problem(rosenbrock, validation=validation), np.zeros(2), verbose=0, record_every=1,
                   max_iter=20)
    assert np.array_equal(res.x, np.zeros(2)) and res.validation_cost == 0.0


def test_ctrl_c_during_deep_training_keeps_a_usable_model(bar_small, monkeypatch):
    train, val = bar_small
    # the deep model's training problems are built by CostGraph.problem
    monkeypatch.setattr(sd.objectives, "Problem", _interrupt_after(5))
    m = sd.DeepDynamicalModel(random_state=0, **{**TINY_DEEP, "max_iter": 50})
    with pytest.warns(ConvergenceWarning, match="interrupted"):
        m.fit(train)
    assert m.training_result_.interrupted
    assert np.all(np.isfinite(m.params_))
    yhat = m.predict(val, 2)
    assert np.all(np.isfinite(yhat[m.first_defined(2):]))


# -- save and load ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bar_small():
    from conftest import rotating_bar

    return rotating_bar(60, size=7, seed=0), rotating_bar(40, size=7, seed=1)


@pytest.fixture(scope="module")
def models(bar_small):
    train, _ = bar_small
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {
            "naive": sd.identify(train, "naive"),
            "n4sid": sd.identify(train, "n4sid", pca_components=4, order=3),
            "joint": sd.identify(train, "joint", random_state=0, **TINY_DEEP),
            "joint_refine": sd.identify(train, "joint", random_state=0, refine_decoder=True, **TINY_DEEP),
            # signals: no PCA, and no inputs
            "n4sid_signals": sd.identify(sd.IdData(train.Y[:, :3]), "n4sid", order=2),
            "joint_signals": sd.identify(sd.IdData(train.Y[:, :3]), "joint", random_state=0,
                                         **{**TINY_DEEP, "pca_components": None}),
        }


def _fitted(model):
    return {k: v for k, v in vars(model).items() if k.endswith("_") and not k.startswith("_")}


def _assert_same_pca(a, b):
    """Every setting and fitted attribute of two PCAs equal: arrays bit for bit, scalars by type and value."""
    assert set(vars(a)) == set(vars(b))
    for k, v in vars(a).items():
        if isinstance(v, np.ndarray):
            assert v.dtype == vars(b)[k].dtype and np.array_equal(v, vars(b)[k], equal_nan=True), k
        else:
            assert type(v) is type(vars(b)[k]) and v == vars(b)[k], k


def test_round_trip_keeps_the_pca_solver_and_its_passes(bar_small, tmp_path, monkeypatch):
    from sysid_deep import preprocessing

    monkeypatch.setattr(preprocessing, "_FULL_MAX", 100)  # "auto" runs the subspace iteration
    m = sd.identify(bar_small[0], "n4sid", pca_components=4, order=3)
    assert m.pca_.solver_ == "subspace" and m.pca_.n_passes_ >= 1
    _assert_same_pca(m.pca_, sd.load(m.save(tmp_path / "m.npz")).pca_)


@pytest.mark.parametrize("kind", ["naive", "n4sid", "joint", "joint_refine", "n4sid_signals", "joint_signals"])
def test_round_trip_is_bit_exact(models, bar_small, tmp_path, kind):
    m = models[kind]
    _, val = bar_small
    if kind.endswith("_signals"):
        val = sd.IdData(val.Y[:, :3])
    path = m.save(tmp_path / f"{kind}.npz")
    arrays = read_npz(path, "model")
    given = {k: v.copy() for k, v in arrays.items()}
    # load, and the builder from arrays read once (the CLI's compare and show), give the same model
    for m2 in (sd.load(path), sdio.from_npz(arrays, path)):
        assert type(m2) is type(m) and m2.get_params() == m.get_params()
        a, b = _fitted(m), _fitted(m2)
        assert set(a) <= set(b)
        for k, v in a.items():
            if isinstance(v, np.ndarray):
                assert v.dtype == b[k].dtype and np.array_equal(v, b[k], equal_nan=True), k
            elif isinstance(v, sd.PixelPCA):
                _assert_same_pca(v, b[k])
            elif isinstance(v, (int, float, str, tuple, type(None))):
                assert v == b[k], k
        for p in (0, 1, 3):
            assert np.array_equal(m.predict(val, p), m2.predict(val, p), equal_nan=True)
    assert all(np.array_equal(arrays[k], v) for k, v in given.items()) and set(arrays) == set(given)
    # the model built from the arrays owns its own: changing the caller's changes no prediction
    built = sdio.from_npz(arrays, path)
    before = [built.predict(val, p) for p in (0, 1)]
    for v in arrays.values():
        if v.dtype.kind == "f":
            v[...] = 0.0
    assert all(np.array_equal(b, built.predict(val, p), equal_nan=True) for p, b in zip((0, 1), before))


def test_load_never_unpickles(models, tmp_path, monkeypatch):
    path = models["n4sid"].save(tmp_path / "m.npz")
    seen = []
    real = np.load

    def spy(*args, **kwargs):
        seen.append(kwargs.get("allow_pickle"))
        return real(*args, **kwargs)

    monkeypatch.setattr(sdio.np, "load", spy)
    sd.load(path)
    sd.IdData.load(sd.IdData(np.zeros((3, 1))).save(tmp_path / "d.npz"))
    assert seen == [False, False]
    # an object (pickled) array inside an otherwise valid file is refused
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["a:A_"] = np.array([{"evil": 1}], dtype=object)
    np.savez(tmp_path / "pickled.npz", **arrays)
    monkeypatch.undo()
    with pytest.raises(ModelFormatError, match="holds an array 'a:A_' of Python objects .*which is not read without pickle"):
        sd.load(tmp_path / "pickled.npz")


def _rewrite(path, out, meta=None, drop=()):
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files if k not in drop}
    if meta is not None:
        arrays["__meta__"] = np.array(json.dumps(meta))
    np.savez(out, **arrays)
    return out


def _corrupt(path, out):
    """A copy of the archive at ``path`` with bytes flipped inside its first member's data."""
    corrupt = bytearray(Path(path).read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.infolist()[0]
    start = info.header_offset + 30 + len(info.filename) + 20
    corrupt[start:start + 16] = bytes(b ^ 0xFF for b in corrupt[start:start + 16])
    out.write_bytes(bytes(corrupt))
    return out


def test_a_damaged_data_file_is_a_data_error(tmp_path):
    # a bad CRC inside the archive raised zipfile.BadZipFile past IdData.load (a traceback in the CLI)
    rng = np.random.default_rng(0)
    path = sd.IdData(rng.random((30, 4)), rng.random((30, 1)), Ts=0.1).save(tmp_path / "d.npz")
    bad = _corrupt(path, tmp_path / "bad.npz")
    for read, error, what in ((sd.IdData.load, DataError, "data"), (sdio.read, ModelFormatError, "data or model")):
        with pytest.raises(error, match=rf"bad.npz is not a readable sysid_deep {what} file: "):
            read(bad)


def test_a_file_that_cannot_be_opened_says_why(tmp_path, monkeypatch):
    # zipfile.is_zipfile answers False for a file it cannot open, so a permission-denied
    # file was called "not an .npz archive". We run as root (chmod denies nothing), so
    # the operating system's refusal is played by open() for this one path.
    path = sd.IdData(np.zeros((10, 2)), Ts=0.1).save(tmp_path / "locked.npz")
    real_open = builtins.open

    def denying_open(file, *args, **kwargs):
        if os.fspath(file) == path:
            raise PermissionError(errno.EACCES, "Permission denied", path)
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", denying_open)
    for read in (sd.IdData.load, sd.load, sdio.read):
        with pytest.raises(PermissionError, match=r"Permission denied: .*locked.npz"):
            read(path)


def test_damaged_files_give_clear_errors(models, tmp_path):
    path = models["joint"].save(tmp_path / "m.npz")
    with open(path, "rb") as f:
        raw = f.read()
    with np.load(path) as f:
        meta = json.loads(str(f["__meta__"]))
    cases = {}
    (tmp_path / "half.npz").write_bytes(raw[: len(raw) // 2])
    cases["half.npz"] = r"not an .npz archive, or truncated"
    (tmp_path / "empty.npz").write_bytes(b"")
    cases["empty.npz"] = r"not an .npz archive, or truncated"
    _corrupt(path, tmp_path / "corrupt.npz")
    cases["corrupt.npz"] = r"is not a readable sysid_deep model file: .*(CRC|Bad|Error|invalid|decode)"
    _rewrite(path, tmp_path / "v2.npz", {**meta, "version": 2})
    cases["v2.npz"] = r"written in model format version 2; this version of sysid_deep reads version 1"
    _rewrite(path, tmp_path / "other.npz", {**meta, "format": "someone.else"})
    cases["other.npz"] = r"is not a sysid_deep model file \(format 'someone.else'\)"
    _rewrite(path, tmp_path / "class.npz", {**meta, "class": "os:system"})
    cases["class.npz"] = r"names an unknown model class 'os:system'"
    _rewrite(path, tmp_path / "nometa.npz", drop=("__meta__",))
    cases["nometa.npz"] = r"is not a sysid_deep model file \(no metadata\)"
    _rewrite(path, tmp_path / "noparams.npz", drop=("a:params_",))
    cases["noparams.npz"] = r"holds an incomplete DeepDynamicalModel: 'params_'"
    _rewrite(path, tmp_path / "settings.npz", {**meta, "params": {"__dict__": [["hiddn", 3]]}})
    cases["settings.npz"] = r"holds DeepDynamicalModel settings this version of sysid_deep does not have: hiddn\."
    # a file of a later version that added a setting: refused, not loaded without it (docs/design.md)
    later = meta["params"]["__dict__"] + [["narx_trilinear", False], ["annealing", 0.5]]
    major, minor = (int(x) for x in sd.__version__.split(".")[:2])
    newer = f"{major}.{minor + 1}.0"  # the next MINOR: the version that would add a setting
    _rewrite(path, tmp_path / "later.npz", {**meta, "params": {"__dict__": later}, "written_by": f"sysid_deep {newer}"})
    cases["later.npz"] = (r"settings this version of sysid_deep does not have: annealing, narx_trilinear\. A model "
                          r"file loads in the version that wrote it and in later ones, not in earlier ones "
                          rf".*load it with sysid_deep {re.escape(newer)} or a later one")
    unnamed = {k: v for k, v in meta.items() if k != "written_by"}  # files saved before it was stored
    _rewrite(path, tmp_path / "unnamed.npz", {**unnamed, "params": {"__dict__": later}})
    cases["unnamed.npz"] = r"load it with the version that wrote it or a later one"
    # written by this very version number (a development copy newer than this one)
    _rewrite(path, tmp_path / "same.npz", {**meta, "params": {"__dict__": later}})
    cases["same.npz"] = (rf"load it with the copy of sysid_deep {sd.__version__} that wrote it "
                         r"\(a newer development copy of this version\) or a later one")
    _rewrite(path, tmp_path / "badparams.npz", {**meta, "params": [1, 2]})
    cases["badparams.npz"] = r"holds unusable DeepDynamicalModel settings: settings must be a mapping, got list"
    np.savez(tmp_path / "short.npz", __meta__=np.array(json.dumps(meta)),
             **{"a:params_": np.zeros(3)})
    cases["short.npz"] = r"holds an incomplete DeepDynamicalModel"
    for name, pattern in cases.items():
        with pytest.raises(ModelFormatError, match=pattern):
            sd.load(tmp_path / name)
    with pytest.raises(FileNotFoundError, match="no model file"):
        sd.load(tmp_path / "absent.npz")
    assert issubclass(ModelFormatError, ValueError)


def _swap_array(path, out, name, value):
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    assert f"a:{name}" in arrays, sorted(arrays)
    arrays[f"a:{name}"] = value
    np.savez(out, **arrays)
    return out


@pytest.mark.parametrize("kind,name,value,pattern", [
    # arrays that load but do not fit the rest of the model: the error names the array
    ("n4sid", "A_", np.zeros((2, 2)), r"A_ has shape \(2, 2\), expected \(3, 3\)"),
    ("n4sid", "C_", np.zeros((5, 3)), r"C_ has shape \(5, 3\), expected \(4, 3\)"),
    ("n4sid", "pca_.components", np.zeros((4, 10)), r"pca_ components has shape \(4, 10\), expected \(4, 49\)"),
    ("joint", "params_", np.zeros(7), r"params_ has shape \(7,\), expected \(\d+,\)"),
    ("joint", "u_scale_", np.ones(2), r"u_scale_ has shape \(2,\), expected \(1,\)"),
    ("joint", "pca_.mean", np.zeros(3), r"pca_ mean has shape \(3,\), expected \(49,\)"),
])
def test_arrays_that_do_not_fit_the_model_are_refused_on_load(models, tmp_path, kind, name, value, pattern):
    m = models[kind]
    path = m.save(tmp_path / "m.npz")
    bad = _swap_array(path, tmp_path / "bad.npz", name, value)
    with pytest.raises(ModelFormatError, match=f"holds an inconsistent {type(m).__name__}: {pattern}"):
        sd.load(bad)


@pytest.mark.parametrize("fitted, setting, value, pattern", [
    # the other direction: fitted values a setting does not have
    ({"shrinkage": "mean"}, "shrinkage", None, r"shrinkage=None but shrinkage_coef_ is set"),
    ({"output_disturbance": None}, "output_disturbance", "persistent",
     r"output_disturbance='persistent' but disturbance_coef_ is None"),
])
def test_fitted_values_without_their_setting_are_refused_on_load_and_on_save(bar_small, tmp_path, fitted, setting,
                                                                            value, pattern):
    train, _ = bar_small
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = sd.identify(train, "n4sid", pca_components=4, order=3, **fitted)
    path = m.save(tmp_path / "m.npz")
    with np.load(path) as f:
        meta = json.loads(str(f["__meta__"]))
    meta["params"]["__dict__"] = [[k, value if k == setting else v] for k, v in meta["params"]["__dict__"]]
    with pytest.raises(ModelFormatError, match=f"holds an inconsistent N4SID: {pattern}"):
        sd.load(_rewrite(path, tmp_path / "bad.npz", meta))
    # the same model made in memory (set_params after fit) is not written, where load would refuse it
    m.set_params(**{setting: value})
    with pytest.raises(ValueError, match=f"cannot save this N4SID: {pattern}"):
        m.save(tmp_path / "never.npz")
    assert not (tmp_path / "never.npz").exists()


@pytest.mark.parametrize("kind, setting, value, pattern", [
    # a setting and its fitted values out of step: predictions read the values, so the file
    # would predict as the other setting, silently
    ("joint", "output_disturbance", None, r"output_disturbance=None but disturbance_coef_ is set"),
    ("n4sid", "output_disturbance", None, r"output_disturbance=None but disturbance_coef_ is set"),
    ("joint", "shrinkage", "mean", r"shrinkage='mean' but shrinkage_coef_ is None"),
    ("n4sid", "shrinkage", "mean", r"shrinkage='mean' but shrinkage_coef_ is None"),
])
def test_a_setting_out_of_step_with_its_fitted_values_is_refused_on_load(models, tmp_path, kind, setting, value,
                                                                        pattern):
    m = models[kind]
    path = m.save(tmp_path / "m.npz")
    with np.load(path) as f:
        meta = json.loads(str(f["__meta__"]))
    pairs = meta["params"]["__dict__"]
    assert [k for k, _ in pairs].count(setting) == 1
    meta["params"]["__dict__"] = [[k, value if k == setting else v] for k, v in pairs]
    bad = _rewrite(path, tmp_path / "bad.npz", meta)
    with pytest.raises(ModelFormatError, match=f"holds an inconsistent {type(m).__name__}: {pattern}"):
        sd.load(bad)


class _Interrupted(Exception):
    pass


def _failing_savez(real):
    """np.savez that writes part of the archive, then fails (a full disk, a killed process)."""

    def savez(file, *args, **kwargs):
        if hasattr(file, "write"):
            file.write(b"PK\x03\x04 partial archive")
        else:
            with open(file if str(file).endswith(".npz") else f"{file}.npz", "wb") as fh:
                fh.write(b"PK\x03\x04 partial archive")
        raise _Interrupted("disk full")

    return savez


@pytest.mark.parametrize("what", ["model", "data"])
def test_interrupted_save_leaves_the_previous_file_intact(models, bar_small, tmp_path, monkeypatch, what):
    obj = models["n4sid"] if what == "model" else bar_small[0]
    target = tmp_path / "out.npz"
    obj.save(target)
    before = target.read_bytes()
    monkeypatch.setattr(np, "savez", _failing_savez(np.savez))
    with pytest.raises(_Interrupted):
        obj.save(target)
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert os.listdir(tmp_path) == ["out.npz"]  # no temporary file left behind
    fresh = tmp_path / "fresh.npz"
    monkeypatch.setattr(np, "savez", _failing_savez(np.savez))
    with pytest.raises(_Interrupted):
        obj.save(fresh)
    monkeypatch.undo()
    assert not fresh.exists() and os.listdir(tmp_path) == ["out.npz"]
    (sd.load if what == "model" else sd.IdData.load)(target)


# -- numerical robustness of N4SID --------------------------------------------------------------
def _noise_system(N=300, nu=1, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((N, nu))
    x = np.zeros(2)
    y = np.empty((N, 1))
    for t in range(N):
        y[t] = x[0]
        x = np.array([[0.9, 0.3], [0.0, 0.5]]) @ x + np.r_[0.0, u[t].sum()]
    return y + 0.05 * rng.standard_normal(y.shape), u


def test_n4sid_nearly_collinear_inputs_are_refused():
    y, u = _noise_system(nu=1)
    u2 = np.column_stack([u[:, 0], 3.0 * u[:, 0] + 1e-13 * np.random.default_rng(1).standard_normal(len(u))])
    with pytest.raises(DataError, match="collinear|not persistently exciting"):
        N4SID().fit(sd.IdData(y, u2))


def test_n4sid_constant_input_with_explicit_block_rows():
    y, u = _noise_system(nu=1)
    with pytest.raises(DataError, match="input u2 is constant"):
        N4SID(block_rows=5).fit(sd.IdData(y, np.column_stack([u, np.full(len(u), -2.0)])))


def test_n4sid_too_few_samples_for_explicit_block_rows():
    y, u = _noise_system(N=40)
    with pytest.raises(DataError, match=r"block_rows=15 needs more than .* got N=40; use block_rows <= \d+"):
        N4SID(block_rows=15).fit(sd.IdData(y, u))


def test_n4sid_order_larger_than_the_data_support():
    y, u = _noise_system(N=300)
    with pytest.raises(ValueError, match=r"order=8 is too large for block_rows=3 with ny=1"):
        N4SID(order=8, block_rows=3).fit(sd.IdData(y, u))
    with pytest.raises(DataError, match=r"too few samples.*order=40"):
        N4SID(order=40).fit(sd.IdData(y, u))


def test_n4sid_vanishing_data_is_refused():
    y, u = _noise_system()
    with pytest.raises(DataError, match=r"weighted projection .* is zero or not finite"):
        N4SID(order=1).fit(sd.IdData(1e-300 * y, u))


@pytest.mark.parametrize("seed", range(6))
def test_n4sid_never_returns_a_silently_unstable_model(seed):
    """Pure noise, no dynamics at all: whatever order the rule picks, the model is stable
    or the user is told."""
    rng = np.random.default_rng(seed)
    data = sd.IdData(rng.standard_normal((120, 2)), rng.standard_normal((120, 1)))
    for stable in (True, False):
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            m = N4SID(stable=stable).fit(data)
        rho = np.max(np.abs(np.linalg.eigvals(m.A_)))
        assert rho <= 1.0 + 1e-12 or any("unstable" in str(r.message) for r in rec)
        assert np.all(np.isfinite(m.A_)) and np.all(np.isfinite(m.K_))


# -- reproducibility -----------------------------------------------------------------------------
def test_n4sid_is_deterministic(bar_small):
    train, val = bar_small
    a = sd.identify(train, "n4sid", pca_components=4)
    b = sd.identify(train, "n4sid", pca_components=4)
    for k in ("A_", "B_", "C_", "D_", "K_", "singular_values_"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert np.array_equal(a.predict(val, 3), b.predict(val, 3), equal_nan=True)


def test_identify_twice_through_the_front_door_is_bit_identical(bar_small):
    train, val = bar_small
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        runs = [sd.identify(train, "joint", random_state=s, validation_data=val, **TINY_DEEP) for s in (3, 3, 4)]
    a, b, c = runs
    assert np.array_equal(a.params_, b.params_)
    for p in (0, 1, 4):
        assert np.array_equal(sd.predict(a, val, p), sd.predict(b, val, p), equal_nan=True)
    assert np.array_equal(sd.simulate(a, val.u[5:15], initial=val[:5]).y,
                          sd.simulate(b, val.u[5:15], initial=val[:5]).y)
    assert not np.array_equal(a.params_, c.params_)


def test_a_model_without_its_own_checks_refuses_a_bad_pca_components():
    # pca_components is read by DynamicModel.fit itself, so the base class checks it: a
    # subclass that adds no checks of its own got "'>' not supported between int and str"
    from sysid_deep.base import DynamicModel

    class Bare(DynamicModel):
        def __init__(self, pca_components=None):
            self.pca_components = pca_components

        def _fit_features(self, *args):
            raise AssertionError("trained despite a bad setting")

    data = sd.IdData(np.random.default_rng(0).random((20, 6, 6)), Ts=0.1)
    for bad, exc in (("Auto", ValueError), (0, ValueError), (2.5, TypeError)):
        with pytest.raises(exc, match=r"pca_components must be an int >= 1"):
            Bare(bad).fit(data)
