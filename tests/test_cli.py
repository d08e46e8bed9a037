"""The ``sysid-deep`` command: every subcommand in a subprocess, errors as one line.

Each subprocess pays the package import (about 1.5 s), so the commands run once each
in a subprocess and the many small error cases run through ``main(argv)`` in-process.
"""

import argparse
import builtins
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import types
import warnings
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from conftest import rotating_bar

import sysid_deep as sd
from sysid_deep import cli
from sysid_deep.paper import VARIANT_NOTES

matplotlib.use("Agg")  # in-process `show` without -o must not open a window on a desktop

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"


def run(*args, cwd):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-m", "sysid_deep.cli", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def assert_one_line_error(stderr, *words):
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("sysid-deep: error: "), stderr
    for w in words:
        assert w in lines[0]


def assert_user_error(proc, *words):
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert_one_line_error(proc.stderr, *words)


def main_err(capsys, *argv):
    """Run ``main`` in-process; expect a user error and return its message line."""
    code = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert_one_line_error(err)
    return err.strip()


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    rotating_bar(100, seed=0).save(d / "train.npz")
    rotating_bar(60, seed=1).save(d / "val.npz")
    return d


@pytest.fixture(scope="module")
def identified(work):
    joint = run("identify", "train.npz", "--method", "joint", "--order", "2", "-o", "joint.npz",
                "--validation", "val.npz", "--max-iter", "20", "--seed", "0", "--latent-dim", "2", cwd=work)
    naive = run("identify", "train.npz", "--method", "naive", "-o", "naive.npz", "-q", cwd=work)
    return {"joint": joint, "naive": naive}


# -- identify --------------------------------------------------------------------------

def test_identify_writes_models(work, identified):
    proc = identified["joint"]
    assert proc.returncode == 0, proc.stderr
    assert "joint model saved to joint.npz" in proc.stdout and "validation FIT_1" in proc.stdout
    assert "[joint] iter" in proc.stdout or "joint:" in proc.stderr  # progress (lines or a bar) without -q
    # hitting --max-iter is reported as a one-line warning, not a traceback
    assert "Traceback" not in proc.stderr
    # stderr holds one-line warnings and the training's progress bar, nothing else
    assert all(line.startswith("sysid-deep: warning: ") or line.startswith("joint:") or not line.strip()
               for line in proc.stderr.splitlines())
    model = sd.load(work / "joint.npz")
    assert isinstance(model, sd.DeepDynamicalModel)
    assert (model.training, model.order, model.max_iter, model.random_state, model.latent_dim) == ("joint", 2, 20, 0, 2)
    assert model.training_result_.nit <= 20

    proc = identified["naive"]
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "naive model saved to naive.npz"
    assert isinstance(sd.load(work / "naive.npz"), sd.NaivePredictor)


def test_identify_in_process_options(work, capsys):
    assert cli.main(["identify", str(work / "train.npz"), "--method", "n4sid", "--order", "3",
                     "-o", str(work / "n4sid.npz")]) == 0
    assert "order 3" in capsys.readouterr().out
    assert sd.load(work / "n4sid.npz").order_ == 3
    assert "--max-iter does not apply to --method naive" in main_err(
        capsys, "identify", work / "train.npz", "--method", "naive", "--max-iter", "3", "-o", work / "x.npz")
    assert "--latent-dim does not apply to --method n4sid" in main_err(
        capsys, "identify", work / "train.npz", "--method", "n4sid", "--latent-dim", "3", "-o", work / "x.npz")
    assert "--order" in main_err(capsys, "identify", work / "train.npz", "--order", "0", "-o", work / "x.npz")
    assert not (work / "x.npz").exists()


# -- compare ---------------------------------------------------------------------------

def test_compare_table_plot_and_json(work, identified):
    assert identified["joint"].returncode == identified["naive"].returncode == 0
    proc = run("compare", "val.npz", "joint.npz", "naive.npz", "--horizons", "0-4",
               "--plot", "fit.png", "--json", "fit.json", "--published", "pendulum", cwd=work)
    assert proc.returncode == 0, proc.stderr
    val = sd.IdData.load(work / "val.npz")
    expected = sd.compare(val, sd.load(work / "joint.npz"), sd.load(work / "naive.npz"), horizons=range(5))
    assert str(expected) in proc.stdout
    assert (work / "fit.png").read_bytes()[:8] == PNG
    got = json.loads((work / "fit.json").read_text())
    assert got["horizons"] == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(got["fit_percent"]["joint"], expected.fit["joint"])
    assert got["fit_percent"]["naive"][0] == 100.0


def test_compare_in_process_horizon_list_and_names(work, identified, capsys):
    assert cli.main(["compare", str(work / "val.npz"), str(work / "naive.npz"), str(work / "naive.npz"),
                     "--horizons", "1,2,5", "--names", "a,b"]) == 0
    out = capsys.readouterr().out
    head = out.splitlines()[0].split()
    assert head[-3:] == ["p=1", "p=2", "p=5"]
    assert out.splitlines()[2].startswith("a ") and out.splitlines()[3].startswith("b ")


