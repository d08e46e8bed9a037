"""Shared command line of the validation scripts (thin wrappers of sysid_deep.reproduction)."""

import argparse
import json

from sysid_deep.reproduction import run


def main(experiment, argv=None):
    p = argparse.ArgumentParser(description=f"Reproduce the paper's {experiment} experiment.")
    p.add_argument("--seeds", type=int, default=5, help="number of seeds (default 5)")
    p.add_argument("--quick", action="store_true", help="small smoke run for CI")
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--restarts", type=int, default=None, help="restarts of each deep model")
    p.add_argument("-q", "--quiet", action="store_true")
    a = p.parse_args(argv)
    metrics = run(experiment, seeds=a.seeds, quick=a.quick, out=a.out, n_restarts=a.restarts,
                  verbose=0 if a.quiet else 1)
    print(json.dumps({k: v["median"] for k, v in metrics["fit_percent"].items()}, indent=1))
    return 0
