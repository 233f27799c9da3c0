"""``hexpipe predict``: rank all factor combinations from a coefficient table (a ``model.json`` or a plain
``{"term": coefficient}`` JSON), so a published model such as thesis eq. 26 can be checked without the
data; ``--costs`` adds each set's cost, the Pareto front and the cheapest set as good as the best.

    hexpipe predict --coefficients FILE.json [--scale S|none] [--top N] [--out FILE] [--costs FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
from scipy import stats

from hexpipe.atomic import read_json, write_json, write_parquet, write_text
from hexpipe.config import read_yaml
from hexpipe.doe.costs import Rule as CostRule
from hexpipe.doe.costs import cost_table, costs_from_config
from hexpipe.doe.costs import sentence as cost_sentence
from hexpipe.doe.costs import summary as cost_summary
from hexpipe.doe.design import BLOCK, CONSTANT, Design, design_from_config
from hexpipe.doe.ols import intervals, rank_predictions
from hexpipe.doe.terms import canonical_term, cov_matrix, model_matrix
from hexpipe.doe.transform import parse_scale_option


def load_coefficients(path: str | Path) -> dict[str, Any]:
    """Read a coefficient JSON: ``model.json`` (``{"coefficients": {...}, ...}``) or plain ``{term: c}``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"coefficient file not found: {path}")

    doc = read_json(path)
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a JSON object of term -> coefficient")
    if "coefficients" not in doc:
        doc = {"coefficients": doc}
    if not isinstance(doc["coefficients"], dict) or not doc["coefficients"]:
        raise ValueError(f"{path}: 'coefficients' must be a non-empty object of term -> number")
    return doc


def predict_from_coefficients(
    coefficients: Mapping[str, float],
    factors: list[str] | None = None,
    scale: float | None = None,
    confidence: float | None = None,
    residual_std: float | None = None,
    df_resid: int | None = None,
    n_obs: int | None = None,
    cov_params: Mapping[str, Mapping[str, float]] | None = None,
) -> pd.DataFrame:
    """Rank all 2^k combinations by Ŷ' = Σ coefficient·term, back-transformed Y = s·ln(Ŷ') when s is set.

    Intervals are added when the uncertainty is known: from ``cov_params`` (Cov(b) as
    ``{term: {term: value}}``, as ``model.json`` stores it), or, for a published model that only states
    S, from ``residual_std``, ``df_resid`` and ``n_obs`` assuming an orthogonal, balanced ±1 design
    (Cov(b) = S²/N · I). Both use Student's t with ``df_resid`` degrees of freedom.
    """
    # a folded design's block averages out of a prediction for a new set (block = 0)
    names = [n for n in coefficients if str(n).strip().lower() != BLOCK.lower()]
    if factors is None:
        letters = sorted({c for n in names for c in canonical_term(n)} - {CONSTANT})
        factors = letters
    terms = [canonical_term(n, factors) for n in names]
    if len(set(terms)) != len(terms):
        raise ValueError("a term is given twice (after normalising its spelling)")
    beta = np.array([float(coefficients[n]) for n in names])
    combos = Design.create(factors, {}).table().drop(columns="run")
    X0 = model_matrix(combos, terms).to_numpy()
    cov = None
    if cov_params is not None:
        cov = cov_matrix(cov_params, terms, factors)
    elif residual_std is not None and n_obs is not None:
        cov = np.eye(len(terms)) * residual_std**2 / n_obs
    if cov is not None and confidence is not None and residual_std is not None and df_resid is not None:
        q = float(stats.t.ppf((1 + confidence) / 2, int(df_resid)))
        frame = intervals(X0, beta, cov, residual_std**2, q)
    else:
        frame = pd.DataFrame({"fit": X0 @ beta})
    ranking = rank_predictions(combos, frame, scale)
    # what a comparison of two predictions needs (hexpipe.doe.costs): the terms, Cov(b) and the t df
    ranking.attrs.update(
        factors=list(factors), terms=terms, cov=cov, test_df=None if df_resid is None else float(df_resid)
    )
    return ranking


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--coefficients", required=True, help="JSON: model.json or {term: coefficient}")
    parser.add_argument("--scale", default=None, help="back-transform Y = s*ln(Y'): a number, or 'none'")
    parser.add_argument("--top", type=int, default=10, help="rows to print (default 10)")
    parser.add_argument("--factors", default=None, help="factor letters (default: from the JSON or its terms)")
    parser.add_argument("--confidence", type=float, default=None, help="interval level (default: JSON or 0.90)")
    parser.add_argument("--out", default=None, help="write the full ranking (.parquet, .csv or .json)")
    parser.add_argument(
        "--costs",
        default=None,
        help="YAML/JSON with a costs: block (unit, groups, margin), e.g. config/design.yaml: add each set's "
        "cost, the Pareto front and the cheapest set within the margin of the best (simultaneous MCB)",
    )
    parser.add_argument("--alpha", type=float, default=0.05, help="simultaneous level of the MCB bounds (0.05)")
    parser.add_argument(
        "--margin", type=float, default=None, help="reward units a set may lie below the best (default: the file's)"
    )