@pytest.mark.parametrize("text, expected", [("0-8", list(range(9))), ("1,2,5", [1, 2, 5]),
                                            ("0-2,5", [0, 1, 2, 5]), ("3", [3]), ("2, 2,1", [2, 1])])
def test_parse_horizons(text, expected):
    assert cli.parse_horizons(text) == expected


@pytest.mark.parametrize("text", ["", "a", "-1", "1-", "4-2", "1,,2", "1.5"])
def test_parse_horizons_rejects(text):
    with pytest.raises(argparse.ArgumentTypeError, match="horizons"):
        cli.parse_horizons(text)


# -- show ------------------------------------------------------------------------------

def test_show_deep_model(work, identified):
    assert identified["joint"].returncode == 0
    proc = run("show", "joint.npz", "val.npz", "-o", "show.png", "--t", "5", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "wrote show.png"
    assert (work / "show.png").read_bytes()[:8] == PNG


def test_show_in_process(work, identified, capsys):
    assert cli.main(["show", str(work / "naive.npz"), str(work / "val.npz"), "-o", str(work / "naive.png")]) == 0
    assert (work / "naive.png").read_bytes()[:8] == PNG
    capsys.readouterr()
    assert "past the end" in main_err(capsys, "show", work / "naive.npz", work / "val.npz", "--t", "59",
                                      "-o", work / "late.png")
    # signal data get MATLAB's compare plot
    rng = np.random.default_rng(0)
    u = rng.standard_normal(80)
    sig = sd.IdData(np.convolve(u, [0.0, 1.0, 0.5])[:80], u)
    sig.save(work / "sig.npz")
    assert cli.main(["identify", str(work / "sig.npz"), "--method", "naive", "-o", str(work / "sig_model.npz")]) == 0
    assert cli.main(["show", str(work / "sig_model.npz"), str(work / "sig.npz"), "-o", str(work / "sig.png")]) == 0
    assert (work / "sig.png").read_bytes()[:8] == PNG
    # without -o and without a display: a clear request for a file, not a silent no-op
    assert "-o out.png" in main_err(capsys, "show", work / "sig_model.npz", work / "sig.npz")
    # a model of frames on signal data is refused by the model's own check
    assert "frames" in main_err(capsys, "show", work / "naive.npz", work / "sig.npz", "-o", work / "x.png")


# -- simulate --------------------------------------------------------------------------

def test_simulate(tmp_path):
    proc = run("simulate", "pendulum", "-o", "sim.npz", "--frames", "60", "--seed", "3", "--video", "sim.gif",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = sd.IdData.load(tmp_path / "sim.npz")
    assert data.N == 60 and data.is_image and data.nu >= 1
    assert "wrote sim.npz" in proc.stdout and "wrote sim.gif" in proc.stdout
    import imageio.v3 as iio

    assert iio.improps(tmp_path / "sim.gif").shape[0] == 60


def test_simulate_tile_in_process(tmp_path, capsys):
    assert cli.main(["simulate", "tile", "-o", str(tmp_path / "tile.npz"), "--frames", "30"]) == 0
    data = sd.IdData.load(tmp_path / "tile.npz")
    assert data.N == 30 and data.nu == 2


def test_simulate_video_checks_come_first(tmp_path, capsys):
    # checked before any simulating, so a wrong name costs nothing
    assert ".gif" in main_err(capsys, "simulate", "pendulum", "-o", tmp_path / "d.npz", "--video", tmp_path / "d.avi.txt")
    if importlib.util.find_spec("imageio_ffmpeg") is None and importlib.util.find_spec("av") is None:
        assert "imageio[ffmpeg]" in main_err(capsys, "simulate", "pendulum", "-o", tmp_path / "d.npz",
                                             "--video", tmp_path / "d.mp4")
    assert not (tmp_path / "d.npz").exists()


# -- reproduce -------------------------------------------------------------------------

def test_reproduce_quick(tmp_path):
    proc = run("reproduce", "pendulum", "--quick", "--seeds", "1", "--max-iter", "5", "--out", "res", "-q",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    folder = tmp_path / "res" / "pendulum"
    metrics = json.loads((folder / "metrics.json").read_text())
    for name in metrics["fit_percent"]:
        assert name in proc.stdout
    assert "p=8" in proc.stdout and f"results written to res{os.sep}pendulum" in proc.stdout
    assert "metrics.json" in proc.stdout
    # the file's contents: every method, horizon and cost, the settings and the paper's numbers
    assert metrics["quick"] is True and metrics["horizons"] == list(range(9))
    assert set(metrics["fit_percent"]) == {"joint", "separate", "joint_paper", "separate_paper", "n4sid", "n4sid_paper", "naive"}
    for s in metrics["fit_percent"].values():
        assert len(s["median"]) == 9 and all(lo <= md <= hi <= 100 for lo, md, hi in zip(s["min"], s["median"], s["max"]))
    assert metrics["fit_percent"]["naive"]["median"][0] == 100.0
    assert metrics["settings"]["training"]["max_iter"] == 5
    assert metrics["paper"]["table1"]["joint"] == {"V_P": -6.91, "V_R": -6.92}
    for name in ("joint", "separate", "n4sid"):
        assert set(metrics["table1"][name]) == {"V_P_train", "V_R_train", "V_P_test", "V_R_test"}
    for fig in metrics["figures"]:
        assert (folder / fig).stat().st_size > 1000


def test_reproduce_calls_run_and_prints_summary(tmp_path, monkeypatch, capsys):
    calls = []

    def fake_run(experiment, **kwargs):
        calls.append((experiment, kwargs))
        folder = Path(kwargs["out"]) / experiment
        folder.mkdir(parents=True)
        (folder / "metrics.json").write_text("{}")
        return {"seeds": [0, 1, 2], "horizons": [0, 1],
                "fit_percent": {"joint": {"median": [94.25, 93.5], "min": [93.0, 92.0], "max": [95.0, 94.0]},
                                "naive": {"median": [100.0, 87.125], "min": [100.0, 86.0], "max": [100.0, 88.0]}},
                "table1": {"joint_paper": {k: {"median": v} for k, v in
                                           {"V_P_train": -6.5, "V_R_train": -6.25, "V_P_test": -6.125, "V_R_test": -6.0}.items()}},
                "paper": {"fit_percent_by_horizon_p0_to_p8": {"joint": [94.1555, 94.0422]},
                          "table1": {"joint": {"V_P": -6.91, "V_R": -6.92}}},
                "run": {"wall_s": 150.0, "cpu_s": 270.0, "n_jobs": 2, "machine": {"load": 1.5}}}

    import sysid_deep.reproduction as real

    fake = types.SimpleNamespace(run=fake_run, PAPER_TO_METHOD=real.PAPER_TO_METHOD,
                                 published_results=real.published_results)
    monkeypatch.setitem(sys.modules, "sysid_deep.reproduction", fake)
    assert cli.main(["reproduce", "tile", "--seeds", "3", "--out", str(tmp_path), "-q"]) == 0
    assert calls == [("tile", {"quick": False, "out": str(tmp_path), "verbose": 0, "seeds": 3})]
    out = capsys.readouterr().out
    assert "median over 3 seeds" in out
    assert "time: 2.5 min wall on 2 worker(s), 4.5 CPU-minutes of identification and scoring, load average 1.5" in out
    assert "joint" in out and "94.25" in out and "87.12" in out
    assert "joint (paper)" in out and "94.16" in out
    assert "metrics.json" in out
    # what the rows are, and Table 1 of our run beside the paper's (its joint beside joint_paper)
    assert f"  joint: {VARIANT_NOTES['joint']}" in out and "(paper): the numbers published in the paper" in out
    row = next(line for line in out.splitlines() if line.startswith("joint_paper "))
    assert row.split() == ["joint_paper", "-6.50", "-6.25", "-6.12", "-6.00", "-6.91", "-6.92"]
    cli.main(["reproduce", "pendulum", "--quick", "--out", str(tmp_path / "q")])
    assert calls[-1] == ("pendulum", {"quick": True, "out": str(tmp_path / "q"), "verbose": 1})
    cli.main(["reproduce", "pendulum", "--jobs", "2", "--out", str(tmp_path / "j"), "-q"])
    assert calls[-1] == ("pendulum", {"quick": False, "out": str(tmp_path / "j"), "verbose": 0, "n_jobs": 2})


# -- errors ------------------------------------------------------------------------------

def test_missing_file_unknown_method_bad_horizons(work):
    assert_user_error(run("identify", "missing.npz", "-o", "m.npz", cwd=work), "no such data file", "missing.npz")
    assert_user_error(run("identify", "train.npz", "--method", "lstm", "-o", "m.npz", cwd=work),
                      "--method", "lstm", "joint")
    assert_user_error(run("compare", "val.npz", "naive.npz", "--horizons", "8-0", cwd=work), "horizons", "8-0")


def test_errors_in_process(work, identified, capsys, tmp_path):
    assert "no such model file" in main_err(capsys, "compare", work / "val.npz", tmp_path / "nothing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    assert "junk.npz" in main_err(capsys, "compare", work / "val.npz", tmp_path / "junk.npz")
    assert "required" in main_err(capsys)
    assert "invalid choice" in main_err(capsys, "simulate", "cartpole", "-o", tmp_path / "x.npz")
    assert "too short" in main_err(capsys, "compare", work / "val.npz", work / "naive.npz", "--horizons", "0-99")


def test_compare_reads_each_file_once(work, identified, capsys, monkeypatch, tmp_path):
    # a file that failed to load was opened three times (io.read, read_npz for its kind,
    # the role's loader), a good one twice (zipfile.is_zipfile, then np.load)
    val, naive, joint = (str(work / n) for n in ("val.npz", "naive.npz", "joint.npz"))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    opened = []
    real_open = builtins.open

    def counting_open(file, *args, **kwargs):
        opened.append(os.fspath(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", counting_open)
    assert cli.main(["compare", val, naive, joint, "--horizons", "0-1"]) == 0
    assert sorted(p for p in opened if p.endswith(".npz")) == sorted([val, naive, joint])
    opened.clear()
    err = main_err(capsys, "compare", val, junk)
    assert "junk.npz is not a sysid_deep data or model file (not an .npz archive" in err
    assert sorted(p for p in opened if p.endswith(".npz")) == sorted([val, str(junk)])


def test_identify_checks_the_output_folder_before_training(work, capsys, monkeypatch):
    # it trained for minutes, then could not save
    def no_training(*args, **kwargs):
        raise AssertionError("trained before checking -o")

    monkeypatch.setattr("sysid_deep.api.identify", no_training)
    err = main_err(capsys, "identify", work / "train.npz", "-o", work / "no" / "m.npz")
    assert "cannot save the model to" in err and "does not exist" in err
    # a folder given as the file: it trained, then could not rename its temporary file onto it
    err = main_err(capsys, "identify", work / "train.npz", "-o", work)
    assert "it is a folder" in err and "model.npz" in err
    monkeypatch.setattr("os.access", lambda path, mode: False)  # as root nothing is unwritable
    err = main_err(capsys, "identify", work / "train.npz", "-o", work / "m.npz")
    assert "is not writable" in err


def test_help_and_version(capsys):
    assert cli.main(["--help"]) == 0
    assert "reproduce" in capsys.readouterr().out
    assert cli.main(["--version"]) == 0
    assert sd.__version__ in capsys.readouterr().out


def test_control_pendulum_quick(tmp_path, capsys):
    """``control pendulum --quick``: identify, servo one pair, write the JSON and the figure (and the record)."""
    assert cli.main(["control", "pendulum", "--quick", "--pairs", "1", "--out", str(tmp_path), "-q",
                     "--record", str(tmp_path / "loop.npz")]) == 0
    out = capsys.readouterr().out
    res = json.loads((tmp_path / "control_pendulum.json").read_text())
    assert set(res["success"]) == {"deep", "n4sid", "lqr"} and res["n_pairs"] == 1
    case = res["cases"][0]
    assert case["oracle_final_err_deg"] < 0.5  # the oracle's convex QP reaches the target
    assert "of 1 pairs within 5 deg" in out and "MPC solve per step" in out
    assert "--quick: models trained for seconds" in out  # not to be read as the servo's measurement
    # the figure's closed-loop record, identified again beside a simulated record of the same system
    loop = sd.IdData.load(tmp_path / "loop.npz")
    assert loop.N == 40 and loop.frame_shape == (51, 51) and loop.nu == 1 and f"{loop!r} to " in out
    assert np.all(np.abs(loop.u) <= 2.0)  # the plant's torque bound
    assert cli.main(["simulate", "pendulum", "--frames", "60", "--seed", "0", "-o", str(tmp_path / "train.npz")]) == 0
    assert cli.main(["identify", str(tmp_path / "train.npz"), str(tmp_path / "loop.npz"), "--method", "n4sid",
                     "--order", "2", "-o", str(tmp_path / "again.npz")]) == 0
    again = sd.load(tmp_path / "again.npz")
    train = sd.IdData.load(tmp_path / "train.npz")
    same = sd.identify(sd.merge(train, loop), "n4sid", order=2)
    assert np.array_equal(again.predict(loop, 1), same.predict(loop, 1), equal_nan=True)
    assert (tmp_path / "control_pendulum.png").read_bytes()[:8] == PNG


@pytest.mark.parametrize("argv, targets", [([], "spread"), (["--servo-targets", "error"], "error")])
def test_control_pendulum_passes_the_servo_targets(monkeypatch, argv, targets):
    """``--servo-targets`` reaches ``servo_learning(targets=)``; without it, the function's default."""
    from sysid_deep import control_tasks

    seen = {}

    class Stop(Exception):
        pass

    def learning(deep, train, **kw):
        seen.update(kw)
        raise Stop

    monkeypatch.setattr(control_tasks, "identify_servo_model", lambda **kw: (None, None, None))
    monkeypatch.setattr(control_tasks, "servo_learning", learning)
    with pytest.raises(Stop):
        cli.main(["control", "pendulum", "--servo-rounds", "1", "-q", *argv])
    assert seen["targets"] == targets
    assert cli.main(["control", "pendulum", "--servo-targets", "nearest"]) == cli.EXIT_ERROR


def test_control_bad_task(capsys):
    assert cli.main(["control", "cartpole"]) == cli.EXIT_ERROR
    assert "invalid choice: 'cartpole'" in capsys.readouterr().err


# -- what a newcomer reads and meets -----------------------------------------------------

def test_help_ends_with_a_worked_example(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for line in ("sysid-deep simulate pendulum -o train.npz --seed 0",
                 "sysid-deep simulate pendulum -o val.npz --seed 1000",
                 "sysid-deep simulate pendulum -o test.npz --seed 2000",
                 "sysid-deep identify train.npz --validation val.npz -o joint.npz",
                 "sysid-deep compare test.npz joint.npz n4sid.npz naive.npz"):
        assert line in out
    assert "sysid_deep.sources" in out


def test_every_argument_is_explained():
    parser = cli._build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in subs.choices.items():
        for action in sub._actions:
            assert action.help, f"{name} {action.dest} has no help"
    def text(name):
        return " ".join(subs.choices[name].format_help().split())

    assert "400 for pendulum" in text("simulate") and "601 for tile" in text("simulate")  # the numbers
    assert "default: none, so two runs differ" in text("identify")
    assert "column p shows frame T+p" in text("show")


def test_simulate_without_seed_gives_distinct_records(tmp_path, capsys):
    seeds = []
    for name in ("a.npz", "b.npz"):
        assert cli.main(["simulate", "pendulum", "-o", str(tmp_path / name), "--frames", "20"]) == 0
        out = capsys.readouterr().out
        seeds.append(int(out.split("(--seed ")[1].split(" repeats it)")[0]))
    a, b = (sd.IdData.load(tmp_path / n) for n in ("a.npz", "b.npz"))
    assert seeds[0] != seeds[1] and not np.array_equal(a.u, b.u)
    # the printed seed repeats the record
    assert cli.main(["simulate", "pendulum", "-o", str(tmp_path / "c.npz"), "--frames", "20", "--seed", str(seeds[0])]) == 0
    assert np.array_equal(sd.IdData.load(tmp_path / "c.npz").y, a.y)


def test_identify_warns_when_validation_is_training(work, capsys):
    assert cli.main(["identify", str(work / "train.npz"), "--method", "naive", "--validation",
                     str(work / "train.npz"), "-o", str(work / "v.npz")]) == 0
    err = capsys.readouterr().err
    assert "sysid-deep: warning: validation_data is the training data" in err


def test_identify_observer(work):
    """--observer scalar is the setting: the file is the model identify gives in Python with it."""
    path = str(work / "obs.npz")
    assert cli.main(["identify", str(work / "train.npz"), "--max-iter", "3", "--seed", "0", "-q",
                     "--observer", "scalar", "-o", path]) == 0
    model, val = sd.load(path), sd.IdData.load(work / "val.npz")
    assert model.observer == "scalar" and 0 <= model.observer_gain_ <= 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        same = sd.identify(sd.IdData.load(work / "train.npz"), max_iter=3, random_state=0, verbose=0,
                           observer="scalar")
    assert np.array_equal(model.predict(val, 3), same.predict(val, 3), equal_nan=True)


def test_identify_restarts(work, capsys):
    assert cli.main(["identify", str(work / "train.npz"), "--validation", str(work / "val.npz"), "--restarts", "2",
                     "--max-iter", "3", "--seed", "0", "-q", "-o", str(work / "r.npz")]) == 0
    model = sd.load(work / "r.npz")
    assert model.n_restarts == 2 and len(model.restart_scores_) == 2
    err = capsys.readouterr().err
    assert err.count("sysid-deep: warning:") == 1  # one ConvergenceWarning for both restarts
    assert "--restarts does not apply to --method n4sid" in main_err(
        capsys, "identify", work / "train.npz", "--method", "n4sid", "--restarts", "2", "-o", work / "x.npz")


@pytest.mark.parametrize("name, content", [("clip.gif", b"GIF89a" + bytes(40)), ("clip.mp4", bytes(40)),
                                           ("frames.npz", b"GIF89a" + bytes(40))])
def test_video_given_as_data(tmp_path, capsys, name, content):
    (tmp_path / name).write_bytes(content)
    err = main_err(capsys, "identify", tmp_path / name, "-o", tmp_path / "m.npz")
    assert "sysid_deep.sources" in err and "from_video" in err
    assert "pickle" not in err


def test_output_files_follow_the_umask(tmp_path, capsys):
    old = os.umask(0o022)
    try:
        assert cli.main(["simulate", "tile", "-o", str(tmp_path / "t.npz"), "--frames", "10", "--seed", "0"]) == 0
        assert cli.main(["identify", str(tmp_path / "t.npz"), "--method", "naive", "-o", str(tmp_path / "m.npz")]) == 0
    finally:
        os.umask(old)
    for name in ("t.npz", "m.npz"):
        assert (os.stat(tmp_path / name).st_mode & 0o777) == 0o644


# -- what a MATLAB user expects: order selection, PCA, files in either order --------------

def test_identify_selects_the_order_on_validation_data(work, capsys):
    assert cli.main(["identify", str(work / "train.npz"), "--method", "n4sid", "--order", "1:3",
                     "--validation", str(work / "val.npz"), "-o", str(work / "sel.npz")]) == 0
    out = capsys.readouterr().out
    train, val = sd.IdData.load(work / "train.npz"), sd.IdData.load(work / "val.npz")
    expected = sd.select_order(train, val, "n4sid", range(1, 4), n_jobs=1)
    assert str(expected) in out  # the table of every order's validation FIT, the chosen one marked
    assert f"order {expected.best_order} chosen by validation FIT_1" in out
    assert sd.load(work / "sel.npz").order_ == expected.best_order
    # the scoring horizon and a list of candidates
    assert cli.main(["identify", str(work / "train.npz"), "--method", "n4sid", "--order", "1,3",
                     "--select-horizon", "4", "--validation", str(work / "val.npz"), "-o", str(work / "sel4.npz")]) == 0
    out = capsys.readouterr().out
    expected = sd.select_order(train, val, "n4sid", [1, 3], horizon=4, n_jobs=1)
    assert str(expected) in out and "FIT_4" in out
    assert sd.load(work / "sel4.npz").order_ == expected.best_order


def test_an_order_sweep_says_what_it_fits_before_the_minutes_of_work(work, capsys):
    # the table came after every candidate was fitted, with nothing before it (4.6 min of
    # silence for 10 N4SID orders on a 3000-frame record, at load 10)
    args = ["identify", str(work / "train.npz"), "--method", "n4sid", "--order", "1:2", "--validation",
            str(work / "val.npz"), "-o", str(work / "sel.npz")]
    assert cli.main(args) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first == (f"fitting 2 n4sid models (orders 1,2) on {work / 'train.npz'} and scoring them on "
                     f"{work / 'val.npz'} (FIT_1); then the chosen order is fitted again")
    assert cli.main(args + ["--quiet"]) == 0
    assert not capsys.readouterr().out.startswith("fitting")


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_an_order_range_trains_deep_candidates_with_the_validation_record(work, capsys):
    assert cli.main(["identify", str(work / "train.npz"), "--order", "1:2", "--validation", str(work / "val.npz"),
                     "--max-iter", "10", "--restarts", "2", "--seed", "0", "-q", "-o", str(work / "dsel.npz")]) == 0
    model = sd.load(work / "dsel.npz")
    # early stopping and the choice among restarts saw the validation record, as a single identify's
    assert np.isfinite(model.training_result_.validation_cost)
    train, val = sd.IdData.load(work / "train.npz"), sd.IdData.load(work / "val.npz")
    direct = sd.identify(train, "joint", order=model.order, validation_data=val, max_iter=10, n_restarts=2,
                         random_state=0, verbose=0)
    assert np.array_equal(model.params_, direct.params_)
    capsys.readouterr()


@pytest.mark.parametrize("argv, words", [
    (["--order", "1:3"], ["--order with 3 candidates (1:3)", "--validation VAL.npz"]),
    (["--order", "3:1"], ["argument --order", "3:1 runs backwards"]),
    (["--order", "0:2"], ["argument --order", "orders start at 1, got 0"]),
    (["--order", "1:0:4"], ["argument --order", "zero step"]),
    (["--order", "two"], ["argument --order", "1:8 (MATLAB's"]),
    (["--jobs", "2"], ["--jobs applies to an order selection"]),
    (["--select-horizon", "8"], ["--select-horizon applies to an order selection"]),
    (["--method", "naive", "--order", "1:2", "--validation", "val.npz"], ["--order does not apply to --method naive"]),
    (["--method", "naive", "--pca-components", "3"], ["--pca-components does not apply to --method naive"]),
    (["--pca-components", "0"], ["argument --pca-components", "positive integer, 'auto' or 'none', got '0'"]),
    # the estimator's own check: n4sid has no "auto"
    (["--method", "n4sid", "--pca-components", "auto"], ["pca_components must be an int >= 1 or None"]),
    (["--method", "naive", "--output-disturbance", "none"], ["--output-disturbance does not apply to --method naive"]),
    (["--output-disturbance", "ar"], ["argument --output-disturbance", "expected 'persistent' or 'none', got 'ar'"]),
    (["--shrinkage", "median"], ["argument --shrinkage", "expected 'mean' or 'none', got 'median'"]),
    (["--method", "n4sid", "--observer", "scalar"], ["--observer does not apply to --method n4sid"]),
    (["--observer", "kalman"], ["argument --observer", "expected 'scalar' or 'none', got 'kalman'"]),
])
def test_identify_selection_and_pca_errors(work, capsys, argv, words):
    argv = [str(work / a) if a.endswith(".npz") else a for a in argv]
    err = main_err(capsys, "identify", work / "train.npz", *argv, "-o", work / "x.npz")
    for w in words:
        assert w in err
    assert not (work / "x.npz").exists()


@pytest.mark.parametrize("text, pca", [("4", 4), ("auto", "auto"), ("none", None)])
def test_identify_pca_components(work, capsys, text, pca):
    assert cli.main(["identify", str(work / "train.npz"), "--pca-components", text, "--max-iter", "1",
                     "--seed", "0", "-q", "-o", str(work / "pca.npz")]) == 0
    model = sd.load(work / "pca.npz")
    assert model.pca_components == pca
    # "auto" chooses from the frames (auto_pca); none keeps every pixel
    expected = {"4": 4, "auto": sd.preprocessing.auto_pca(sd.IdData.load(work / "train.npz")).n_components}
    assert (model.pca_ is None) if pca is None else model.pca_.n_components == expected[text]


@pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")
@pytest.mark.parametrize("text, value", [("none", None), ("persistent", "persistent"), ("None", None)])
def test_identify_output_disturbance(work, text, value):
    # the README's paper recipe has output_disturbance=None: the command line reaches it too,
    # and the file is the model identify gives in Python with that setting
    path = str(work / "od.npz")
    assert cli.main(["identify", str(work / "train.npz"), "--method", "n4sid", "--order", "2",
                     "--output-disturbance", text, "-o", path]) == 0
    model, val = sd.load(path), sd.IdData.load(work / "val.npz")
    assert model.output_disturbance == value and (model.disturbance_coef_ is None) == (value is None)
    same = sd.identify(sd.IdData.load(work / "train.npz"), "n4sid", order=2, output_disturbance=value)
    assert np.array_equal(model.predict(val, 1), same.predict(val, 1), equal_nan=True)


@pytest.mark.parametrize("method", ["n4sid", "naive"])
def test_identify_shrinkage(work, method):
    path = str(work / "sh.npz")
    extra = ["--order", "2"] if method == "n4sid" else []
    assert cli.main(["identify", str(work / "train.npz"), "--method", method, *extra, "--shrinkage", "mean",
                     "-o", path]) == 0
    model, val = sd.load(path), sd.IdData.load(work / "val.npz")
    assert model.shrinkage == "mean"
    same = sd.identify(sd.IdData.load(work / "train.npz"), method, **({"order": 2} if extra else {}),
                       shrinkage="mean")
    assert np.array_equal(model.predict(val, 3), same.predict(val, 3), equal_nan=True)


@pytest.mark.parametrize("text, expected", [("0:8", list(range(9))), ("0:2:8", [0, 2, 4, 6, 8]),
                                            ("1:3,8", [1, 2, 3, 8]), ("1-2,2:3", [1, 2, 3])])
def test_parse_horizons_takes_matlab_ranges(text, expected):
    assert cli.parse_horizons(text) == expected


def test_one_file_is_named_for_what_it_is(work, identified, capsys):
    # a model given without the data said "the following arguments are required: MODEL.npz"
    val, joint = str(work / "val.npz"), str(work / "joint.npz")
    for command, takes in (("compare", "one or more model files"), ("show", "one model file")):
        for given, missing in ((joint, "data"), (val, "model")):
            extra = ["-o", str(work / "x.png")] if command == "show" else []
            err = main_err(capsys, command, given, *extra)
            assert f"{command} takes one data file and {takes}" in err, err
            assert err.endswith(f"none is a {missing} file"), err
    assert not (work / "x.png").exists()


def test_compare_and_show_take_the_files_in_either_order(work, identified, capsys):
    val, naive, joint = (str(work / n) for n in ("val.npz", "naive.npz", "joint.npz"))
    assert cli.main(["compare", val, naive, joint, "--horizons", "0-2"]) == 0
    canonical = capsys.readouterr().out
    assert cli.main(["compare", naive, joint, val, "--horizons", "0-2"]) == 0
    assert capsys.readouterr().out == canonical
    # show: DATA MODEL (as compare) and the former MODEL DATA draw the same figure
    for i, files in enumerate(([val, naive], [naive, val])):
        assert cli.main(["show", *files, "-o", str(work / f"either{i}.png")]) == 0
    assert (work / "either0.png").read_bytes() == (work / "either1.png").read_bytes()
    capsys.readouterr()
    # an ambiguous call says what each file is
    err = main_err(capsys, "show", val, work / "train.npz", "-o", work / "x.png")
    assert "show takes one data file and one model file (sysid-deep show DATA.npz MODEL.npz)" in err
    assert f"{val} and {work / 'train.npz'} are data files; none is a model file" in err
    err = main_err(capsys, "compare", naive, joint)
    assert "compare takes one data file and one or more model files" in err and "none is a data file" in err
    assert "are model files" in main_err(capsys, "show", naive, joint, "-o", work / "x.png")
    # a file that is neither is read in the role still open, whose loader says what is wrong
    assert "no such data file" in main_err(capsys, "show", naive, work / "nothing.npz", "-o", work / "x.png")
    assert "no such model file" in main_err(capsys, "compare", val, work / "nothing.npz")
    (work / "folder.npz").mkdir(exist_ok=True)  # exists, so not "no such file": the reader says what it is
    assert "folder.npz is a folder, not a sysid_deep data or model file" in main_err(
        capsys, "compare", work / "folder.npz", joint)
    assert not (work / "x.png").exists()
    # a file that reads but does not load keeps its own kind: the data file without a sample
    # time is blamed, not the model file of a later version given first (both fail to load)
    with np.load(joint) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["__meta__"]))
    meta["params"]["__dict__"].append(["a_later_setting", 1])
    np.savez(work / "later.npz", **{**arrays, "__meta__": np.array(json.dumps(meta))})
    with np.load(val) as f:
        np.savez(work / "nots.npz", y=f["y"], u=f["u"])
    err = main_err(capsys, "compare", work / "later.npz", joint, work / "nots.npz")
    assert "nots.npz" in err and "sample time" in err, err


@pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")
def test_compare_tells_two_models_of_one_method_apart_by_their_files(work, identified, capsys):
    # they were "n4sid#1" and "n4sid#2" (which file was which went unsaid)
    for name, order in (("lin2", 2), ("lin3", 3)):
        assert cli.main(["identify", str(work / "train.npz"), "--method", "n4sid", "--order", str(order),
                         "-o", str(work / f"{name}.npz")]) == 0
    assert cli.main(["identify", str(work / "train.npz"), "--method", "n4sid", "--order", "2",
                     "--output-disturbance", "none", "-o", str(work / "plain.npz")]) == 0
    capsys.readouterr()
    rows = lambda out: [line.split()[0] if "(" not in line else line[:line.index(")") + 1]
                        for line in out.splitlines()[2:-1]]
    assert cli.main(["compare", str(work / "val.npz"), str(work / "lin2.npz"), str(work / "lin3.npz"),
                     str(work / "naive.npz"), "--horizons", "1"]) == 0
    assert rows(capsys.readouterr().out) == ["n4sid (lin2)", "n4sid (lin3)", "naive"]
    # a model and the same without the output disturbance model: by what differs; the same file twice: numbered
    assert cli.main(["compare", str(work / "val.npz"), str(work / "lin2.npz"), str(work / "plain.npz"),
                     str(work / "naive.npz"), str(work / "naive.npz"), "--horizons", "1"]) == 0
    assert rows(capsys.readouterr().out) == ["n4sid", "n4sid (plain)", "naive#1", "naive#2"]
    # a corrected model in a file named plain beside a plain model: numbered, not "n4sid (plain)#1/#2"
    (work / "other").mkdir(exist_ok=True)
    shutil.copy(work / "lin3.npz", work / "other" / "plain.npz")
    assert cli.main(["compare", str(work / "val.npz"), str(work / "lin2.npz"), str(work / "other" / "plain.npz"),
                     str(work / "plain.npz"), "--horizons", "1"]) == 0
    out = capsys.readouterr().out
    assert [line.split("  ")[0] for line in out.splitlines()[2:-1]] == ["n4sid#1", "n4sid#2", "n4sid (plain)"], out


def test_compare_names_must_match_the_model_files(work, identified, capsys):
    err = main_err(capsys, "compare", work / "val.npz", work / "naive.npz", "--names", "a,b")
    assert "--names must give one label per model file (1), got 2: 'a,b'" in err


def test_compare_json_is_valid_json_when_an_output_is_constant(tmp_path, capsys):
    # the NRMSE fit of a constant output channel is -inf, which json.dump wrote as -Infinity
    rng = np.random.default_rng(0)
    sd.IdData(rng.random((40, 2)), rng.random((40, 1)), Ts=0.1).save(tmp_path / "train.npz")
    y = rng.random((30, 2))
    y[:, 1] = 0.5
    sd.IdData(y, rng.random((30, 1)), Ts=0.1).save(tmp_path / "flat.npz")
    assert cli.main(["identify", str(tmp_path / "train.npz"), "--method", "n4sid", "--order", "1",
                     "--output-disturbance", "none", "-o", str(tmp_path / "lin.npz")]) == 0
    assert cli.main(["compare", str(tmp_path / "flat.npz"), str(tmp_path / "lin.npz"), "--horizons", "1",
                     "--json", str(tmp_path / "fit.json")]) == 0
    text = (tmp_path / "fit.json").read_text()
    assert "Infinity" not in text and json.loads(text)["nrmse_fit"]["n4sid"][0][1] is None


def test_identify_names_the_file_of_a_record_that_does_not_fit(work, capsys, tmp_path):
    sd.IdData(np.random.default_rng(0).random((40, 3)), np.zeros(40), Ts=0.1).save(tmp_path / "other.npz")
    err = main_err(capsys, "identify", work / "train.npz", tmp_path / "other.npz", "--method", "naive",
                   "-o", tmp_path / "m.npz")
    assert "records[1] has 3 outputs, records[0] has frames (15, 15)" in err
    assert f"(records[k] is the k-th data file: [0] {work / 'train.npz'}, [1] {tmp_path / 'other.npz'})" in err
    err = main_err(capsys, "control", "gym", "--record", tmp_path / "loop.npz")
    assert "--record writes the closed-loop record of control pendulum" in err
    err = main_err(capsys, "control", "pendulum", "--record", tmp_path / "missing" / "loop.npz")
    assert "cannot save the closed-loop record to" in err
