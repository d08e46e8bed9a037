"""The paper's two experiments with and without ``output_disturbance="persistent"``, or ``shrinkage="mean"`` (issue 12).

Would the output disturbance model be a better default? The rule (docs/design.md):
a default changes only when measured better, or equal and cheaper, on the paper's two
experiments and not worse on the suite's other systems. This script measures the first
half: every variant of the reproduction (``sysid_deep.paper.VARIANTS``: the defaults
``joint`` and ``separate``, the paper's recipe ``joint_paper`` and ``separate_paper``,
N4SID) is fitted once with ``output_disturbance="persistent"``, with the reproduction's
settings, records and seeds, and scored on the test record with and without its
coefficients (the same fitted model, so the two differ only by the correction): FIT_p,
the state read back from the predicted frames (RMS and median error), and the paper's
costs V_P and V_R on the training record. N4SID gets the same correction, so that the
comparison is like for like. It does not touch the committed reproduction.

``--setting shrinkage``: the same for ``shrinkage="mean"`` (the shrinkage towards the mean
training frame): each variant fitted as the reproduction fits it (the defaults with their
correction), and scored as it is and with ``model.with_shrinkage(train)`` (the fit with
the setting, bit for bit, without training again); N4SID and naive get it too.

Usage::

    # reduced scale: the reproduction's budget, seeds 0 and 1
    nice python validation/disturbance_paper.py --experiments pendulum tile --seeds 2 --out results/disturbance_paper.json
    # the shrinkage, on the defaults, N4SID and naive
    nice python validation/disturbance_paper.py --setting shrinkage --variants joint separate n4sid naive --seeds 2 --out results/shrinkage_paper.json
    # smoke run
    python validation/disturbance_paper.py --quick --out /tmp/dp.json
"""

import argparse
import json
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import sysid_deep as sd  # noqa: E402
from sysid_deep import readout  # noqa: E402
from sysid_deep.machine import describe  # noqa: E402
from sysid_deep.paper import DEEP_VARIANTS, EXPERIMENTS, HORIZONS, VARIANTS  # noqa: E402
from sysid_deep.reproduction import READOUTS, _fit, _record, _settings  # noqa: E402

#: the variants measured: every model of the reproduction with the setting (naive has no
#: output_disturbance)
MEASURED = DEEP_VARIANTS + ("n4sid",)
#: --setting: the suffix of the labels of the models with it
SUFFIX = {"output_disturbance": " persistent", "shrinkage": " shrinkage=mean"}


def measure(experiment, seed, quick, max_iter=None, n_restarts=None, setting="output_disturbance",
            variants=MEASURED):
    """One seed of one experiment: each variant scored with (``"<label> persistent"``, or ``"<label>
    shrinkage=mean"``) and without ``setting``."""
    _, n_frames, training = _settings(experiment, quick, n_restarts, max_iter)
    train = _record(experiment, n_frames, seed, "train")
    test, state = _record(experiment, n_frames, seed, "test", return_state=True)
    persistent = {"output_disturbance": "persistent"} if setting == "output_disturbance" else {}
    models, times, coef = {}, {}, {}
    for label in variants:
        t = time.perf_counter()
        if label in DEEP_VARIANTS:
            model = _fit(experiment, n_frames, {**training, **persistent}, seed, label, 0)[0]
        else:
            method, extra = VARIANTS[label]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # N4SID's stability re-estimation
                model = sd.identify(train, method, **{**extra, **persistent})
        times[label] = time.perf_counter() - t
        if setting == "output_disturbance":
            plain = model.without_disturbance()
            coef[label] = model.disturbance_coef_.tolist()
        else:
            plain, model = model, model.with_shrinkage(train)
            coef[label] = model.shrinkage_coef_.tolist()
        models[label], models[label + SUFFIX[setting]] = plain, model
    if "naive" not in models:
        models["naive"] = sd.identify(train, "naive")
    cmp = sd.compare(test, *models.values(), horizons=HORIZONS, names=list(models), state=state,
                     readout=getattr(readout, READOUTS[experiment])()).to_dict()
    return {"experiment": experiment, "seed": seed, "fit_percent": cmp["fit_percent"],
            "state_error": cmp["state_error"], "state_unit": cmp["state_unit"], "coef": coef,
            "costs_train": {k: sd.costs(m, train) for k, m in models.items() if not k.startswith("naive")},
            "wall_time_s": times}


def summary(records):
    """Medians over seeds, per experiment: FIT_p, state error RMS, V_P, V_R."""
    out = {}
    for exp in sorted({r["experiment"] for r in records}):
        rows = [r for r in records if r["experiment"] == exp]
        med = lambda get: {k: np.median([get(r, k) for r in rows], axis=0).tolist() for k in rows[0]["fit_percent"]}  # noqa: E731
        out[exp] = {"seeds": [r["seed"] for r in rows],
                    "fit_percent": med(lambda r, k: r["fit_percent"][k]),
                    "state_rms": med(lambda r, k: r["state_error"][k]["rms"]),
                    "costs_train": {k: {c: float(np.median([r["costs_train"][k][c] for r in rows])) for c in ("V_P", "V_R")}
                                    for k in rows[0]["costs_train"]}}
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--experiments", nargs="+", default=["pendulum", "tile"], choices=list(EXPERIMENTS))
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--max-iter", type=int, default=None)
    p.add_argument("--restarts", type=int, default=None)
    p.add_argument("--setting", choices=list(SUFFIX), default="output_disturbance")
    p.add_argument("--variants", nargs="+", default=list(MEASURED), choices=list(VARIANTS),
                   help="the reproduction's variants to measure (naive is always scored)")
    p.add_argument("--out", default=os.path.join("results", "disturbance_paper.json"))
    a = p.parse_args(argv)
    records = []
    if os.path.exists(a.out):  # resume: the (experiment, seed) already measured are kept
        with open(a.out) as fh:
            records = json.load(fh)["records"]
    done = {(r["experiment"], r["seed"]) for r in records}
    machine = describe()
    for exp in a.experiments:
        for seed in range(a.first_seed, a.first_seed + a.seeds):
            if (exp, seed) in done:
                continue
            records.append(measure(exp, seed, a.quick, a.max_iter, a.restarts, a.setting, a.variants))
            r = records[-1]
            print(time.strftime("%H:%M:%S"), exp, seed, ", ".join(
                f"{k} FIT_1 {v[1]:.2f} FIT_8 {v[8]:.2f}" for k, v in r["fit_percent"].items()), flush=True)
            with open(a.out, "w") as fh:
                command = " ".join(["python validation/disturbance_paper.py", *(sys.argv[1:] if argv is None else argv)])
                json.dump({"command": command,
                           "machine": machine, "records": records, "summary": summary(records)}, fh, indent=1)
    print(json.dumps(summary(records), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
