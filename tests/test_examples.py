"""The scripts in examples/ run as a user runs them (a subprocess, ``--quick``) and write what they say."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "examples")

pytest.importorskip("matplotlib")


def run_example(name, tmp_path, *args):
    out = tmp_path / "out"
    env = dict(os.environ, MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    env.pop("SYSID_DEEP_QUICK", None)
    proc = subprocess.run(
        [sys.executable, os.path.join(EXAMPLES, name), "--quick", "--out", str(out), *args],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, f"{name} failed:\n{proc.stdout}\n{proc.stderr}"
    return out, proc.stdout


def assert_png(path):
    assert path.is_file(), f"{path.name} was not written"
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert path.stat().st_size > 2000, f"{path.name} looks empty"


def fit_rows(stdout):
    """The FIT_p rows of a printed CompareResult: {model: [FIT_0, ..., FIT_8]}."""
    rows = {}
    for line in stdout.splitlines():
        parts = line.split()
        if len(parts) == 10 and parts[0] in ("joint", "separate", "n4sid", "naive"):
            rows[parts[0]] = [float(v) for v in parts[1:]]
    return rows


def test_pendulum_coursework(tmp_path):
    out, stdout = run_example("pendulum_coursework.py", tmp_path)
    for name in ("fit_vs_horizon.png", "latent.png", "frames.png"):
        assert_png(out / name)
    rows = fit_rows(stdout)
    assert set(rows) == {"joint", "n4sid", "naive"}
    assert rows["naive"][0] == 100.0
    assert all(80 < v <= 100 for r in rows.values() for v in r)
    assert "poles" in stdout and "N4SID chose order" in stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["quick"] is True and metrics["horizons"] == list(range(9))
    assert (out / "pendulum_joint.npz").is_file()


def test_own_video_demo_gif(tmp_path):
    out, stdout = run_example("own_video.py", tmp_path)
    assert (out / "demo_pendulum.gif").is_file() and (out / "demo_inputs.csv").is_file()
    for name in ("fit_vs_horizon.png", "frames.png"):
        assert_png(out / name)
    assert "IdData(N=250, frames (51, 51), nu=1, Ts=0.1)" in stdout  # Ts from the GIF's frame time
    rows = fit_rows(stdout)
    assert set(rows) == {"joint", "n4sid", "naive"}


@pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")
def test_own_video_from_a_folder(tmp_path, monkeypatch):
    """The --folder path, in-process (the subprocess run above covers the script as such)."""
    iio = pytest.importorskip("imageio.v3")
    from sysid_deep.experiments import pendulum

    sys.path.insert(0, EXAMPLES)
    monkeypatch.setattr(sys, "path", sys.path)
    import own_video

    data = pendulum(120, seed=3)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, f in enumerate(data.frames):  # unpadded numbers: the order must be numeric
        iio.imwrite(folder / f"img{k}.png", np.round(f * 255).astype(np.uint8))
    np.savetxt(tmp_path / "u.csv", data.u, delimiter=",")
    result = own_video.main(["--folder", str(folder), "--inputs", str(tmp_path / "u.csv"), "--Ts", "0.1",
                             "--quick", "--out", str(tmp_path / "out")])
    assert result.fit["naive"][0] == 100.0
    # frames came back in time order: the naive 1-step FIT is the simulator's own
    import sysid_deep as sd

    train, test = data.split(0.6)
    naive = sd.compare(test, sd.identify(train, method="naive"), horizons=range(9)).fit["naive"]
    np.testing.assert_allclose(result.fit["naive"], naive, atol=0.2)


def test_order_selection(tmp_path):
    out, stdout = run_example("order_selection.py", tmp_path, "--n-jobs", "2")
    for name in ("singular_values.png", "fit_vs_order.png"):
        assert_png(out / name)
    assert "order from the singular values:" in stdout
    chosen = [line for line in stdout.splitlines() if line.rstrip().endswith("<- chosen")]
    assert len(chosen) == 1
    order = int(chosen[0].split()[0])
    assert 1 <= order <= 6
    assert f"chosen order {order}: poles" in stdout


def test_linearize_for_control(tmp_path):
    out, stdout = run_example("linearize_for_control.py", tmp_path)
    for name in ("step_response.png", "pixel_response.png"):
        assert_png(out / name)
    assert "linearised model: 5 states, 1 input, 2 outputs, dt=0.1" in stdout
    assert "controllable:" in stdout
    # the first step of the linear model matches the nonlinear predictor to second order
    line = next(s for s in stdout.splitlines() if s.startswith("linear vs nonlinear"))
    step1 = float(line.split("step 1 differs by ")[1].split()[0])
    assert step1 < 5e-3


def test_control_from_pixels(tmp_path):
    out, stdout = run_example("control_from_pixels.py", tmp_path)
    assert_png(out / "closed_loop.png")
    rows = {line.split(":")[0].strip(): line for line in stdout.splitlines() if "final error" in line}
    assert set(rows) == {"oracle", "deep MPC", "N4SID MPC", "LQR"}
    # the oracle (a convex QP on the true model) reaches the target: from theory, exactly
    assert float(rows["oracle"].split("final error")[1].split()[0]) < 0.5
    assert "40/40 solves succeeded" in rows["oracle"] and "40/40 solves succeeded" in rows["deep MPC"]
    # the record added to the data as a record of its own
    assert "MultiExperiment(Ne=2, N=[300, 40], frames (51, 51), nu=1, Ts=0.1)" in stdout
    # and identified again, both N4SID models scored on a closed-loop record neither was fitted on
    line = next(line for line in stdout.splitlines() if line.startswith("N4SID FIT_1 on the N4SID MPC's record"))
    before, after = (float(v) for v in re.findall(r"(-?\d+\.\d+)%", line))
    assert 50 < before <= 100 and 50 < after <= 100
    assert before != after  # a model fitted again, not the first one scored twice


def test_tutorial_shows_the_scripts_code():
    """docs/tutorial.rst shows its code inline (readable as a plain file): every block is
    one of the script's marked parts, word for word, and every part is shown."""
    import textwrap

    with open(os.path.join(ROOT, "docs", "tutorial.rst"), encoding="utf-8") as f:
        page = f.read()
    with open(os.path.join(EXAMPLES, "pendulum_coursework.py"), encoding="utf-8") as f:
        script = f.read()
    parts = {tag: textwrap.dedent(body).strip("\n")
             for tag, body in re.findall(r"# \[(\w+)\]\n(.*?)\n *# \[/\1\]", script, flags=re.S)}
    blocks = [textwrap.dedent(b).strip("\n")
              for b in re.findall(r"\.\. code-block:: python\n\n((?:   .*\n|\n)+)", page)]
    assert "literalinclude" not in page
    assert len(parts) == 7 and sorted(blocks) == sorted(parts.values())
