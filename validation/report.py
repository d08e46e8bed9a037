"""Markdown tables of a reproduction beside the paper's numbers (for docs/reproduction.md).

Usage: ``python validation/report.py results/pendulum/metrics.json``
"""

import json
import sys

from sysid_deep.paper import PAPER_TO_METHOD


def fit_table(m):
    paper = {PAPER_TO_METHOD[k]: v for k, v in m["paper"]["fit_percent_by_horizon_p0_to_p8"].items()}
    hz = m["horizons"]
    rows = ["| method | " + " | ".join(f"p={p}" for p in hz) + " |", "|---|" + "---|" * len(hz)]
    for name, s in m["fit_percent"].items():
        cells = [f"{md:.1f} [{lo:.1f}, {hi:.1f}]" for md, lo, hi in zip(s["median"], s["min"], s["max"])]
        rows.append(f"| {name} (ours) | " + " | ".join(cells) + " |")
        if name in paper:
            rows.append(f"| {name} (paper) | " + " | ".join(f"{v:.1f}" for v in paper[name]) + " |")
    return "\n".join(rows)


def cost_table(m):
    t1 = m["paper"].get("table1", {})
    rows = ["| method | V_P train | V_R train | V_P test | V_R test | paper V_P | paper V_R |", "|---|---|---|---|---|---|---|"]
    for name, s in m["table1"].items():
        cells = [f"{s[k]['median']:.2f} [{s[k]['min']:.2f}, {s[k]['max']:.2f}]"
                 for k in ("V_P_train", "V_R_train", "V_P_test", "V_R_test")]
        p = t1.get(name, {})
        rows.append(f"| {name} | " + " | ".join(cells) + f" | {p.get('V_P', '')} | {p.get('V_R', '')} |")
    return "\n".join(rows)


def state_table(m):
    """Decoded-state error per horizon: RMS / median (median over seeds), and peak ratio."""
    if "state_error" not in m:
        return "(no state error in this file)"
    hz, unit = m["horizons"], m["state_unit"]
    rows = [f"| method, error RMS / median ({unit}) | " + " | ".join(f"p={p}" for p in hz) + " | peak / true (p=8) |",
            "|---|" + "---|" * (len(hz) + 1)]
    for name, s in m["state_error"].items():
        cells = [f"{r:.1f} / {md:.1f}" for r, md in zip(s["rms"]["median"], s["median"]["median"])]
        rows.append(f"| {name} | " + " | ".join(cells) + f" | {m['peak_ratio'][name]['median'][-1]:.2f} |")
    r2 = ", ".join(f"{k} {v['median']:.3f} [{v['min']:.3f}, {v['max']:.3f}]" for k, v in m["feature_r2"].items())
    return ("\n".join(rows) + "\n\nQuadratic map from the features to the true state (fitted on the training record, "
            f"scored on the test record), R^2: {r2}")


def times(m, key="wall_time_s"):
    w = m[key]
    return ", ".join(f"{k} {md:.1f} s" for k, md in zip(w["methods"], w["median"]))


if __name__ == "__main__":
    for path in sys.argv[1:]:
        with open(path) as fh:
            m = json.load(fh)
        print(f"### {m['experiment']} (seeds {m['seeds']})\n")
        print(fit_table(m), "\n")
        print(cost_table(m), "\n")
        print(state_table(m), "\n")
        print("Median wall time per identification:", times(m), "\n")
        if "cpu_time_s" in m:
            print("Median CPU time per identification:", times(m, "cpu_time_s"), "\n")
