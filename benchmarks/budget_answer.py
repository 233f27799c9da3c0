"""Every number of the report's "How the answer moves with training" section, as markdown, from one results
directory (the tables of ``hexpipe budgets``, R/analysis/budgets/).

    python benchmarks/budget_answer.py --results results/demo

Prints: the budgets and the window rule; each main effect with its interval against the budget (the
all-replicants OLS on the raw reward); per budget the final model's terms, R² / predicted R², S and s; the
top sets with predictions and the cheapest-as-good cost answer per budget; the budget × factor test; and
the sentences the report derives from them (:func:`hexpipe.doe.budgets.findings`). Reads only the tables.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from hexpipe import results as L
from hexpipe.doe.budgets import findings
from hexpipe.observations import label


def _num(v: float, digits: int = 0) -> str:
    return f"{v:,.{digits}f}".replace(",", " ")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, required=True)
    r = ap.parse_args().results
    missing = [t for t in L.budget_tables() if not (r / t).is_file()]
    if missing:
        raise SystemExit(f"budget_answer: {r / missing[0]} not found (run `snakemake budgets` first)")
    t = {n: pd.read_parquet(r / L.budget_table(n)) for n in L.BUDGET_TABLES}
    s, e, ch, top = t["summary"], t["effects"], t["changes"], t["top_k"]
    fd = findings(s, t["terms"], top, ch)
    b = fd["budgets"]
    window = int(s["window"].iloc[0])
    print(f"## The answer at {', '.join(map(str, b))} episodes ({r})\n")
    print(
        f"Response at budget e: mean return of episodes max(1, e − {window} + 1) … e (window {window}); "
        f"budgets below the window: {', '.join(map(str, fd['below_window'])) or 'none'}.\n"
    )
    conf = float(e["confidence"].iloc[0])
    print(f"### Main effects (all-replicants OLS on Y, {100 * conf:.0f} % t interval)\n")
    print("| factor | " + " | ".join(f"{x} episodes" for x in b) + " |")
    print("|---|" + "---|" * len(b))
    for f, g in e.groupby("factor", sort=False):
        g = g.set_index("budget")
        cells = [
            f"{_num(g.loc[x, 'effect'])} [{_num(g.loc[x, 'ci_lower'])}, {_num(g.loc[x, 'ci_upper'])}]"
            + (" *" if g.loc[x, "final_significant"] else "")
            for x in b
        ]
        print(f"| {f} | " + " | ".join(cells) + " |")
    print("\n(* significant in that budget's final model)\n")
    print("### Final model per budget\n")
    print("| episodes | s | final model | R² | pred. R² | S |")
    print("|---|---|---|---|---|---|")
    for row in s.itertuples():
        print(
            f"| {row.budget} | {row.scale:.5g}{' (bound)' if row.scale_at_bound else ''} | {row.final_terms} | "
            f"{100 * row.r2:.1f} % | {100 * row.r2_pred:.1f} % | {row.S:.4g} |"
        )
    print("\n### Top sets and the cost answer per budget\n")
    print("| episodes | top sets (predicted reward) | cheapest as good (cost, predicted, MCB lower bound) |")
    print("|---|---|---|")
    for row in s.itertuples():
        g = top[top["budget"] == row.budget].sort_values("solution")
        sets = ", ".join(f"{label(o)} ({_num(v)})" for o, v in zip(g["observations"], g["reward"], strict=True))
        if not hasattr(row, "cost_cheapest_as_good"):
            cost = "—"
        elif row.cost_cheapest_as_good is None or pd.isna(row.cost_cheapest_as_good):
            cost = "none certified within the margin"
        else:
            cost = (
                f"{label(row.cost_cheapest_as_good)} ({row.cost_cheapest_cost:g}, {_num(row.cost_cheapest_reward)}, "
                f"{_num(row.cost_cheapest_lower)})"
            )
        print(f"| {row.budget} | {sets} | {cost} |")
    alpha = float(ch["alpha"].iloc[0])
    print(f"\n### Budget × factor test (Hotelling on each cell's changes, Holm, α = {alpha:g})\n")
    df = f"F({ch['df1'].iloc[0]}, {ch['df2'].iloc[0]})"
    print(f"| factor | effect at {b[0]} | effect at {b[-1]} | change ± SE | {df} | p | p Holm |")
    print("|---|---|---|---|---|---|---|")
    for row in ch.itertuples():
        print(
            f"| {row.factor} | {_num(row.effect_first)} | {_num(row.effect_last)} | {_num(row.change)} ± "
            f"{_num(row.se)} | {row.F:.2f} | {row.p:.3g} | {row.p_holm:.3g}{' *' if row.significant else ''} |"
        )
    print("\n### What the report says\n")
    print(f"- terms in every budget's final model: {', '.join(fd['always']) or 'none'}; in some: "
          f"{', '.join(fd['sometimes']) or 'none'}")  # fmt: skip
    print(
        f"- top sets the same at every budget: {'yes' if fd['top_same'] else 'no'} "
        f"(final ones since {fd['top_since']}); "
        "best set per budget: " + ", ".join(f"{x}: {label(fd['top1'][x])}" for x in b)
    )
    if fd["cost"]:
        print(
            "- cheapest as good per budget: " + ", ".join(f"{x}: {label(fd['cost'][x])}" for x in b)
            + f"; unchanged since {fd['cost_since']} episodes"
        )  # fmt: skip
    print(f"- factors whose effect changes with the budget: {', '.join(fd['changing']) or 'none'}")


if __name__ == "__main__":
    main()
