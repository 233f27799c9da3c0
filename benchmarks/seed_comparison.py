"""What recurs when the same study is run under another base_seed: two results directories side by side.

    python benchmarks/seed_comparison.py --results /work/idle14_60 --results /work/seed4321/results/demo

Reads only the results' tables (config.yaml, tables/, analysis/). Prints, for each study: its base_seed, s,
final model (each term's sign and p), top 3 with predictions, the cost answer and the validation verdicts;
then what recurs: the final-model terms in both, the top sets in both, where each study's top 3 rank under the
other's model, the rank correlation of the 32 run means and of the 128 predictions, and each main effect's
all-replicants estimate in both with the difference's t test (cells of the two studies are independent, so
the difference's variance is the sum of the two; df the sum of the residual df; Holm over the factors).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from scipy import stats
from statsmodels.stats.multitest import multipletests


def load(root: Path) -> dict:
    """One study's tables and summary (root is results/<preset> or a copy of it)."""
    a = root / "analysis"
    cfg = yaml.safe_load((root / "config.yaml").read_text())
    model = json.loads((a / "model.json").read_text())
    terms = pd.read_parquet(a / "terms_reduced.parquet").set_index("term")
    allrep = pd.read_parquet(a / "terms_all_replicants.parquet").set_index("term")
    runs = pd.read_parquet(a / "run_summary.parquet").set_index("run")
    pred = pd.read_parquet(a / "predictions.parquet").set_index("observations")
    val = root / "tables/validation.parquet"
    return {
        "root": root,
        "seed": cfg.get("base_seed"),
        "episodes": (cfg.get("presets", {}).get(cfg.get("preset", ""), {}) or {}).get("episodes"),
        "model": model,
        "terms": terms.drop(index="1"),
        "allrep": allrep,
        "df_allrep": int(len(pd.read_parquet(root / "tables/cells.parquet")) - len(allrep)),
        "runs": runs,
        "pred": pred,
        "val": pd.read_parquet(val) if val.exists() else None,
    }


def label(s: str) -> str:
    return s if s else "none"


def describe(st: dict) -> None:
    m = st["model"]
    print(f"\n== {st['name']} {st['root']}  (base_seed {st['seed']}, episodes {st['episodes']}, "
          f"transform {m['transform']}, s {m['s']:.0f})")  # fmt: skip
    t = st["terms"]
    print("  final model: " + ", ".join(
        f"{k}({'+' if r.coef > 0 else '-'}, p {r.p:.2g}{'' if r.significant else ', n.s.'})" for k, r in t.iterrows()
    ))  # fmt: skip
    print("  top 3: " + ", ".join(f"{label(k)} {v:.0f}" for k, v in zip(m["top_k"], m["top_k_reward"])))
    c = m["costs"]["model"]
    cheap = (
        "none certified"
        if c["cheapest_as_good"] is None
        else f"{label(c['cheapest_as_good'])} ${c['cheapest_cost']:.0f}"
    )
    print(f"  cost answer (MCB, margin {c['margin']:.0f}): best {label(c['best'])} ${c['best_cost']:.0f}; "
          f"cheapest as good: {cheap}")  # fmt: skip
    v = st["val"]
    if v is not None:
        fresh = v[v["source"] == "validation"]
        print("  validation (fresh): " + "; ".join(
            f"{label(r.observations)} best-k {r.best_mean:.0f} vs predicted {r.predicted:.0f}, p {r.shortfall_p:.3f}"
            f"{' REJECTED' if r.rejected else ''}" for r in fresh.itertuples()
        ))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, action="append", required=True, help="a results directory (twice)")
    args = ap.parse_args()
    if len(args.results) != 2:
        ap.error("give --results exactly twice")
    a, b = (load(r) for r in args.results)
    for i, st in enumerate((a, b), 1):
        st["name"] = f"#{i} (seed {st['seed']})"
    for st in (a, b):
        describe(st)
    if a["seed"] == b["seed"]:
        print("\nwarning: both studies have the same base_seed")
    print("\n== what recurs")
    ta, tb = set(a["terms"].index), set(b["terms"].index)
    print(f"  final-model terms in both: {', '.join(sorted(ta & tb, key=lambda s: (len(s), s)))}")
    for st, only in ((a, ta - tb), (b, tb - ta)):
        print(f"  only in {st['name']}: {', '.join(sorted(only)) or '-'}")
    sig_a = {k for k, r in a["terms"].iterrows() if r.significant}
    sig_b = {k for k, r in b["terms"].iterrows() if r.significant}
    same_sign = {k for k in sig_a & sig_b if np.sign(a["terms"].loc[k, "coef"]) == np.sign(b["terms"].loc[k, "coef"])}
    print(f"  significant in both, same sign: {', '.join(sorted(same_sign)) or '-'}; significant in one only: "
          f"{', '.join(sorted(sig_a ^ sig_b)) or '-'}")  # fmt: skip
    top_a, top_b = a["model"]["top_k"], b["model"]["top_k"]
    print(f"  top sets in both top 3: {', '.join(map(label, set(top_a) & set(top_b))) or 'none'}")
    for src, dst in ((a, b), (b, a)):
        ranks = ", ".join(
            f"{label(k)} rank {int(dst['pred'].loc[k, 'rank'])} ({dst['pred'].loc[k, 'reward']:.0f})"
            for k in src["model"]["top_k"]
        )
        print(f"  {src['name']}'s top 3 under {dst['name']}'s model (of {len(dst['pred'])}): {ranks}")
    ca, cb = a["model"]["costs"]["model"]["cheapest_as_good"], b["model"]["costs"]["model"]["cheapest_as_good"]
    print(f"  cost answers: {label(ca) if ca is not None else 'none'} / {label(cb) if cb is not None else 'none'}")
    ra, rb = a["runs"]["mean"], b["runs"]["mean"].reindex(a["runs"].index)
    rho, p = stats.spearmanr(ra, rb)
    print(f"  run means (32 design runs): Spearman {rho:.2f} (p {p:.2g}); Pearson {np.corrcoef(ra, rb)[0, 1]:.2f}")
    pa, pb = a["pred"]["reward"], b["pred"]["reward"].reindex(a["pred"].index)
    rho, p = stats.spearmanr(pa, pb)
    print(f"  predicted reward of all {len(pa)} sets: Spearman {rho:.2f} (p {p:.2g})")
    print("\n  main effects, all-replicants OLS on Y (effect ± SE):")
    rows = []
    df = a["df_allrep"] + b["df_allrep"]
    for f in a["model"]["factors"]:
        ea, eb = a["allrep"].loc[f], b["allrep"].loc[f]
        se_a, se_b = 2 * ea.se_coef, 2 * eb.se_coef
        d = eb.effect - ea.effect
        se = float(np.hypot(se_a, se_b))
        t = d / se
        rows.append({"factor": f, a["name"]: f"{ea.effect:.0f} ± {se_a:.0f}", b["name"]:
                     f"{eb.effect:.0f} ± {se_b:.0f}", "difference": f"{d:.0f} ± {se:.0f}", "t": round(t, 2),
                     "p": 2 * stats.t.sf(abs(t), df)})  # fmt: skip
    tab = pd.DataFrame(rows)
    tab["p Holm"] = multipletests(tab["p"], method="holm")[1]
    with pd.option_context("display.width", 160):
        print(tab.to_string(index=False, formatters={"p": "{:.3g}".format, "p Holm": "{:.3g}".format}))
    print(f"  (difference t on {df} df: the two studies' residual df summed)")


if __name__ == "__main__":
    main()
