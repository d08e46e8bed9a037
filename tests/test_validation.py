"""Every public entry point rejects bad input with a ValueError or TypeError subclass whose
message names the argument and what was expected (one table, one row per bad input).

Each row is ``(id, call, exception, message pattern)``; ``call`` takes the shared context
``c`` (fitted models and data, built once) so the table stays declarative.
"""

import os
import re
import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import DataError, ModelFormatError, NotFittedError
from sysid_deep.baselines.n4sid import N4SID
from sysid_deep.cli import main as cli_main

FAST_DEEP = dict(pca_components=None, hidden=(3,), narx_hidden=(3,), max_iter=3, verbose=0)


def _system(N, seed=0, nu=1):
    """Noisy output of a stable 2-state system driven by white noise (N4SID-friendly)."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((N, nu))
    x = np.zeros(2)
    y = np.empty((N, 2))
    B = np.array([[0.0] * nu, [1.0] * nu])
    for t in range(N):
        y[t] = [x[0] + 0.1 * x[1], x[1]]
        x = np.array([[0.8, 0.2], [-0.1, 0.6]]) @ x + B @ u[t]
    return y + 0.01 * rng.standard_normal(y.shape), u


class Ctx:
    pass


@pytest.fixture(scope="module")
def c(tmp_path_factory):
    c = Ctx()
    y, u = _system(200)
    c.sig = sd.IdData(y, u, Ts=0.1)
    c.ts = sd.IdData(y)  # the same outputs as a time series
    c.frames = sd.IdData(np.random.default_rng(1).random((40, 3, 3)), np.arange(40.0) % 7, Ts=0.1)
    c.naive = sd.identify(c.sig, "naive")
    c.n4 = sd.identify(c.sig, "n4sid", order=2)
    c.n4ts = sd.identify(c.ts, "n4sid", order=2)
    u2 = np.random.default_rng(2).standard_normal((200, 2))
    c.n4_two = sd.identify(sd.IdData(y + 0.1 * u2[:, :1], u2, Ts=0.1), "n4sid", order=2)
    c.naive_ts = sd.identify(c.ts, "naive")
    c.tmp = tmp_path_factory.mktemp("validation")
    c.model_file = c.n4.save(c.tmp / "n4.npz")
    c.data_file = c.sig.save(c.tmp / "data.npz")
    (c.tmp / "garbage.npz").write_bytes(b"not a zip archive at all")
    return c


def _nan_at(shape, index):
    a = np.zeros(shape)
    a[index] = np.nan
    return a


# (id, call(c), exception, message pattern)
CASES = [
    # -- IdData: shapes, dtypes, values --------------------------------------------------
    ("IdData y None", lambda c: sd.IdData(None), TypeError, r"y must be an array, got None"),
    ("IdData y str", lambda c: sd.IdData("abc"), TypeError, r"y must be a numeric array, got str"),
    ("IdData y complex", lambda c: sd.IdData(np.ones((4, 2)) * 1j), TypeError,
     r"y must be a numeric array of real values: dtype complex128"),
    ("IdData y strings", lambda c: sd.IdData(np.array(["1", "2", "3"])), TypeError,
     r"y must be a numeric array of real values: dtype <U1"),
    ("IdData y ragged", lambda c: sd.IdData([[1.0, 2.0], [3.0]]), TypeError, r"y must be a numeric array"),
    ("IdData y 4-D", lambda c: sd.IdData(np.zeros((2, 2, 2, 5))), DataError,
     r"y must have 1 or 2 or 3 dimensions, got shape \(2, 2, 2, 5\)"),
    ("IdData y scalar", lambda c: sd.IdData(3.0), DataError, r"y must have 1 or 2 or 3 dimensions, got shape \(\)"),
    ("IdData y no samples", lambda c: sd.IdData(np.zeros((0, 2))), DataError, r"y must hold at least one sample, got 0"),
    ("IdData y no channels", lambda c: sd.IdData(np.zeros((5, 0))), DataError, r"y must have at least one output channel"),
    ("IdData empty frames", lambda c: sd.IdData(np.zeros((5, 0, 4))), DataError,
     r"y frames must be non-empty, got frame shape \(0, 4\)"),
    ("IdData y NaN", lambda c: sd.IdData(_nan_at((5, 2), (1, 1))), DataError, r"y contains 1 NaN or inf values"),
    ("IdData frames inf", lambda c: sd.IdData(np.full((3, 2, 2), np.inf)), DataError, r"y contains 12 NaN or inf"),
    ("IdData u length", lambda c: sd.IdData(np.zeros((5, 2)), np.zeros((4, 1))), DataError,
     r"u must have shape \(N, nu\) with N=5, one row per sample of y, got shape \(4, 1\)$"),
    ("IdData u transposed", lambda c: sd.IdData(np.zeros((5, 2)), np.zeros((1, 5))), DataError,
     r"u must have shape \(N, nu\) with N=5, one row per sample of y, got shape \(1, 5\); u looks "
     r"transposed: pass u.T, of shape \(5, 1\) \(arrays are time first\)"),
    # N = 3 rows wanted, (5, 3) given: as likely three inputs with too many rows, so no transpose hint
    ("IdData u more rows than columns", lambda c: sd.IdData(np.zeros((3, 1)), np.zeros((5, 3))), DataError,
     r"u must have shape \(N, nu\) with N=3, one row per sample of y, got shape \(5, 3\)$"),
    ("IdData u 1-D length", lambda c: sd.IdData(np.zeros((5, 2)), np.zeros(4)), DataError,
     r"u must have shape \(N, nu\) with N=5, one row per sample of y, got shape \(4,\)$"),
    ("IdData u NaN", lambda c: sd.IdData(np.zeros((3, 1)), [0.0, np.nan, 1.0]), DataError, r"u contains 1 NaN or inf"),
    ("IdData u 3-D", lambda c: sd.IdData(np.zeros((3, 1)), np.zeros((3, 1, 1))), DataError,
     r"u must have 1 or 2 dimensions, got shape \(3, 1, 1\)"),
    ("IdData u complex", lambda c: sd.IdData(np.zeros((3, 1)), np.ones(3) + 2j), TypeError,
     r"u must be a numeric array of real values"),
    ("IdData Ts zero", lambda c: sd.IdData(np.zeros((3, 1)), Ts=0.0), DataError, r"Ts must be a positive finite sample time, got 0.0"),
    ("IdData Ts NaN", lambda c: sd.IdData(np.zeros((3, 1)), Ts=float("nan")), DataError, r"Ts must be a positive finite"),
    ("IdData Ts str", lambda c: sd.IdData(np.zeros((3, 1)), Ts="fast"), TypeError, r"Ts must be a positive real number, got str"),
    ("IdData frames without Ts", lambda c: sd.IdData(np.zeros((3, 2, 2)), Ts=None), TypeError,
     r"Ts is required for frames: pass the time between frames in seconds"),
    ("IdData y_names", lambda c: sd.IdData(np.zeros((3, 2)), y_names=["a"]), DataError, r"y_names must name 2 signals, got 1"),
    ("IdData u_names", lambda c: sd.IdData(np.zeros((3, 1)), np.zeros((3, 2)), u_names="a"), DataError,
     r"u_names must name 2 signals, got 1"),
    ("IdData unknown keyword", lambda c: sd.IdData(np.zeros((3, 1)), dt=0.1), TypeError, r"unexpected keyword argument 'dt'"),
    ("IdData index int", lambda c: c.sig[3], TypeError, r"IdData index must be a slice of time, got int"),
    ("IdData slice backwards", lambda c: c.sig[::-1], DataError, r"slice step must be a positive int .* got -1"),
    ("IdData slice step 0", lambda c: c.sig[::0], DataError, r"slice step must be a positive int .* got 0"),
    ("IdData empty slice", lambda c: c.sig[500:], DataError, r"time slice .* of data with N=200 is empty"),
    ("split fraction", lambda c: c.sig.split(1.5), DataError, r"fraction must be in \(0, 1\) or an int sample count, got 1.5"),
    ("split no samples left", lambda c: c.sig.split(200), DataError, r"split point must leave samples on both sides, got 200 of N=200"),
    ("with_outputs width", lambda c: c.sig.with_outputs(np.zeros((200, 3))), DataError,
     r"Y must have 2 outputs per sample like this data, got shape \(200, 3\)"),
    ("with_outputs NaN", lambda c: c.sig.with_outputs(_nan_at((200, 2), (0, 0))), DataError, r"Y contains 1 NaN"),
    ("IdData.load not data", lambda c: sd.IdData.load(c.tmp / "garbage.npz"), DataError,
     r"garbage.npz is not a .npz data file .*read videos and images with sysid_deep.sources"),
    ("IdData.load model file", lambda c: sd.IdData.load(c.model_file), DataError,
     r"is a sysid_deep model file, not data: read it with sysid_deep.load"),
    ("IdData.load missing file", lambda c: sd.IdData.load(c.tmp / "none.npz"), FileNotFoundError, r"no data file at .*none.npz"),
    ("IdData.load path None", lambda c: sd.IdData.load(None), TypeError, r"path must be a str or os.PathLike file name, got NoneType"),
    ("IdData.save missing folder", lambda c: c.sig.save(c.tmp / "no" / "d.npz"), FileNotFoundError,
     r"cannot save to .*d.npz'?: the folder .* does not exist"),
    ("IdData.save path int", lambda c: c.sig.save(7), TypeError, r"path must be a str or os.PathLike file name, got int"),
    # -- identify: method, options, record ----------------------------------------------
    ("identify unknown method", lambda c: sd.identify(c.sig, "arx"), ValueError,
     r"method must be one of \['joint', 'n4sid', 'naive', 'separate'\], got 'arx'"),
    ("identify method None", lambda c: sd.identify(c.sig, None), ValueError, r"method must be one of .* got None"),
    ("identify unknown option", lambda c: sd.identify(c.sig, "n4sid", foo=1), TypeError,
     r"unknown option\(s\) foo for method='n4sid'; valid options are: block_rows"),
    ("identify deep unknown option", lambda c: sd.identify(c.sig, "joint", lr=0.1), TypeError,
     r"unknown option\(s\) lr for method='joint'; valid"),
    ("identify option typo", lambda c: sd.identify(c.sig, "joint", max_iters=3, n_restart=2), TypeError,
     r"unknown option\(s\) max_iters, n_restart for method='joint' \(did you mean max_iters -> max_iter, "
     r"n_restart -> n_restarts\?\); valid options are: "),
    ("identify naive order", lambda c: sd.identify(c.sig, "naive", order=2), TypeError, r"method='naive' takes no order"),
    ("identify training twice", lambda c: sd.identify(c.sig, "joint", training="separate"), TypeError,
     r"training is set by method='joint'"),
    ("identify array data", lambda c: sd.identify(c.sig.y, "naive"), TypeError,
     r"data must be a sysid_deep.IdData \(or several, merged with sysid_deep.merge or given as a list\), "
     r"got ndarray; wrap arrays with IdData\(y, u, Ts\)"),
    ("identify array validation", lambda c: sd.identify(c.sig, "naive", validation_data=c.sig.y), TypeError,
     r"validation_data must be a sysid_deep.IdData"),
    ("identify validation without inputs", lambda c: sd.identify(c.sig, "n4sid", validation_data=c.ts), DataError,
     r"validation_data has no inputs, the model's training data has nu=1 inputs: data of one system have the same inputs"),
    ("identify validation other outputs", lambda c: sd.identify(c.sig, "naive", validation_data=c.frames), DataError,
     r"validation_data has frames \(3, 3\), the model's training data has 2 outputs: data of one system have the same outputs"),
    ("deep record too short", lambda c: sd.identify(c.sig[:3], "joint", **FAST_DEEP), DataError,
     r"data has N=3 samples, too short for order=2 and loss_horizon=\d+: need at least \d+"),
    ("deep order 0", lambda c: sd.identify(c.sig, "joint", order=0, **FAST_DEEP), ValueError, r"order must be an int >= 1, got 0"),
    ("deep order float", lambda c: sd.identify(c.sig, "joint", order=1.5, **FAST_DEEP), TypeError,
     r"order must be an int >= 1, got 1.5"),
    ("deep solver", lambda c: sd.identify(c.sig, "joint", solver="adam", **FAST_DEEP), ValueError,
     r"solver must be one of \('bfgs', 'ipopt'\), got 'adam'"),
    ("deep refine_decoder not bool", lambda c: sd.identify(c.sig, "joint", refine_decoder="yes", **FAST_DEEP),
     TypeError, r"refine_decoder must be True or False, got 'yes'"),
    ("deep refine_narx negative", lambda c: sd.identify(c.sig, "joint", refine_narx=-1, **FAST_DEEP), ValueError,
     r"refine_narx must be an int >= 0, got -1"),
    ("deep narx_linear not bool", lambda c: sd.identify(c.sig, "joint", narx_linear=1, **FAST_DEEP),
     TypeError, r"narx_linear must be True or False, got 1"),
    ("deep max_iter negative", lambda c: sd.identify(c.sig, "joint", **{**FAST_DEEP, "max_iter": -1}), ValueError,
     r"max_iter must be an int >= 0, got -1"),
    ("deep constant input", lambda c: sd.identify(sd.IdData(c.sig.y, np.ones(200)), "joint", **FAST_DEEP), DataError,
     r"u column\(s\) \[0\] are constant"),
    ("deep constant outputs", lambda c: sd.identify(sd.IdData(np.ones((50, 4)), c.sig.u[:50]), "joint", **FAST_DEEP),
     DataError, r"the outputs y of data are constant over time"),
    ("deep zero frames", lambda c: sd.identify(sd.IdData(np.zeros((50, 4, 4)), c.sig.u[:50], Ts=c.sig.Ts), "joint",
                                               **{**FAST_DEEP, "pca_components": 4}),
     DataError, r"the outputs y of data are identically zero"),
    ("deep pca larger than record", lambda c: sd.identify(c.frames[:6], "joint", **{**FAST_DEEP, "pca_components": 8}),
     DataError, r"pca_components=8 exceeds min\(N, ny\)=6"),
    ("n4sid constant outputs", lambda c: sd.identify(sd.IdData(np.full((200, 2), 3.0), c.sig.u), "n4sid"), DataError,
     r"the outputs y of data are constant over time"),
    ("n4sid too few samples", lambda c: sd.identify(c.sig[:10], "n4sid"), DataError, r"too few samples: N=10 with nu=1, ny=2"),
    ("n4sid order vs block rows", lambda c: sd.identify(c.sig, "n4sid", order=9, block_rows=4), ValueError,
     r"order=9 is too large for block_rows=4 with ny=2"),
    ("n4sid order 0", lambda c: sd.identify(c.sig, "n4sid", order=0), ValueError, r"order must be an int >= 1 or None, got 0"),
    ("n4sid order str", lambda c: sd.identify(c.sig, "n4sid", order="2"), TypeError, r"order must be an int >= 1 or None, got '2'"),
    ("n4sid constant input", lambda c: sd.identify(sd.IdData(c.sig.y, np.column_stack([c.sig.u, np.ones(200)])), "n4sid"),
     DataError, r"input u2 is constant"),
    ("n4sid collinear inputs", lambda c: sd.identify(sd.IdData(c.sig.y, np.column_stack([c.sig.u, 2 * c.sig.u - 1])), "n4sid"),
     DataError, r"the 2 inputs are collinear"),
    ("n4sid overflowing data", lambda c: sd.identify(sd.IdData(1e200 * c.sig.y, c.sig.u), "n4sid"), DataError,
     r"too large in magnitude .* rescale y and u"),
    ("n4sid weighting", lambda c: sd.identify(c.sig, "n4sid", weighting="pca"), ValueError, r"weighting must be one of N4SID, MOESP, CVA"),
    # -- predict --------------------------------------------------------------------------
    ("predict horizon negative", lambda c: sd.predict(c.n4, c.sig, -1), DataError, r"horizon must be >= 0, got -1"),
    ("predict horizon float", lambda c: sd.predict(c.n4, c.sig, 1.5), TypeError, r"horizon must be a non-negative int, got 1.5"),
    ("predict horizon None", lambda c: sd.predict(c.naive, c.sig, None), TypeError, r"horizon must be a non-negative int, got None"),
    ("predict horizon bool", lambda c: sd.predict(c.naive, c.sig, True), TypeError, r"horizon must be a non-negative int, got True"),
    ("predict record too short", lambda c: sd.predict(c.n4, c.sig[:20], 50), DataError,
     r"data has N=20 samples, too short for horizon=50: this model needs at least"),
    ("predict inputs missing", lambda c: sd.predict(c.n4, c.ts, 1), DataError, r"data has no inputs, the model's training data has nu=1 inputs"),
    ("predict inputs unexpected", lambda c: sd.predict(c.n4ts, c.sig, 1), DataError,
     r"data has nu=1 inputs, the model's training data has no inputs"),
    ("predict wrong nu", lambda c: sd.predict(c.n4, sd.IdData(c.sig.y, np.zeros((200, 2))), 1), DataError,
     r"data has nu=2 inputs, the model's training data has nu=1 inputs"),
    ("predict wrong ny", lambda c: sd.predict(c.naive, sd.IdData(np.zeros((200, 3)), c.sig.u), 1), DataError,
     r"data has 3 outputs, the model's training data has 2 outputs"),
    ("predict frames for signals", lambda c: sd.predict(c.naive, sd.IdData(np.zeros((200, 1, 2)), c.sig.u, Ts=c.sig.Ts), 1), DataError,
     r"data has frames \(1, 2\), the model's training data has 2 outputs"),
    ("predict array data", lambda c: sd.predict(c.n4, c.sig.y, 1), TypeError, r"data must be a sysid_deep.IdData \(one record\), got ndarray"),
    ("predict not a model", lambda c: sd.predict("n4sid", c.sig, 1), TypeError,
     r"model must be a fitted sysid_deep model \(from identify\), got str"),
    ("predict unfitted n4sid", lambda c: sd.predict(N4SID(), c.sig, 1), NotFittedError, r"N4SID instance is not fitted yet"),
    ("predict unfitted naive", lambda c: sd.predict(sd.NaivePredictor(), c.sig, 1), NotFittedError, r"not fitted yet"),
    ("predict unfitted deep", lambda c: sd.predict(sd.DeepDynamicalModel(), c.sig, 1), NotFittedError,
     r"DeepDynamicalModel instance is not fitted yet"),
    ("first_defined negative", lambda c: c.n4.first_defined(-2), DataError, r"horizon must be >= 0, got -2"),
    ("first_defined naive float", lambda c: c.naive.first_defined(2.0), TypeError, r"horizon must be a non-negative int"),
    # -- simulate -------------------------------------------------------------------------
    ("simulate u columns", lambda c: sd.simulate(c.n4, np.zeros((5, 2))), DataError,
     r"u must have shape \(M, nu\) with nu=1 columns \(the training data's\), got shape \(5, 2\)$"),
    ("simulate u transposed", lambda c: sd.simulate(c.n4, np.zeros((1, 5)), initial=c.sig[:20]), DataError,
     r"got shape \(1, 5\); u looks transposed: pass u.T, of shape \(5, 1\)"),
    ("simulate u 1-D of nu values", lambda c: sd.simulate(c.n4_two, np.array([0.5, -0.2])), DataError,
     r"got shape \(2,\); one step of the inputs is u\[None, :\]$"),
    ("simulate u NaN", lambda c: sd.simulate(c.n4, _nan_at((5, 1), (2, 0))), DataError, r"u contains 1 NaN or inf"),
    ("simulate u None", lambda c: sd.simulate(c.n4, None), TypeError,
     r"u must be the inputs of the simulated steps, shape \(M, 1\): this model has nu=1 inputs .*got None$"),
    ("simulate steps with inputs", lambda c: sd.simulate(c.n4, 10, initial=c.sig[:20]), TypeError,
     r"u must be the inputs of the simulated steps, shape \(M, 1\): this model has nu=1 inputs \(a number of "
     r"steps is for a model without inputs\), got 10$"),
    ("simulate u empty", lambda c: sd.simulate(c.n4, np.zeros((0, 1))), DataError, r"u must hold at least one time step, got 0"),
    ("simulate u 3-D", lambda c: sd.simulate(c.n4, np.zeros((3, 1, 1))), DataError, r"u must have 1 or 2 dimensions"),
    ("simulate initial array", lambda c: sd.simulate(c.n4, np.zeros((3, 1)), initial=c.sig.y), TypeError,
     r"initial must be a sysid_deep.IdData"),
    ("simulate initial missing", lambda c: sd.simulate(c.naive, np.zeros((3, 1))), DataError,
     r"initial must be an IdData with at least 1 samples"),
    ("simulate initial without inputs", lambda c: sd.simulate(c.n4, np.zeros((3, 1)), initial=c.ts[:5]), DataError,
     r"initial has no inputs, the model's training data has nu=1 inputs"),
    ("simulate inputs to a time series", lambda c: sd.simulate(c.n4ts, np.zeros((3, 1))), DataError,
     r"this model was fitted without inputs: pass u as the number of steps"),
    ("simulate steps None", lambda c: sd.simulate(c.n4ts, None), TypeError,
     r"u must be an int number of steps for a model without inputs, got None"),
    ("simulate steps bool", lambda c: sd.simulate(c.naive_ts, True, initial=c.ts[:3]), TypeError,
     r"u must be an int number of steps .* got True"),
    ("simulate steps zero", lambda c: sd.simulate(c.n4ts, 0), DataError, r"u must hold at least one time step, got 0"),
    ("simulate unfitted", lambda c: sd.simulate(N4SID(), np.zeros((3, 1))), NotFittedError, r"not fitted yet"),
    # -- compare and costs ------------------------------------------------------------------
    ("compare no models", lambda c: sd.compare(c.sig), TypeError, r"compare needs at least one model"),
    ("compare not a model", lambda c: sd.compare(c.sig, c.n4, "naive"), TypeError, r"models\[1\] must be a fitted sysid_deep model"),
    ("compare array data", lambda c: sd.compare(c.sig.y, c.n4), TypeError, r"data must be a sysid_deep.IdData \(or several, merged with sysid_deep.merge or given as a list\), got ndarray"),
    ("compare horizons int", lambda c: sd.compare(c.sig, c.n4, horizons=3), TypeError,
     r"horizons must be an iterable of non-negative ints such as range\(9\), got 3"),
    ("compare horizons str", lambda c: sd.compare(c.sig, c.n4, horizons="0-8"), TypeError, r"horizons must be an iterable"),
    ("compare horizon negative", lambda c: sd.compare(c.sig, c.n4, horizons=[0, -1]), DataError, r"horizons must be >= 0, got -1"),
    ("compare horizons empty", lambda c: sd.compare(c.sig, c.n4, horizons=[]), DataError, r"horizons must hold at least one horizon"),
    ("compare names repeated", lambda c: sd.compare(c.sig, c.n4, c.naive, names=["a", "a"]), DataError,
     r"names must be a list of 2 distinct labels, got \['a', 'a'\]"),
    ("compare names str", lambda c: sd.compare(c.sig, c.n4, c.naive, names="ab"), DataError, r"names must be a list of 2 distinct labels"),
    # a set or a dict has no order: which label names which model would change from run to run
    ("compare names set", lambda c: sd.compare(c.sig, c.n4, c.naive, names={"a", "b"}), DataError,
     r"names must be a list of 2 distinct labels, got \{"),
    ("compare names dict", lambda c: sd.compare(c.sig, c.n4, c.naive, names={"a": 1, "b": 2}), DataError,
     r"names must be a list of 2 distinct labels, got \{'a': 1"),
    ("compare names 0-d array", lambda c: sd.compare(c.sig, c.n4, names=np.array("a")), DataError,
     r"names must be a list of 1 label, got array\('a'"),
    ("compare record too short", lambda c: sd.compare(c.sig[:12], c.n4, horizons=range(9)), DataError,
     r"data has N=12 samples, too short to score horizons up to 8"),
    ("compare unknown keyword", lambda c: sd.compare(c.sig, c.n4, horizon=3), TypeError, r"unexpected keyword argument 'horizon'"),
    ("compare incompatible data", lambda c: sd.compare(c.ts, c.n4), DataError, r"data has no inputs, the model's training data has nu=1 inputs"),
    ("compare unfitted", lambda c: sd.compare(c.sig, N4SID()), NotFittedError, r"not fitted yet"),
    ("costs unfitted", lambda c: sd.costs(sd.NaivePredictor(), c.sig), NotFittedError, r"not fitted yet"),
    ("costs array data", lambda c: sd.costs(c.n4, c.sig.y), TypeError, r"data must be a sysid_deep.IdData"),
    ("costs incompatible", lambda c: sd.costs(c.n4, c.frames), DataError, r"data has frames \(3, 3\), the model's training data has 2 outputs"),
    # -- metrics ----------------------------------------------------------------------------
    ("fit_percent shapes", lambda c: sd.fit_percent(np.zeros((3, 2)), np.zeros((3, 1))), DataError,
     r"y and yhat must have the same shape, got \(3, 2\) and \(3, 1\)"),
    ("fit_percent NaN", lambda c: sd.fit_percent(np.zeros((3, 1)), _nan_at((3, 1), (0, 0))), DataError,
     r"y and yhat must be finite; select the time steps where predictions are defined"),
    ("fit_percent empty", lambda c: sd.fit_percent(np.zeros((0, 2)), np.zeros((0, 2))), DataError,
     r"y must hold at least one time step, got shape \(0, 2\)"),
    ("fit_percent str", lambda c: sd.fit_percent("ab", "cd"), TypeError, r"y must be a numeric array, got str"),
    ("nrmse_fit complex", lambda c: sd.nrmse_fit(np.zeros(3), np.zeros(3) + 1j), TypeError,
     r"yhat must be a numeric array of real values: dtype complex128"),
    ("log_mse None", lambda c: sd.log_mse(None, np.zeros(3)), TypeError, r"y must be a numeric array, got NoneType"),
    # -- save and load ------------------------------------------------------------------------
    ("save unfitted naive", lambda c: sd.NaivePredictor().save(c.tmp / "x.npz"), NotFittedError, r"not fitted yet"),
    ("save unfitted n4sid", lambda c: N4SID().save(c.tmp / "x.npz"), NotFittedError, r"not fitted yet"),
    ("save unfitted deep", lambda c: sd.DeepDynamicalModel().save(c.tmp / "x.npz"), NotFittedError, r"not fitted yet"),
    ("save missing folder", lambda c: c.n4.save(c.tmp / "no" / "such" / "m.npz"), FileNotFoundError,
     r"cannot save the model to .*m.npz'?: the folder .* does not exist"),
    ("save path None", lambda c: c.n4.save(None), TypeError, r"path must be a str or os.PathLike file name, got NoneType"),
    ("load missing file", lambda c: sd.load(c.tmp / "missing.npz"), FileNotFoundError, r"no model file at .*missing.npz"),
    ("load path int", lambda c: sd.load(3), TypeError, r"path must be a str or os.PathLike file name, got int"),
    ("load not an archive", lambda c: sd.load(c.tmp / "garbage.npz"), ModelFormatError,
     r"garbage.npz is not a sysid_deep model file \(not an .npz archive, or truncated\)"),
    ("load a data file", lambda c: sd.load(c.data_file), ModelFormatError,
     r"data.npz is a data file \(arrays .*\), not a model: read it with sysid_deep.IdData.load"),
    ("load a folder", lambda c: sd.load(c.tmp), ModelFormatError, r"is a folder, not a sysid_deep model file"),
    # -- deep model methods before fit ------------------------------------------------------------
    ("casadi_functions unfitted", lambda c: sd.DeepDynamicalModel().casadi_functions(), NotFittedError, r"not fitted yet"),
    ("linearize unfitted", lambda c: sd.DeepDynamicalModel().linearize(np.zeros(2)), NotFittedError, r"not fitted yet"),
    ("encode unfitted", lambda c: sd.DeepDynamicalModel().encode(c.sig), NotFittedError, r"not fitted yet"),
    ("decode unfitted", lambda c: sd.DeepDynamicalModel().decode(np.zeros((1, 2))), NotFittedError, r"not fitted yet"),
    ("n4sid ss unfitted", lambda c: N4SID().ss, NotFittedError, r"not fitted yet"),
]


def test_table_is_large_and_ids_unique():
    ids = [row[0] for row in CASES]
    assert len(ids) == len(set(ids))
    assert len(CASES) >= 30


@pytest.mark.parametrize("case, call, exc, match", CASES, ids=[row[0] for row in CASES])
def test_bad_input(c, case, call, exc, match):
    # every error is a ValueError or a TypeError (NotFittedError is both, FileNotFoundError
    # is the one OSError: a missing file is not bad input in the same sense)
    assert issubclass(exc, (ValueError, TypeError, FileNotFoundError))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        with pytest.raises(exc, match=match):
            call(c)


# -- the command line: the same errors as one line on stderr, exit status 2 -------------------
CLI_CASES = [
    ("missing data file", lambda c: ["identify", str(c.tmp / "none.npz"), "--method", "naive", "-o", str(c.tmp / "m.npz")],
     r"no such data file: .*none.npz"),
    ("unknown method", lambda c: ["identify", str(c.data_file), "--method", "arx", "-o", str(c.tmp / "m.npz")],
     r"argument --method: invalid choice: 'arx'"),
    ("option for another method", lambda c: ["identify", str(c.data_file), "--method", "naive", "--order", "2",
                                             "-o", str(c.tmp / "m.npz")],
     r"--order does not apply to --method naive"),
    ("order zero", lambda c: ["identify", str(c.data_file), "--method", "n4sid", "--order", "0", "-o", str(c.tmp / "m.npz")],
     r"argument --order: invalid orders '0': orders start at 1, got 0"),
    ("horizons backwards", lambda c: ["compare", str(c.data_file), str(c.model_file), "--horizons", "5-1"],
     r"invalid horizons '5-1': range 5-1 runs backwards"),
    ("not a model file", lambda c: ["compare", str(c.data_file), str(c.tmp / "garbage.npz")],
     r"garbage.npz is not a sysid_deep data or model file"),
    ("no data file", lambda c: ["compare", str(c.model_file), str(c.model_file)],
     r"compare takes one data file and one or more model files .*: none is a data file"),
    ("save to a missing folder", lambda c: ["identify", str(c.data_file), "--method", "naive",
                                            "-o", str(c.tmp / "no" / "m.npz")],
     r"the folder .* does not exist"),
]


@pytest.mark.parametrize("case, argv, match", CLI_CASES, ids=[row[0] for row in CLI_CASES])
def test_cli_bad_input(c, capsys, case, argv, match):
    assert cli_main(argv(c)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sysid-deep: error: ") and "\n" not in err
    assert re.search(match, err), err


def test_no_assert_statements_in_the_package():
    """Validation uses exceptions: ``python -O`` must not change what is checked."""
    import ast

    root = os.path.dirname(sd.__file__)
    found = []
    for folder, _, files in os.walk(root):
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                with open(path, encoding="utf-8") as fh:
                    tree = ast.parse(fh.read(), path)
                found += [f"{os.path.relpath(path, root)}:{n.lineno}" for n in ast.walk(tree) if isinstance(n, ast.Assert)]
    assert not found, f"assert statements in the package: {found}"


@pytest.mark.parametrize("bad, match", [
    (None, "x must be a numeric array, got NoneType"), ("1.5", "x must be a numeric array, got str"),
    ({"a": 1}, "x must be a numeric array, got dict"), (np.ones(2) * 1j, "real values: dtype complex128"),
    (np.array(["a"]), "real values: dtype <U1"), (np.array(["2020-01-01"], dtype="datetime64[D]"), "datetime64"),
    ([[1, 2], [3]], "x must be a numeric array of real values"),
])
def test_check_real_array_refuses_what_would_be_converted_silently(bad, match):
    from sysid_deep.checks import check_real_array

    with pytest.raises(TypeError, match=re.escape(match) if "<" in match else match):
        check_real_array(bad, "x")


def test_check_real_array_copies_only_when_asked():
    from sysid_deep.checks import check_real_array

    x, ints = np.arange(4.0), np.arange(4)
    assert check_real_array(x, "x") is x
    assert not np.shares_memory(check_real_array(x, "x", copy=True), x)
    out = check_real_array(ints, "x")
    assert out.dtype == np.float64 and np.array_equal(out, ints)
