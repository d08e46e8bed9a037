"""sysid_deep.reproduction beyond the CLI smoke run: parallel jobs change nothing but time."""

import collections
import operator
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import readout, reproduction
from sysid_deep.machine import describe
from sysid_deep.paper import VARIANTS


def _numbers(metrics):
    keys = ("seed", "fit_percent", "costs", "state_error", "peak_ratio", "feature_r2", "scored_t0")
    return [tuple(r[k] for k in keys) for r in metrics["per_seed"]]


KW = {"seeds": [0, 1], "quick": True, "max_iter": 5, "verbose": 0}
# at the quick scale (80 frames) N4SID's first estimate of A can be unstable and is
# re-estimated, with a warning for the user; here the runs' numbers are what is checked
QUICK_N4SID = pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")


@QUICK_N4SID
def test_parallel_jobs_give_the_serial_results(tmp_path):
    # each identification is a job of its own, in another order and another process than
    # in the serial run; three seeds on two workers, so the jobs of a seed are split
    kw = {**KW, "seeds": [0, 1, 2]}
    serial = reproduction.run("pendulum", out=tmp_path / "serial", n_jobs=1, figures=False, **kw)
    parallel = reproduction.run("pendulum", out=tmp_path / "parallel", n_jobs=2, figures=False, **kw)
    assert _numbers(parallel) == _numbers(serial)  # bit for bit, in seed order
    assert parallel["fit_percent"] == serial["fit_percent"] and parallel["table1"] == serial["table1"]
    assert [r["seed"] for r in serial["per_seed"]] == [0, 1, 2]
    for metrics, n_jobs in ((serial, 1), (parallel, 2)):
        assert metrics["run"]["n_jobs"] == n_jobs
        # recorded by the library's one description of the machine
        assert set(metrics["run"]["machine"]) == set(describe()) and metrics["run"]["machine"]["cores"] == os.cpu_count()
        assert metrics["cpu_time_s"]["methods"] == list(VARIANTS)
        # the run's CPU time counts every identification and every seed's scoring
        seeds = metrics["per_seed"]
        assert all(s["scoring_cpu_s"] > 0 and s["cpu_time_s"]["joint"] > 0 for s in seeds)
        assert metrics["run"]["cpu_s"] == pytest.approx(
            sum(sum(s["cpu_time_s"].values()) + s["scoring_cpu_s"] for s in seeds))


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_schedule_runs_jobs_added_while_it_runs(n_jobs):
    queue = collections.deque((k, operator.mul, (k, 10)) for k in range(4))
    seen = []
    for key, result in reproduction._schedule(queue, n_jobs):
        seen.append((key, result))
        if key == 1:
            queue.appendleft(("after 1", operator.add, (key, 100)))
    assert sorted(seen, key=str) == sorted([(k, 10 * k) for k in range(4)] + [("after 1", 101)], key=str)
    if n_jobs == 1:  # in this process, in the queue's order: the added job goes first
        assert [key for key, _ in seen] == [0, 1, "after 1", 2, 3]


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_schedule_raises_a_jobs_error(n_jobs):
    queue = collections.deque([(0, operator.mul, (2, 3)), (1, operator.truediv, (1, 0))])
    with pytest.raises(ZeroDivisionError):
        list(reproduction._schedule(queue, n_jobs))


def test_parallel_run_draws_the_figures_from_a_workers_models(tmp_path):
    pytest.importorskip("matplotlib")
    metrics = reproduction.run("pendulum", out=tmp_path, n_jobs=2, figures=True, **KW)
    assert "latent.png" in metrics["figures"] and "frames_1.png" in metrics["figures"]
    for name in metrics["figures"]:
        assert (tmp_path / "pendulum" / name).stat().st_size > 1000