def run(args: argparse.Namespace) -> int:
    doc = load_coefficients(args.coefficients)
    if args.scale is not None:
        s = parse_scale_option(args.scale)
        scale = None if s == "none" else float(s)
    else:
        scale = None if doc.get("transform") == "none" else doc.get("s")
    factors = list(args.factors) if args.factors else doc.get("factors")
    confidence = args.confidence if args.confidence is not None else doc.get("confidence", 0.90)
    ranking = predict_from_coefficients(
        doc["coefficients"],
        factors=factors,
        scale=scale,
        confidence=confidence,
        residual_std=doc.get("residual_std"),
        df_resid=doc.get("df_resid"),
        n_obs=doc.get("n_obs"),
        cov_params=doc.get("cov_params"),
    )
    if args.top < 1:
        raise ValueError("--top must be at least 1")
    shown = ranking.head(args.top)
    cols = ["rank", "observations", "fit", "reward"] + [c for c in ("reward_ci_lower", "reward_ci_upper") if c in shown]
    print(shown[cols].assign(observations=shown.observations.replace("", "(none)")).to_string(index=False))
    if args.costs:
        if doc.get("cov_params_selection") is not None:  # the analysis's MCB counts the selection (issue 26)
            ranking.attrs["cov"] = cov_matrix(doc["cov_params_selection"], ranking.attrs["terms"], factors)
        ranking = _predict_costs(
            ranking, Path(args.costs), factors or ranking.attrs["factors"], args.alpha, args.margin, scale
        )
    if args.out:
        _write_table(ranking, Path(args.out))
    return 0


def _predict_costs(
    ranking: pd.DataFrame,
    path: Path,
    factors: list[str],
    alpha: float,
    margin: float | None = None,
    scale: float | None = None,
) -> pd.DataFrame:
    """``hexpipe predict --costs``: print the Pareto front and the cheapest set within the margin of the
    best. The file's ``design:`` block, when it has one, says which sets were trained (design runs); its
    ``base_seed`` seeds the Monte Carlo of the critical values."""
    if not path.is_file():
        raise FileNotFoundError(f"costs file not found: {path}")
    if not 0 < alpha < 1:
        raise ValueError(f"--alpha must be in (0, 1), got {alpha}")
    doc = read_yaml(path) or {}
    block = doc.get("costs", doc) if isinstance(doc, dict) else None
    if not isinstance(block, dict) or "groups" not in block:
        raise ValueError(f"{path}: needs a costs: block with groups: {{letter: cost}} (and optionally unit:)")
    if margin is not None:
        block = {**block, "margin": margin}
    costs, unit = costs_from_config({"costs": block}, list(factors))
    rule = CostRule.from_config({"costs": block}, alpha, int(doc.get("base_seed", 0)) if "costs" in doc else 0)
    cov = ranking.attrs.get("cov")
    if cov is None:
        raise ValueError("--costs needs the model's uncertainty: cov_params, or residual_std, df_resid and n_obs")
    terms = ranking.attrs["terms"]
    if isinstance(doc.get("design"), dict) and "design_run" not in ranking:
        design = design_from_config(doc["design"])
        if list(design.factors) == list(factors):
            run_of = dict(zip(design.table()["observations"], design.table()["run"], strict=True))
            ranking = ranking.assign(design_run=pd.array([run_of.get(o) for o in ranking["observations"]], "Int64"))
    table = cost_table(
        ranking, lambda lv: model_matrix(lv, terms).to_numpy(), cov, ranking.attrs["test_df"], costs, rule, scale
    )
    summ = cost_summary(table, unit, rule)
    front = table[table["pareto"]].sort_values("cost")
    cols = ["observations", "cost", "reward", "mcb_lower", "as_good"] + (["trained"] if "trained" in table else [])
    print(f"\nPareto front (cost in {unit or 'the given unit'}; no cheaper set predicts more):")
    print(front[cols].assign(observations=front.observations.replace("", "(none)")).to_string(index=False))
    print("\n" + cost_sentence(summ, len(table)))
    return table


def _write_table(table: pd.DataFrame, path: Path) -> None:
    table = table.copy()
    table.attrs = {}  # predict_from_coefficients' model arrays are for this process, not the file
    suffix = path.suffix.lower()
    if suffix == ".parquet":
        write_parquet(table, path)
    elif suffix == ".csv":
        write_text(table.to_csv(index=False), path)
    elif suffix == ".json":
        write_json(json.loads(table.to_json(orient="records")), path)
    else:
        raise ValueError(f"--out must end in .parquet, .csv or .json, got {path.name}")
