"""The numbers docs/demo-results.md compares with the thesis, from one results directory.

    python benchmarks/thesis_comparison.py --results results/demo

Prints, each beside the thesis's value: the range and sign of the run means (Table 17), the shape of the
final-average-reward histogram (Fig. 31), the R² / adjusted / predicted of each stage (Table 23), s
(7500), the final model's terms with sign and p (Table 21: B, C, F(−), AE, BC(−), ACE(−)), the largest
main effect and its p, the top 3 with predictions (ABCD 711, ABCDE 680, BCDE 656) and whether B and C
are in each, the validation (Table 26) and the sensor-cost answer. Reads only the results' tables.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from hexpipe.doe.validation import pooled_within_sd, steepness, steepness_band

THESIS_TABLE23 = {  # R², adjusted, predicted (%)
    "all_replicants": (35, 28, 20),
    "best_k": (73, 68, 63),
    "transformed": (77, 74, 69),
    "reduced": (75, 73, 72),
}
THESIS_TERMS = {"B": +1, "C": +1, "F": -1, "AE": +1, "BC": -1, "ACE": -1}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, required=True)
    r = ap.parse_args().results
    cells = pd.read_parquet(r / "tables/cells.parquet")
    y = cells["final_average_reward"]
    runs = pd.read_parquet(r / "analysis/run_summary.parquet")
    model = json.loads((r / "analysis/model.json").read_text())
    stages = pd.read_parquet(r / "analysis/stages.parquet").set_index("stage")
    terms = pd.read_parquet(r / "analysis/terms_reduced.parquet").set_index("term")
    print(f"cells: {len(cells)}, runs: {len(runs)}, replicants per run: {sorted(set(runs['n']))}")
    print("\nTable 17 (thesis: run means -10 328 ... -1 265, all negative; run 32 -1 776)")
    print(
        f"  run means {runs['mean'].min():.0f} ... {runs['mean'].max():.0f}; negative {int((runs['mean'] < 0).sum())}"
        f" of {len(runs)}; run 32 (ABCDEFG) {runs.set_index('run').loc[32, 'mean']:.0f}"
    )
    print("\nFig. 31 (thesis: peak near 0, long left tail, nothing above 2000)")
    print(
        f"  cells: median {y.median():.0f}, skew {stats.skew(y):.2f}, share negative {(y < 0).mean():.2f}, "
        f"max {y.max():.0f}, min {y.min():.0f}, share above 2000 {(y > 2000).mean():.2f}"
    )
    hist, edges = np.histogram(y, bins=10)
    print("  histogram: " + ", ".join(f"[{a:.0f},{b:.0f}): {n}" for a, b, n in zip(edges[:-1], edges[1:], hist)))
    print("\nTable 23 (thesis R² / adj / pred, %)")
    for stage, (a, b, c) in THESIS_TABLE23.items():
        if stage in stages.index:
            s = stages.loc[stage]
            print(
                f"  {stage:15s} {100 * s['r2']:5.1f} / {100 * s['r2_adj']:5.1f} / {100 * s['r2_pred']:5.1f}"
                f"   (thesis {a} / {b} / {c})"
            )
    print(f"\ns = {model.get('s')} (thesis 7500), at a bound of the search: {model.get('scale_at_bound')}")
    sd = pooled_within_sd(cells["final_average_reward"], cells["observations"])
    ratio = steepness(model, sd)
    print(f"  pooled within-run SD {sd:.0f}; s/σ̂ {ratio:.2f} ({steepness_band(ratio)}: the verdict's calibrated band)")
    print("\nTable 21 / eq. 26: final model terms (thesis: B, C, F(-), AE, BC(-), ACE(-))")
    for t, row in terms.iterrows():
        if t == "1":
            continue
        mark = " *" if row["significant"] else ""
        thesis = THESIS_TERMS.get(t)
        agree = (
            "" if thesis is None else ("  thesis same sign" if np.sign(row["coef"]) == thesis else "  thesis OPPOSITE")
        )
        print(f"  {t:5s} coef {row['coef']:+.4g}  p {row['p']:.3g}{mark}{agree}")
    main_fx = terms.loc[[t for t in terms.index if len(t) == 1 and t != "1"]]
    top = main_fx["coef"].idxmax()
    print(
        f"  largest positive main effect: {top} (coef {main_fx.loc[top, 'coef']:+.4g}, p {main_fx.loc[top, 'p']:.3g})"
    )
    print("\nTable 25 (thesis: ABCD 711, ABCDE 680, BCDE 656; B and C in all three)")
    for o, rew in zip(model["top_k"], model["top_k_reward"], strict=True):
        print(f"  {o or 'none':8s} {rew:8.1f}   B {'B' in o}, C {'C' in o}")
    vpath = r / "tables/validation.parquet"
    if vpath.is_file():
        v = pd.read_parquet(vpath)
        print("\nTable 26 (thesis: solution 2 ABCDE ranked first at 585)")
        for row in v[v["solution"].notna()].sort_values("solution").itertuples():
            pi = (
                f", PI [{row.predicted_pi_lower:.0f}, {row.predicted_pi_upper:.0f}]"
                if hasattr(row, "predicted_pi_lower")
                else ""
            )
            test = ""
            half = (
                f"; PI half-width {(row.predicted_pi_upper - row.predicted_pi_lower) / 2:.0f}"
                if hasattr(row, "predicted_pi_lower")
                else ""
            )
            if getattr(row, "shortfall_p", None) is not None and pd.notna(row.shortfall_p):
                test = (
                    f"; {row.source}, {row.n} replicants ({row.n_best} kept), on the model's scale "
                    f"{row.mean_model_scale:.0f} ({row.mean_model_scale - row.predicted:+.0f} from the "
                    f"prediction{half}): "
                    f"shortfall p {row.shortfall_p:.3g}, rejected {bool(row.rejected)}, "
                    f"power {row.power:.2f} against {row.stated_shortfall:.0f}, detects {row.detectable_shortfall:.0f}"
                )
            print(
                f"  solution {int(row.solution)} {row.observations or 'none'}: best-k mean {row.best_mean:.0f}, rank "
                f"{row.rank} of {len(v)}; predicted {row.predicted:.0f} CI [{row.predicted_lower:.0f}, "
                f"{row.predicted_upper:.0f}]{pi}{test}"
            )
        best = v[v["source"] == "design"].iloc[0]
        print(f"  best design run: {best['label']} at {best['best_mean']:.0f}")
    # a job's record (hexpipe --benchmark, or an older study's Snakemake file); an empty one is a job that
    # failed or is still running (Snakemake creates the log file before the job starts)
    bench = sorted(f for f in (r / "benchmarks").rglob("*.tsv") if f.stat().st_size > 0)
    if bench:
        t = pd.concat([pd.read_csv(f, sep="\t").assign(rule=f.parent.name if f.parent.name != "benchmarks" else f.stem)
                       for f in bench], ignore_index=True)  # fmt: skip
        per = t.groupby("rule").agg(jobs=("s", "size"), wall_s=("s", "sum"), cpu_s=("cpu_time", "sum"))
        print("\nper-rule job wall and CPU seconds (the jobs' benchmark records):")
        print(per.round(0).to_string())
        print(f"  all jobs: {t['s'].sum() / 3600:.2f} h of job wall time, {t['cpu_time'].sum() / 3600:.2f} h CPU")
    c = model.get("costs", {}).get("model")
    if c and c.get("cheapest_as_good") is None:
        print(
            f"\ncosts: best {c['best']} ({c['best_cost']:g} {c['unit']}); no set is shown within {c['margin']:g} of it "
            f"(MCB, {c.get('n_as_good', 0)} as good): the study cannot certify a cheaper set"
        )
    elif c:
        print(
            f"\ncosts: best {c['best']} ({c['best_cost']:g} {c['unit']}), cheapest within {c['margin']:g} of it "
            f"(MCB): {c['cheapest_as_good']} ({c['cheapest_cost']:g}, trained {c['cheapest_is_trained']}, lower bound "
            f"{c['cheapest_lower']}); cheapest trained {c['cheapest_trained']}; "
            f"front {', '.join(o or 'none' for o in c['front'])}"
        )


if __name__ == "__main__":
    main()
