"""sysid_deep.reproduction beyond the CLI smoke run: parallel seeds change nothing but time."""

import pytest

from sysid_deep import reproduction


def _numbers(metrics):
    return [(r["seed"], r["fit_percent"], r["costs"]) for r in metrics["per_seed"]]


KW = {"seeds": [0, 1], "quick": True, "max_iter": 5, "verbose": 0}


def test_parallel_seeds_give_the_serial_results(tmp_path):
    serial = reproduction.run("pendulum", out=tmp_path / "serial", n_jobs=1, figures=False, **KW)
    parallel = reproduction.run("pendulum", out=tmp_path / "parallel", n_jobs=2, figures=False, **KW)
    assert _numbers(parallel) == _numbers(serial)  # bit for bit, in seed order
    assert parallel["fit_percent"] == serial["fit_percent"]
    assert [r["seed"] for r in serial["per_seed"]] == [0, 1]


def test_parallel_run_draws_the_figures_from_a_workers_models(tmp_path):
    pytest.importorskip("matplotlib")
    metrics = reproduction.run("pendulum", out=tmp_path, n_jobs=2, figures=True, **KW)
    assert "latent.png" in metrics["figures"]
    for name in metrics["figures"]:
        assert (tmp_path / "pendulum" / name).stat().st_size > 1000


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_n_jobs(tmp_path, bad):
    with pytest.raises(ValueError, match="n_jobs must be None or an int >= 1"):
        reproduction.run("pendulum", quick=True, out=tmp_path, n_jobs=bad, figures=False, verbose=0)


@pytest.mark.parametrize("seeds", [[], ()])
def test_empty_seeds(tmp_path, seeds):
    with pytest.raises(ValueError, match="seeds must name at least one seed"):
        reproduction.run("pendulum", seeds=seeds, quick=True, out=tmp_path, figures=False, verbose=0)
