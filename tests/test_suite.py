"""The suite of image systems: records of the stated shapes, inputs in range, determinism by seed."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sysid_deep import suite
from sysid_deep.suite import SYSTEMS, ball_in_box, load_system, render_ball

GYM = ("gym-pendulum", "mountain-car", "acrobot")
N = 24  # frames per record: enough to see the excitation switch, cheap to render


@pytest.fixture(scope="module")
def records():
    pytest.importorskip("gymnasium")
    return {name: load_system(name, seed=3, n_frames=N) for name in SYSTEMS}


@pytest.mark.parametrize("name", list(SYSTEMS))
def test_records_have_the_stated_shapes_inputs_and_sample_time(records, name):
    spec = SYSTEMS[name]
    train, val, test = records[name]
    lo, hi = spec.u_range
    for d in (train, val, test):
        assert d.frames.shape == (N,) + spec.frame_shape
        assert d.u.shape == (N, len(spec.u_names)) and d.u_names == spec.u_names
        assert d.Ts == pytest.approx(spec.Ts)
        assert d.frames.min() >= 0.0 and d.frames.max() <= 1.0
        # the background is dark, the object bright (the paper's convention)
        assert np.median(d.frames) < 0.05 and d.frames.max() > 0.4
        assert np.all(d.u >= lo) and np.all(d.u <= hi)
    # three independent records
    assert not np.array_equal(train.u, val.u) and not np.array_equal(val.u, test.u)


@pytest.mark.parametrize("name", GYM)
def test_gym_inputs_are_multilevel_over_the_range(records, name):
    u = np.concatenate([d.u[:, 0] for d in records[name]])
    lo, hi = SYSTEMS[name].u_range
    # held levels: far fewer distinct values than samples, yet spread over the range
    assert len(np.unique(u)) < len(u) / 2
    assert u.min() < lo + 0.5 * (hi - lo) < u.max()
    if name == "acrobot":
        assert set(np.unique(u)) <= {-1.0, 0.0, 1.0}


def test_gym_frames_move_with_the_input(records):
    # driven plants move: most consecutive frames differ (a swing's turning point can
    # leave two frames the same at this resolution)
    for name in GYM:
        change = np.abs(np.diff(records[name][0].frames, axis=0)).sum(axis=(1, 2))
        assert np.mean(change > 0) > 0.75, name


@pytest.mark.parametrize("name", ["ball", "tile", "acrobot"])
def test_deterministic_by_seed(records, name):
    again = load_system(name, seed=3, n_frames=N)
    for a, b in zip(records[name], again):
        np.testing.assert_array_equal(a.frames, b.frames)
        np.testing.assert_array_equal(a.u, b.u)
    other = load_system(name, seed=4, n_frames=N)[0]
    assert not np.array_equal(other.frames, records[name][0].frames)


def test_ball_integration_matches_an_accurate_ode_solver():
    data, state = ball_in_box(40, seed=1, return_state=True)
    F = 0.25 * data.u
    gamma = 0.25 * data.Ts / 0.1
    s = state[0]
    for k in range(39):
        sol = solve_ivp(lambda t, x: suite._ball_deriv(x, F[k], gamma), (0, data.Ts), s, rtol=1e-11, atol=1e-12)
        s = sol.y[:, -1]
        # RK4 with h = Ts/10 has a local error O(h^5) ~ 1e-7 here; errors add over 39 steps
        np.testing.assert_allclose(state[k + 1], s, atol=2e-6)
        s = state[k + 1]
    # the repelling walls keep the ball inside the box
    assert 0 < state[:, :2].min() and state[:, :2].max() < 1


def test_ball_frames_are_centred_on_the_ball():
    data, state = ball_in_box(30, seed=2, return_state=True)
    g = np.linspace(0, 1, 25)
    w = data.frames / data.frames.sum(axis=(1, 2), keepdims=True)
    centroid = np.stack([(w.sum(axis=1) * g).sum(axis=1), (w.sum(axis=2) * g).sum(axis=1)], axis=1)
    # the paraboloid is symmetric: its centroid is the centre while it is inside the frame
    inside = np.all((state[:, :2] > 0.22) & (state[:, :2] < 0.78), axis=1)
    assert inside.sum() > 5
    np.testing.assert_allclose(centroid[inside], state[inside, :2], atol=0.01)
    np.testing.assert_array_equal(render_ball([[0.5, 0.5]])[0, 12, 12], 1.0)


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"name": "cartpole"}, ValueError, "name must be one of"),
    ({"name": "ball", "seed": -1}, ValueError, "seed must be an int >= 0"),
    ({"name": "ball", "seed": 1.5}, TypeError, "seed must be an int"),
    ({"name": "ball", "n_frames": 1}, ValueError, "n_frames must be an int >= 2"),
])
def test_bad_input(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        load_system(**kwargs)


ROOT = __import__("os").path.dirname(__import__("os").path.dirname(__import__("os").path.abspath(__file__)))


def s_commit(record):
    """The commit text of a stamped record, as run blocks spell it."""
    return record["commit"] + ("+dirty" if record["dirty"] else "")


def _run_script(args, tmp_path):
    import os
    import subprocess
    import sys

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_suite_script_quick_writes_the_table_floors_and_noise_curves(tmp_path):
    import json
    import os

    # two worker processes: each (system, seed) task writes its own cache file
    _run_script(["validation/suite.py", "--quick", "--part", "all", "--systems", "ball", "tile", "--jobs", "2",
                 "--noise-systems", "ball", "--records", str(tmp_path / "records.json"),
                 "--out", str(tmp_path), "--cache", str(tmp_path / "cache"), "--deepsi", str(tmp_path / "none")],
                tmp_path)
    result = json.loads((tmp_path / "suite.json").read_text())
    for name in ("ball", "tile"):
        fit = result["table"][name]["fit_percent"]
        assert set(fit) == {"joint", "joint+val", "n4sid", "naive"}
        assert all(len(v["median"]) == 9 and v["n_seeds"] == 1 for v in fit.values())
        # the previous frame reconstructs the current one exactly (p = 0)
        assert fit["naive"]["median"][0] == pytest.approx(100.0)
        floors = result["floors"][name]
        # scored on the table's steps: the naive FIT_1 is the table's
        assert floors["naive_1"] == pytest.approx(fit["naive"]["median"][1], abs=1e-9)
        # every deep and N4SID prediction lies in the training PCA's affine subspace, and the
        # orthogonal projection is its closest point to each frame: no p can beat it
        for method in ("joint", "joint+val", "n4sid"):
            assert max(fit[method]["median"]) <= floors["pca"] + 1e-9
        assert (tmp_path / "figures" / f"suite_{name}.png").is_file()
    # with noisy frames the predictions lie in the PCA subspace fitted to the noisy training
    # frames: no model, nor the projection of the noisy frame, comes closer to the clean one
    # than the clean frame's own projection
    noise = result["noise"]["ball"]["fit_clean"]
    bound = noise["bound: PCA subspace, clean frame"]
    assert set(bound) == {"0.05", "0.2", "0.5", "1"}
    for level, b in bound.items():
        for method in ("joint+val", "denoising", "n4sid", "PCA projection of the noisy frame"):
            assert max(noise[method][level]["median"]) <= b["median"][0] + 1e-9
    page = (tmp_path / "suite.md").read_text()
    assert "### `ball` (1 seeds: 0)" in page and "Regenerate:" in page and "the floors" in page
    # the compact records hold everything the page reads: rebuilt from them alone (no cache),
    # the page is the same but for the command that regenerates it
    records = json.loads((tmp_path / "records.json").read_text())
    cached = sorted(f for f in os.listdir(tmp_path / "cache") if f != "runs.json")
    assert sum(len(v) for v in records["records"].values()) == len(cached)
    (run,) = records["runs"]
    assert run["computed"] == len(cached) and run["machine"]["cores"] == os.cpu_count() and "--quick" in run["command"]
    _run_script(["validation/suite.py", "--from-records", str(tmp_path / "records.json"), "--out", str(tmp_path / "re"),
                 "--deepsi", str(tmp_path / "none")], tmp_path)
    rebuilt = (tmp_path / "re" / "suite.md").read_text()

    def body(text):
        return [line for line in text.splitlines() if not line.startswith("Regenerate:")]

    assert body(rebuilt) == body(page) and "Regenerate: `python validation/suite.py --from-records" in rebuilt
    assert (tmp_path / "re" / "figures" / "suite_ball.png").is_file()
    # a part run from an empty cache adds to the records file (it does not replace it): the check
    # retrains the ball's table models, and the same code gives the same rows bit for bit
    _run_script(["validation/suite.py", "--quick", "--part", "check", "--systems", "ball", "--out", str(tmp_path / "c"),
                 "--cache", str(tmp_path / "cache2"), "--records", str(tmp_path / "records.json"),
                 "--deepsi", str(tmp_path / "none")], tmp_path)
    merged = json.loads((tmp_path / "records.json").read_text())
    assert {k: len(v) for k, v in merged["records"].items()} == {**{k: len(v) for k, v in records["records"].items()},
                                                               "check": 1}
    assert merged["runs"][:1] == records["runs"] and len(merged["runs"]) == 2
    # every record says its scale and run; the check says the commit it ran at, and the page prints it
    assert all(r["quick"] is True and r["run"] == run["started"] for v in records["records"].values() for r in v)
    (check,) = merged["records"]["check"]
    assert s_commit(check) == merged["runs"][1]["commit"]
    assert (f"`ball` seed 0 (commit {merged['runs'][1]['commit']}) give these rows bit for bit"
            in (tmp_path / "c" / "suite.md").read_text())


def test_suite_script_quick_measures_the_p1_floor_over_pca_components(tmp_path):
    import json

    common = ["--quick", "--systems", "ball", "--noise-systems", "ball", "--out", str(tmp_path),
              "--cache", str(tmp_path / "cache"), "--deepsi", str(tmp_path / "none")]
    for part in ("floors", "components", "noise-components", "disturbance", "horizon", "shrink", "shrinkage",
                 "noise-remedies"):
        _run_script(["validation/suite.py", "--part", part, *common], tmp_path)
    result = json.loads((tmp_path / "suite.json").read_text())
    floors = result["floors"]["ball"]
    pca = {int(k): v for k, v in floors["pca_k"].items()}
    # nested subspaces: the orthogonal projection's error cannot grow with k, nor the
    # training residual's share of the one-step change
    assert list(pca.values()) == sorted(pca.values()) and pca[50] == pytest.approx(floors["pca"], abs=1e-9)
    ratio = [floors["train_residual_over_previous"][str(k)] for k in pca]
    assert ratio == sorted(ratio, reverse=True)
    # the auto rule's k is the first whose training residual is at most 0.1 of the change
    record = json.loads((tmp_path / "cache" / "floors_ball_0.json").read_text())
    curve = np.asarray(record["train_residual_over_previous_curve"])
    assert record["auto_components"] == int(np.flatnonzero(curve <= 0.1)[0]) + 1
    assert curve[49] == pytest.approx(record["train_residual_over_previous"]["50"], rel=1e-9)
    # every prediction of a model through k components lies in the k-component PCA
    # subspace: none beats that projection at any p, the reconstruction (p = 0) included
    comps = result["components"]["ball"]["fit_percent"]
    for k in (50, 100):
        assert max(comps[f"joint pca_components={k}"]["median"]) <= pca[k] + 1e-9
    noise = result["noise_components"]["ball"]
    assert set(noise) == {"0.05", "1"}
    for level in noise.values():
        score = {k: np.mean(v["median"][1:]) for k, v in level["fit_val"].items()}
        # select's rule: the first candidate within 0.1 of the best validation score
        first = next(k for k, v in score.items() if v >= max(score.values()) - 0.1)
        assert level["chosen"] == [first]
    # the disturbance model changes no reconstruction (p = 0) and no horizon whose coefficient is 0
    # (each model of the study: the deep ones and N4SID, which gets the same correction)
    record = json.loads((tmp_path / "cache" / "disturbance_ball_0.json").read_text())
    assert set(record["coef"]) == {"joint", "joint+val", "n4sid"}
    for label, coef in record["coef"].items():
        plain, persistent = record["fit_percent"][label], record["fit_percent"][f"{label} persistent"]
        assert plain[0] == persistent[0] and coef[0] > 0
        assert all(plain[p] == persistent[p] for p in range(1, 9) if coef[p - 1] == 0)
    # the loss horizon's two choices follow select's rule on their own scores, and report the chosen fit
    record = json.loads((tmp_path / "cache" / "horizon_ball_0.json").read_text())
    for choice, scores in (("chosen on validation", record["fit_val"]), ("chosen on a split of the training record",
                                                                       record["fit_split"])):
        mean = {k: np.mean(v) for k, v in scores.items()}
        first = next(k for k, v in mean.items() if v >= max(mean.values()) - 0.1)
        assert record["chosen"][choice] == first and record["fit_percent"][choice] == record["fit_percent"][first]
    # the shrink reuses the horizon study's default model (the same fit, read back bit for bit), and
    # leaves the reconstruction (p = 0) as it is
    shrink = json.loads((tmp_path / "cache" / "shrink_ball_0.json").read_text())
    assert shrink["fit_percent"]["joint"] == record["fit_percent"]["joint loss_horizon=4"]
    for label in ("joint", "n4sid"):
        assert shrink["fit_percent"][f"{label} shrunk to the mean frame"][0] == shrink["fit_percent"][label][0]
    # the option's study reads the disturbance study's trained models back (bit for bit the same
    # predictions) and scores every family with and without the shrinkage; it leaves p = 0 as it is
    option = json.loads((tmp_path / "cache" / "shrinkage_ball_0.json").read_text())
    dist = json.loads((tmp_path / "cache" / "disturbance_ball_0.json").read_text())
    for label in ("joint", "joint+val", "n4sid"):
        assert option["fit_percent"][label] == dist["fit_percent"][f"{label} persistent"]
    for label in ("joint", "joint+val", "n4sid", "naive"):
        assert option["fit_percent"][label + " shrinkage=mean"][0] == option["fit_percent"][label][0]
        assert all(0 <= a <= 1 for a in option["weights"][label])
    # the noise remedies' joint+val is the components study's 50-component model on the same noisy records
    for level in ("0.05", "1"):
        remedy = json.loads((tmp_path / "cache" / f"noiseremedy_ball_0_{level}.json").read_text())
        comp = json.loads((tmp_path / "cache" / f"noisecomp_ball_0_{level}.json").read_text())
        assert remedy["fit_clean"]["joint+val"] == comp["fit_clean"]["joint+val pca_components=50"]
        for label, coef in remedy["coef"].items():
            own = remedy["fit_clean"][f"{label} without the correction"]
            assert all(own[p] == remedy["fit_clean"][label][p] for p in [0] + [p for p in range(1, 9) if not coef[p - 1]])
        # every deep model is also scored with the observer, its gain in [0, 1]; N4SID has its own Kalman filter
        gains = remedy["observer_gain"]
        assert set(gains) == {f"{k} observer=scalar" for k in remedy["wall_time_s"] if k in
                              ("joint+val", "denoising", "denoising at twice the noise", "joint+val pca_components=10")}
        assert all(0 <= k <= 1 for k in gains.values()) and "n4sid observer=scalar" not in remedy["fit_clean"]
    page = (tmp_path / "suite.md").read_text()
    assert "## Shrinkage towards the mean frame (the option)" in page
    assert "## What limits the relative degradation under noise" in page
    assert "## The p = 1 floor" in page and "chosen on validation" in page and "## An output disturbance" in page
    assert "## A loss horizon chosen from the data" in page and "## Shrinking to the mean frame" in page


def test_committed_suite_page_is_what_its_records_give(tmp_path):
    import json
    import os

    # docs/suite.md is generated from committed data only, so it cannot drift from it
    records = json.loads(open(os.path.join(ROOT, "docs", "figures", "suite_records.json")).read())
    table = records["records"]["table"]
    for name in SYSTEMS:
        rows = [r for r in table if r["system"] == name]
        assert sorted(r["seed"] for r in rows) == [0, 1, 2, 3, 4]  # the issue's 5 seeds
        for r in rows:
            assert set(r["fit_percent"]) == {"joint", "joint+val", "n4sid", "naive"}
            assert all(len(v) == 9 for v in r["fit_percent"].values()) and set(r["wall_time_s"]) == set(r["fit_percent"])
    assert all({"cpu", "cores", "features", "load"} <= set(run["machine"]) for run in records["runs"])
    _run_script(["validation/suite.py", "--from-records", "--out", str(tmp_path)], tmp_path)
    committed = open(os.path.join(ROOT, "docs", "suite.md")).read()
    assert (tmp_path / "suite.md").read_text() == committed


@pytest.mark.slow
def test_deepsi_benchmark_quick_scores_every_model_on_the_same_steps(tmp_path):
    import json

    pytest.importorskip("deepSI")
    out = tmp_path / "bench.json"
    _run_script(["benchmarks/bench_deepsi.py", "--quick", "--systems", "ball", "--out", str(out)], tmp_path)
    r = json.loads(out.read_text())["systems"]["ball"]
    assert set(r["fit_percent"]) == {"ours joint+val", "n4sid", "deepSI CNN_SUBNET", "deepSI SUBNET/PCA"}
    assert all(len(v) == 8 and np.all(np.isfinite(v)) for v in r["fit_percent"].values())


def _script():
    """validation/suite.py as a module (its pure functions: records, tables, prose)."""
    import importlib.util
    import os

    spec = importlib.util.spec_from_file_location("suite_script", os.path.join(ROOT, "validation", "suite.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _fits(offset):
    return {k: [90.0 + offset + p / 10 for p in range(9)] for k in ("joint", "joint+val", "n4sid", "naive")}


def _run(command, started, commit="abc1234", **extra):
    return {"command": command, "commit": commit, "started": started, **extra}


def _stamped(run, quick=False, **record):
    """A record as the run ``run`` computes it (the stamp of validation/suite.py's ``_stamp``)."""
    commit, dirty = run["commit"].split("+")[0], run["commit"].endswith("+dirty")
    return {**record, "run": run["started"], "commit": commit, "dirty": dirty, "quick": quick}


def test_merged_records_keep_the_committed_ones_and_take_only_the_runs():
    s = _script()
    old_run, this = _run("a", "10:00", note="added by hand"), _run("b", "11:00", commit="def5678+dirty")
    old = {"table": [_stamped(old_run, system="ball", seed=0, v=1), _stamped(old_run, system="ball", seed=1, v=1)],
           "noise": [_stamped(old_run, system="ball", seed=0, level=0.05, v=1),
                     _stamped(old_run, system="ball", seed=0, level=1.0, v=1)]}
    stale = _run("c", "09:00")  # a run of the cache older than the committed records, never committed
    new = {"table": [_stamped(this, system="ball", seed=1, v=2), _stamped(this, system="tile", seed=0, v=2),
                     _stamped(stale, system="ball", seed=0, v=0)],
           "noise": [_stamped(this, system="ball", seed=0, level=1.0, v=2),
                     {"system": "ball", "seed": 0, "level": 0.05, "v": 0}],  # unstamped: of no known run
           "check": [_stamped(this, system="ball", seed=0)]}
    # the cache's runs.json has the committed run without its hand-added note
    cache_runs = [_run("a", "10:00"), stale, this]
    records, runs, summaries = s.merge_records((old, [old_run], {"x": 1}), (new, cache_runs), this)
    # the run's record replaces the committed one of the same kind, system, seed and level, in place;
    # the committed ones it lacks stay (a run from an empty cache adds, it does not wipe), and no other
    # record of the cache (older, or of no run) replaces a committed one
    assert [(r["system"], r["seed"], r["v"]) for r in records["table"]] == [("ball", 0, 1), ("ball", 1, 2), ("tile", 0, 2)]
    assert [(r["level"], r["v"]) for r in records["noise"]] == [(0.05, 1), (1.0, 2)]
    assert records["check"] == new["check"] and summaries == {"x": 1}
    assert runs == [old_run, this]
    assert old["table"][1]["v"] == 1  # nothing given is mutated
    # merged again (the same run, its block in the committed file without or with a note): no run twice
    again = s.merge_records((records, runs, None), (new, cache_runs), {**this, "note": "x"})
    assert again[1] == runs and again[0] == records
    # a run that computed nothing adds nothing
    assert s.merge_records((old, [old_run], None), (new, cache_runs), None)[:2] == (old, [old_run])


def test_merged_records_never_mix_the_quick_scale_with_the_full_one():
    s = _script()
    full, quick = _run("a", "10:00"), _run("a --quick", "11:00")
    committed = ({"table": [_stamped(full, system="ball", seed=0)]}, [full], None)
    cached = {"table": [_stamped(quick, quick=True, system="ball", seed=1)]}
    with pytest.raises(ValueError, match="records: the merged records would mix scales"):
        s.merge_records(committed, (cached, [quick]), quick)
    # a quick run replacing the file's only (full-scale) record leaves one scale: allowed
    same = {"table": [_stamped(quick, quick=True, system="ball", seed=0)]}
    assert s.merge_records(committed, (same, [quick]), quick)[0] == same


def test_committed_records_each_say_their_scale_and_the_checks_their_commit():
    s = _script()
    records, runs, _ = s.read_records(s.RECORDS)
    assert all(r["quick"] is False for rows in records.values() for r in rows)
    blocks = {(r["started"], r["commit"]) for r in runs}
    for c in records["check"]:
        # the check's run is among the committed runs, at the commit the check names
        assert (c["run"], s_commit(c)) in blocks and not c["dirty"]


def test_a_check_is_computed_again_even_when_the_cache_has_it(tmp_path):
    import json

    s = _script()
    stamp = {"run": "now", "commit": "abc1234", "dirty": False, "quick": True}
    for kind, expected in (("check", {"v": "new", **stamp}), ("table", {"v": "old"})):
        path = tmp_path / f"{kind}_ball_0.json"
        path.write_text(json.dumps({"v": "old"}))  # a stale record of an earlier run
        record, fresh = s._task(str(path), lambda: {"v": "new"}, stamp)
        assert record == expected and fresh == (kind == "check")
        assert json.loads(path.read_text()) == expected


def test_table_rows_are_the_current_defaults_and_the_older_ones_kept_apart():
    s = _script()
    corrected = {f"{k} persistent": v for k, v in _fits(1).items() if k != "naive"}
    disturbance = [{"system": n, "seed": 0, "fit_percent": {**_fits(0), **corrected},
                    "wall_time_s": {"joint persistent": 5.0, "joint+val persistent": 6.0, "n4sid persistent": 1.0}}
                   for n in ("ball", "tile")]
    table = [{"system": "ball", "seed": 0, "fit_percent": _fits(0), "wall_time_s": {}, "output_disturbance": None},
             {"system": "tile", "seed": 0, "fit_percent": _fits(2), "wall_time_s": {}, "output_disturbance": "persistent"}]
    current, before = s.table_rows({"table": table, "disturbance": disturbance})
    assert before == table[:1]
    by = {r["system"]: r for r in current}
    # a table record of the current default wins; where none, the study's corrected rows (naive as it is)
    assert by["tile"] is table[1] and set(by) == {"ball", "tile"}
    assert by["ball"]["fit_percent"]["joint"] == corrected["joint persistent"]
    assert by["ball"]["fit_percent"]["naive"] == _fits(0)["naive"] and "naive" not in by["ball"]["wall_time_s"]
    checks = [{"system": "ball", "seed": 0, "fit_percent": {**by["ball"]["fit_percent"],
                                                            "n4sid": [x + 0.5 for x in corrected["n4sid persistent"]]}}]
    (c,), unmatched = s.check_against(checks, current)
    assert c["max_diff"]["joint"] == 0.0 and c["max_diff"]["n4sid"] == pytest.approx(0.5) and c["from"] == "disturbance"
    assert c["commit"] == "unknown" and unmatched == []
    # a check without a row is listed, not dropped; one with no method in common is an error, not "bit for bit"
    lone = {"system": "acrobot", "seed": 3, "fit_percent": _fits(0), "commit": "abc1234", "dirty": True}
    (c,), unmatched = s.check_against([{**checks[0], "commit": "abc1234", "dirty": True}, lone], current)
    assert c["commit"] == "abc1234+dirty" and unmatched == [("acrobot", 3)]
    renamed = [{"system": "ball", "seed": 0, "fit_percent": {f"{k} v2": v for k, v in _fits(0).items()}}]
    with pytest.raises(ValueError, match="check record of 'ball' seed 0: no method in common"):
        s.check_against(renamed, current)
    result = {"table": {}, "check": [], "check_unmatched": [("acrobot", 3)]}
    assert "`acrobot` seed 3 has no row of the table to compare with" in "\n".join(s.table_markdown(result))


def test_the_residual_cap_is_the_orthogonal_decomposition_of_the_reconstruction_error():
    s = _script()
    # FIT errors add in squares: a 3-4-5 triangle (PCA residual 3, total 5, within the subspace 4)
    w, cap = s._residual_cap(95.0, 97.0)
    assert w == pytest.approx(4.0) and cap == pytest.approx(96.0)
    assert s._residual_cap(97.0, 97.0) == pytest.approx((0.0, 100.0))  # all of the error is the residual
    assert s._span([1, 2, 3, 5, 7, 8]) == "1-3, 5, 7, 8" and s._span([2]) == "2"


def test_committed_page_shows_the_current_defaults_and_its_prose_follows_the_records():
    import os

    s = _script()
    records, runs, summaries = s.read_records(s.RECORDS)
    current, _ = s.table_rows(records)
    page = open(os.path.join(ROOT, "docs", "suite.md")).read()
    main = page.split("## FIT_p on the test records", 1)[1].split("\n## ", 1)[0]
    for name in SYSTEMS:
        rows = [r for r in current if r["system"] == name]
        assert sorted(r["seed"] for r in rows) == [0, 1, 2, 3, 4]
        med = np.median([r["fit_percent"]["joint"] for r in rows], axis=0)
        block = main.split(f"### `{name}`", 1)[1].split("###", 1)[0]
        line = next(li for li in block.splitlines() if li.startswith("| joint |"))
        # the main table is the corrected default's, p = 1 (where the correction acts) included
        assert line.split(" | ")[2].startswith(f"{med[1]:.1f} (")
    assert 'output_disturbance="persistent"' in main and "**Verdict**" in main
    # the prose's numbers are generated: the page names no number the records do not give (a
    # spot check of the figures most likely to drift: the corrected FIT_1 of the ball, its c_1)
    result = s.aggregate(records, summaries["sections"])
    ball = result["table"]["ball"]["fit_percent"]["joint"]["median"][1]
    assert f"ball {result['table_before']['ball']['fit_percent']['joint']['median'][1]:.1f} -> {ball:.1f}" in page


class _Blended:
    """A model whose p-step prediction P satisfies Y = (1 - a_p) P + a_p m exactly: shrunk by a_p, it is the frame."""

    def __init__(self, weights, mean):
        self.weights, self.mean = weights, mean

    def first_defined(self, p):
        return 0

    def _predictions(self, data, horizons):
        for p in horizons:
            a = self.weights[p]
            yield (data.Y - a * self.mean) / (1 - a)


def test_the_shrink_weight_is_the_least_squares_one_and_may_leave_0_1():
    import sysid_deep as sd

    s = _script()
    rng = np.random.default_rng(0)
    train, test = (sd.IdData(rng.random((30, 4, 4)), np.zeros((30, 1)), 0.1) for _ in range(2))
    # weights inside and outside [0, 1] (N4SID's reach 3.4): the least squares recover each exactly
    weights = [0.0, 0.1, 0.5, -0.2, 2.3, 0.9, 0.0, -0.05, 3.4]
    fits, found = s._mean_blend(_Blended(weights, train.Y.mean(axis=0)), train, test, 2)
    np.testing.assert_allclose(found[1:], weights[1:], atol=1e-12)
    # the test record's frames built the same way: the shrunk prediction is the frame itself
    assert found[0] == 0.0 and np.allclose(fits[1:], 100.0)


def test_the_shrink_study_default_is_the_package_default():
    import sysid_deep as sd

    s = _script()
    assert s.HORIZON_GRID[0] == sd.DeepDynamicalModel().loss_horizon


def test_one_equality_rule_for_every_verdict():
    s = _script()
    base = {k: {"median": [90.0] * 9} for k in ("joint", "n4sid", "naive")}
    near = {**base, "n4sid": {"median": [90.0] + [90.0 + 0.9 * s.EQUAL_TOL] * 8}}
    far = {**base, "n4sid": {"median": [90.0] + [90.0 + 1.1 * s.EQUAL_TOL] * 8}}
    # under the tolerance the default does not trail (the rule of _against_default), over it it does
    assert s._beats(near, "joint", ("n4sid", "naive"))[0] == []
    assert s._beats(far, "joint", ("n4sid", "naive"))[0] == list(range(1, 9))
    study = {n: {"fit_percent": {**near, "cand": {"median": [90.0 + 0.9 * s.EQUAL_TOL] * 9}}, "seeds": [0],
                 "wall_time_s": {}} for n in ("pendulum", "tile")}
    lines, meets = s._against_default(study, "joint", ["cand"])
    assert "equal to the default on" in lines[1] and meets == {"cand": False}
    page = open(__import__("os").path.join(ROOT, "docs", "suite.md")).read()
    assert f"differences under {s.EQUAL_TOL} points of FIT count as equal" in page


def test_the_shrink_verdict_counts_seeds_and_gives_its_reasons():
    s = _script()
    def rec(seed, d):
        return {"system": "ball", "seed": seed, "fit_percent": {"joint": [90.0] * 9, "j s": [90.0] + [90.0 + d] * 8}}
    result = {"_records": {"shrink": [rec(0, 0.5), rec(1, -0.5), rec(2, 0.001), rec(3, 0.2)]}}
    assert "ball 2/1/1 seeds" in s._paired_text(result, "shrink", "j s", "joint")
    page = open(__import__("os").path.join(ROOT, "docs", "suite.md")).read()
    shrink = page.split("## Shrinking to the mean frame", 1)[1].split("\n## ", 1)[0]
    # the unlimited study points to the option, whose section measures it on every model
    assert "the package's option `shrinkage=\"mean\"` (the next section) limits them" in shrink
    assert "Seed by seed" in shrink and "The weights are not limited to [0, 1]" in shrink
    option = page.split("## Shrinkage towards the mean frame (the option)", 1)[1].split("\n## ", 1)[0]
    for model in ("joint", "joint+val", "n4sid", "naive"):
        assert f"| {model} shrinkage=mean |" in option
    # where the page says the option meets the rule for a default change, it says why it stays off
    for section in (shrink, option):
        if "meets the rule" in section:
            assert s.SHRINKAGE_STAYS_OFF in section


def _bench_as(name, shift=0.0, version=None):
    """The committed ball CNN_SUBNET result as if it were a run on ``name``, deepSI's FIT moved by ``shift``."""
    import json
    import os

    bench = json.loads(open(os.path.join(ROOT, "docs", "figures", "deepsi_cnn_ball_seed0.json")).read())
    run = bench["systems"].pop("ball")
    run["fit_percent"]["deepSI CNN_SUBNET"] = [v + shift for v in run["fit_percent"]["deepSI CNN_SUBNET"]]
    bench["systems"], bench["settings"]["systems"] = {name: run}, [name]
    if version:
        bench["sysid_deep_version"] = version
    return bench


def test_the_deepsi_command_keeps_every_setting_off_its_default():
    # the command was written from a fixed list of settings: a run with another state size,
    # window, record length or --quick got a command that does not recompute it
    s = _script()
    bench = _bench_as("ball")
    bench["settings"].update(nx=8, quick=True, n_frames=300, T=40, budget_minutes=12.5)
    cmd = s._deepsi_command(bench).split()
    for flag, value in (("--nx", "8"), ("--n-frames", "300"), ("--T", "40"), ("--budget-minutes", "12.5"),
                        ("--systems", "ball"), ("--models", "cnn")):
        assert cmd[cmd.index(flag) + 1] == value
    assert "--quick" in cmd
    bench["settings"].update(quick=False, n_frames=None)
    assert "--quick" not in s._deepsi_command(bench) and "--n-frames" not in s._deepsi_command(bench)


def test_a_new_deepsi_result_file_is_on_the_page_without_an_edit(tmp_path):
    import json
    import os
    import shutil

    s = _script()
    # a run on a system with no result file yet lands beside the committed files under the benchmark's name
    figs = tmp_path / "figures"
    shutil.copytree(os.path.join(ROOT, "docs", "figures"), figs, ignore=shutil.ignore_patterns("*.png", "suite*"))
    new = figs / "deepsi_cnn_mountain-car_seed0.json"
    new.write_text(json.dumps(_bench_as("mountain-car")))
    files = s.deepsi_files(str(figs))
    assert str(new) in files and len(files) == len(s.deepsi_files(os.path.join(ROOT, "docs", "figures"))) + 1
    benches = [{**json.loads(open(f).read()), "_file": "docs/figures/" + os.path.basename(f)} for f in files]
    result = {"deepsi": benches, "_records": {}, "_current_rows": []}
    text = s.deepsi_text(result)
    md = sum((s.deepsi_markdown(b) for b in benches), [])
    assert "### `mountain-car`, seed 0: deepSI cnn" in "\n".join(md)
    # its version comes from the table of files written before the benchmark recorded it (0.4.0: corrected)
    assert ("`mountain-car`, seed 0, deepSI CNN_SUBNET (`docs/figures/deepsi_cnn_mountain-car_seed0.json`)" in text
            and "version 0.4.0, with the output disturbance default" in text)
    assert "**on the mountain-car, CNN_SUBNET given a fair budget beats ours" in text
    missing = text.split("**Missing for the peer goal:**", 1)[1]
    assert "`mountain-car`" not in missing and "`tile`" in missing
    # its command is generated from the settings the file holds
    commands = [s._deepsi_command(b) for b in benches]
    assert ("python benchmarks/bench_deepsi.py --systems mountain-car --seed 0 --models cnn --nx 4 --cnn-window 5 "
            "--cnn-batch 64 --subnet-batch 256 --pca 50 --T 20 --val-freq 50 --patience 20 --max-its 100000 "
            "--budget-minutes 110 --out docs/figures/deepsi_cnn_mountain-car_seed0.json") in commands


@pytest.mark.parametrize("shift, says", [(-5.0, "is at least as good as CNN_SUBNET given a fair budget at every"),
                                         (-1.0, "is ahead of ours (version 0.5.0, with the output disturbance "
                                                "default) at some horizons")])
def test_the_peer_verdict_follows_the_numbers(shift, says):
    s = _script()
    bench = {**_bench_as("gym-pendulum", shift, version="0.5.0"), "_file": "x.json"}
    text = s.deepsi_text({"deepsi": [bench], "_records": {}, "_current_rows": []})
    assert says in text
    assert ("Why it wins" in text) == (shift > -5)
