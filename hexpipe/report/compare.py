"""``hexpipe compare``: the designed experiment's answer side by side across scenarios (issue 17).

    hexpipe compare --results results/demo results/demo-rough --out results/demo-compare

For each results directory (one scenario of one preset, :func:`hexpipe.results.root`) it reads the cell
table, the final model's term table and ``model.json``, and writes to ``--out``:

- ``main_effects.parquet``: per scenario and factor, the mean final average reward with the group on and
  off, their difference and its standard error √(s²_on/n_on + s²_off/n_off) (all cells, as Fig. 32);
- ``terms.parquet``: per scenario, every term of the final model with its coefficient, p and whether it
  is significant at the analysis's α;
- ``top_k.parquet``: per scenario, the predicted top sets with their predicted reward;
- ``compare.png`` / ``.svg`` (main effects per scenario with ±1 SE) and ``compare.html``, one self-contained
  page with the three tables and the figure.

The question it answers: which sensors does the robot need in one condition that it did not need in
another. A factor whose effect changes sign or significance between scenarios is the answer.
"""

from __future__ import annotations

import argparse
import base64
import json
from pathlib import Path

import numpy as np
import pandas as pd

from hexpipe import atomic
from hexpipe import results as L
from hexpipe.observations import label

RESPONSE = "final_average_reward"


def scenario_name(results: Path) -> str:
    """The scenario of a results directory, from its effective config (``flat`` when it has none)."""
    import yaml

    cfg = yaml.safe_load((results / L.CONFIG).read_text()) if (results / L.CONFIG).is_file() else {}
    return str((cfg or {}).get("scenario") or "flat")


def main_effects(cells: pd.DataFrame, factors: list[str]) -> pd.DataFrame:
    """Per factor: mean with the group on and off (:func:`hexpipe.report.figures.main_effects_of`), their
    difference and its SE √(SE_on² + SE_off²)."""
    from hexpipe.report.figures import main_effects_of

    t = main_effects_of(cells, factors).pivot(index="factor", columns="level", values=["mean", "se"])
    out = pd.DataFrame({"on": t["mean"]["on"], "off": t["mean"]["off"]}).loc[factors]
    out["effect"] = out["on"] - out["off"]
    out["se"] = np.hypot(t["se"]["on"], t["se"]["off"]).loc[factors]
    return out.reset_index()


def load_scenario(results: Path) -> dict:
    """One results directory's tables (FileNotFoundError naming what is missing)."""
    need = [L.CELLS_TABLE, L.MODEL, L.analysis_table("terms_reduced")]
    missing = [rel for rel in need if not (results / rel).is_file()]
    if missing:
        raise FileNotFoundError(f"{results}: no {', '.join(missing)} (run the study there first)")
    model = json.loads((results / L.MODEL).read_text())
    return {
        "scenario": scenario_name(results),
        "results": str(results),
        "cells": pd.read_parquet(results / L.CELLS_TABLE),
        "model": model,
        "terms": pd.read_parquet(results / L.analysis_table("terms_reduced")),
    }


def compare(dirs: list[Path]) -> dict[str, pd.DataFrame]:
    """The three comparison tables for the given results directories (at least two scenarios)."""
    loaded = [load_scenario(Path(d)) for d in dirs]
    names = [x["scenario"] for x in loaded]
    if len(set(names)) != len(names):
        raise ValueError(f"each results directory must be another scenario; got {names}")
    effects, terms, top = [], [], []
    for x in loaded:
        factors = list(x["model"]["factors"])
        effects.append(main_effects(x["cells"], factors).assign(scenario=x["scenario"]))
        t = x["terms"][["term", "coef", "p", "significant"]].assign(scenario=x["scenario"])
        terms.append(t)
        for i, (o, r) in enumerate(zip(x["model"]["top_k"], x["model"]["top_k_reward"], strict=True), 1):
            top.append({"scenario": x["scenario"], "solution": i, "observations": o, "reward": r})
    return {
        "main_effects": pd.concat(effects, ignore_index=True),
        "terms": pd.concat(terms, ignore_index=True),
        "top_k": pd.DataFrame(top),
    }


def figure(effects: pd.DataFrame):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    scen = list(dict.fromkeys(effects["scenario"]))
    factors = list(dict.fromkeys(effects["factor"]))
    fig, ax = plt.subplots(figsize=(9, 4.2))
    width = 0.8 / len(scen)
    for k, s in enumerate(scen):
        d = effects[effects["scenario"] == s].set_index("factor").loc[factors]
        x = np.arange(len(factors)) + (k - (len(scen) - 1) / 2) * width
        ax.bar(x, d["effect"], width, yerr=d["se"], capsize=3, label=s)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(np.arange(len(factors)), factors)
    ax.set_xlabel("observation group")
    ax.set_ylabel("main effect on final average reward (on − off)")
    ax.legend(title="scenario")
    fig.tight_layout()
    return fig


def page(tables: dict[str, pd.DataFrame], png: bytes) -> str:
    from hexpipe.report.page import CSS, esc, table

    eff = tables["main_effects"]
    wide = eff.pivot(index="factor", columns="scenario", values="effect")
    changed = []
    for f, row in eff.groupby("factor"):
        sig = {s: abs(e) > 2 * se for s, e, se in zip(row["scenario"], row["effect"], row["se"], strict=True)}
        signs = {s: e > 0 for s, e in zip(row["scenario"], row["effect"], strict=True)}
        if len(set(sig.values())) > 1 or len({v for s, v in signs.items() if sig[s]}) > 1:
            changed.append(f)
    top = tables["top_k"].assign(observations=lambda d: [label(o) for o in d["observations"]])
    sig = tables["terms"][tables["terms"]["significant"] & (tables["terms"]["term"] != "1")]
    sig_text = "; ".join(
        f"<b>{esc(s)}</b>: {esc(', '.join(g['term']))}" for s, g in sig.groupby("scenario", sort=False)
    )
    data = base64.b64encode(png).decode("ascii")
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>hexpipe: scenarios compared</title>
<style>{CSS}</style></head><body><main>
<h1>Which sensors does the robot need, scenario by scenario</h1>
<p>Main effects (mean final average reward with the group on minus off, ±1 SE) of each observation group in
each scenario. Groups whose effect changes sign or crosses two standard errors between scenarios:
<b>{esc(", ".join(changed) or "none")}</b>.</p>
<figure><img src="data:image/png;base64,{data}" alt="main effects per scenario"></figure>
{table(wide.reset_index(), caption="Main effects per scenario")}
<p>Significant terms of each final model: {sig_text or "none"}.</p>
{table(top, text_cols=["scenario", "observations"], caption="Top predicted sets per scenario")}
</main></body></html>
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--results", nargs="+", required=True, type=Path, help="results directories, one per scenario")
    p.add_argument("--out", required=True, type=Path, help="output directory")


def run(args: argparse.Namespace) -> int:
    import matplotlib.pyplot as plt

    if len(args.results) < 2:
        raise ValueError("--results needs at least two scenarios' results directories")
    tables = compare(args.results)
    for name, t in tables.items():
        atomic.write_parquet(t, args.out / f"{name}.parquet")
    fig = figure(tables["main_effects"])
    png, _ = atomic.save_figure(fig, args.out / "compare")
    plt.close(fig)
    atomic.write_text(page(tables, png.read_bytes()), args.out / "compare.html")
    print(f"hexpipe compare: {', '.join(tables['top_k']['scenario'].unique())} -> {args.out}/compare.html")
    return 0