@QUICK_N4SID
def test_state_error_of_the_reproduction(tmp_path, monkeypatch):
    scored = {}  # seed -> the models scored (n_jobs=1: scored in this process)
    score = reproduction._score
    monkeypatch.setattr(reproduction, "_score", lambda experiment, n_frames, seed, models: (
        scored.setdefault(seed, (n_frames, models)), score(experiment, n_frames, seed, models))[1])
    metrics = reproduction.run("tile", out=tmp_path, n_jobs=1, figures=False, **KW)
    reader = readout.tile_readout()
    assert metrics["state_unit"] == "px"
    for seed in metrics["per_seed"]:
        n_frames, models = scored[seed["seed"]]
        test, state = reproduction._record("tile", n_frames, seed["seed"], "test", return_state=True)
        t0, true = seed["scored_t0"], reader.from_state(state)
        # p = 0 reads back the true frames: the readout's own error, below the grid's half step
        eps = reader.error(reader(test.frames), true)
        naive = seed["state_error"]["naive"]
        assert eps.max() < 0.25 and naive["rms"][0] == np.sqrt(np.mean(eps[t0:] ** 2))
        # the naive p-step prediction is frame t - p, so its error at t is the distance the
        # tile moved in p steps, d_t = |s_t - s_(t-p)|, give or take the readout's error on
        # frame t - p (triangle inequality): the median and the RMS of the errors are each
        # within eps.max() of those of d (both are 1-Lipschitz in the sup norm)
        for p in range(1, 9):
            d = np.linalg.norm(true[t0:] - true[t0 - p:len(true) - p], axis=1)
            assert abs(naive["median"][p] - np.median(d)) <= eps.max()
            assert abs(naive["rms"][p] - np.sqrt(np.mean(d ** 2))) <= eps.max()
        assert seed["peak_ratio"]["naive"] == [1.0] * 9
        # The defaults' output disturbance correction adds c_p times the residual of frame
        # t - p to the p-step frame: the reported errors are those of the corrected frames,
        # and equal the uncorrected model's (without_disturbance) exactly where nothing is
        # added, at p = 0 (the reconstruction) and where c_p = 0.
        for name in ("joint", "separate", "n4sid"):
            model = models[name]
            coef = model.disturbance_coef_
            assert model.output_disturbance == "persistent" and coef[0] > 0, name
            res = sd.compare(test, model, model.without_disturbance(), names=["corrected", "plain"],
                             horizons=range(9), state=state, readout=reader)
            assert res.t0 == t0
            for stat in ("rms", "median"):
                corrected, plain = res.state_error["corrected"][stat], res.state_error["plain"][stat]
                assert seed["state_error"][name][stat] == corrected.tolist(), (name, stat)
                same = np.array([p == 0 or coef[p - 1] == 0 for p in range(9)])
                assert np.array_equal(corrected[same], plain[same]), (name, stat)
        # The quadratic map is fitted on the training record and scored on the test record,
        # so its R^2 is below the test record's own least-squares map's (in-sample on the
        # test record: the best any quadratic map of these features can do there, itself
        # at most 1). Strictly below, since the two records' maps differ; a map fitted on
        # the test record itself (how it was scored before) reaches it. No lower bound: 80
        # training frames cover part of the tile's range and the map extrapolates (below -1
        # on tile seeds 2 and 3 at this scale, -8 on a pendulum seed).
        for name, r2 in seed["feature_r2"].items():
            best = readout.feature_r2(models[name].encode(test), reader.structure_target(state))
            assert np.isfinite(r2) and r2 < best <= 1.0, (name, r2, best)
    summary = metrics["state_error"]["joint"]["rms"]
    per_seed = [seed["state_error"]["joint"]["rms"] for seed in metrics["per_seed"]]
    # per horizon over the seeds (a list comparison would be lexicographic)
    assert summary == {"median": np.median(per_seed, axis=0).tolist(), "min": np.min(per_seed, axis=0).tolist(),
                       "max": np.max(per_seed, axis=0).tolist()}


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_n_jobs(tmp_path, bad):
    with pytest.raises(ValueError, match="n_jobs must be None or an int >= 1"):
        reproduction.run("pendulum", quick=True, out=tmp_path, n_jobs=bad, figures=False, verbose=0)


@pytest.mark.parametrize("seeds", [[], ()])
def test_empty_seeds(tmp_path, seeds):
    with pytest.raises(ValueError, match="seeds must name at least one seed"):
        reproduction.run("pendulum", seeds=seeds, quick=True, out=tmp_path, figures=False, verbose=0)


@pytest.mark.parametrize("seeds", [[0, 0], [0, 1, 1]])
def test_repeated_seeds_are_refused_before_any_work(tmp_path, monkeypatch, seeds):
    def no_fit(*args):
        raise AssertionError("a model was identified before the seeds were checked")

    monkeypatch.setattr(reproduction, "_fit", no_fit)
    with pytest.raises(ValueError, match=r"seeds must be distinct, got \[0, (0|1, 1)\]"):
        reproduction.run("pendulum", seeds=seeds, quick=True, out=tmp_path, figures=False, n_jobs=1, verbose=0)


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_progress_moves_within_a_seed(tmp_path, capsys, monkeypatch, n_jobs):
    # the bar counts trainings (deep variants x restarts), reported by the workers as each
    # identification ends, in-process or from joblib's worker processes
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)  # no tqdm: plain lines, one per model
    reproduction.run("pendulum", out=tmp_path, n_jobs=n_jobs, figures=False, n_restarts=1,
                     **{**KW, "verbose": 1})
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("seed ")]
    got = [(int(line.split(":")[0].split()[1]), line.split(": ")[1].split()[0]) for line in lines]
    assert sorted(got) == sorted((seed, label) for seed in (0, 1) for label in VARIANTS)
    if n_jobs == 1:
        # a variant for every seed, then the next: the deep ones longest first, so that
        # the last jobs to end are short and no worker waits for another at the end
        assert sorted(reproduction.ORDER) == sorted(VARIANTS)
        assert got == [(seed, label) for label in reproduction.ORDER for seed in (0, 1)]


def test_the_reproduction_page_shows_what_its_committed_metrics_give():
    # docs/reproduction.md's tables are validation/report.py's output for the committed
    # metrics files, pasted: they cannot drift apart (nor can report.py break unseen)
    root = Path(__file__).resolve().parents[1]
    files = [str(root / "docs" / "figures" / f"{e}_metrics.json") for e in ("pendulum", "tile")]
    out = subprocess.run([sys.executable, str(root / "validation" / "report.py"), *files],
                         capture_output=True, text=True, check=True).stdout
    assert out.rstrip("\n") in (root / "docs" / "reproduction.md").read_text()
