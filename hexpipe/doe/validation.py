"""Validation of the predicted best observation sets (SPEC §7 step 7, thesis Table 26).

The analysis (``hexpipe analyze``) ranks all 2^k combinations and writes the top ``k`` to
``model.json`` (``top_k``). Each of those that is not already a design run is trained again (thesis:
10 replicants) and scored exactly as the design runs were: the mean of the best replicants after
dropping the ``trim_worst`` lowest (thesis: best 7 of 10; the settings are read back from
``model.json``). A top-k set that *is* a design run (thesis: solution 3 = run 31) is scored from the
design cells. All design runs and the validation sets are then ranked together by that score.

``hexpipe validate --cells CELLS.parquet --validation VCELLS.parquet --analysis DIR --out FILE``
writes one Parquet table, best first, with columns:

- ``rank`` (1 = highest best-k mean), ``label`` ("run 15", "solution 2"), ``source`` ("design" or
  "validation"), ``run`` (design run number, NA for a validation-only set), ``observations``;
- ``solution`` (1..k when the set is one of the predicted top k, else NA);
- ``n``, ``n_best``, ``mean_all``, ``best_mean``, ``best_se`` (SE = SD/√n of the kept replicants);
- ``predicted``, ``predicted_lower``, ``predicted_upper``: the final model's back-transformed
  prediction and confidence interval for that set (from ``predictions.parquet``);
- ``within_ci``: whether ``best_mean`` lies in that interval;
- ``predicted_pi_lower``, ``predicted_pi_upper``, ``within_pi``: the prediction interval for the mean of a
  new run of kept replicants (issue 18), the interval a validation run's ``best_mean`` should fall in. The
  CI above is Minitab's "CI" of the thesis's Table 25: it bounds the model's mean response only, so a
  new run's mean falls outside it more often than its nominal level says.

The printed summary states the thesis's success criterion: a predicted set scores at least as high as
every design run (its ``rank`` is 1 among all rows).

Validation cells for a set that is also a design run are the design run's own cells when the
workflow reuses them (cells are keyed by observation set): identical rewards are then shown once, as
the design run. Different rewards (a genuine re-run) form a separate ``validation`` row. Validation
cells for a set that is not among the top k are ranked too (labelled by their set). A top-k set that
is neither a design run nor in the validation cells is an error.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from hexpipe.doe.analysis import RESPONSE, n_dropped
from hexpipe.doe.design import canonical_observations


def load_analysis(directory: str | Path) -> tuple[dict, pd.DataFrame]:
    """``model.json`` and ``predictions.parquet`` of an analysis directory."""
    d = Path(directory)
    model_path, pred_path = d / "model.json", d / "predictions.parquet"
    for p in (model_path, pred_path):
        if not p.is_file():
            raise FileNotFoundError(f"analysis output not found: {p} (run `hexpipe analyze` first)")
    return json.loads(model_path.read_text()), pd.read_parquet(pred_path)


def score_sets(cells: pd.DataFrame, factors: list[str], trim: int, min_keep: int) -> pd.DataFrame:
    """Per observation set: n, n_best, mean of all, and mean/SE of the best after dropping the worst."""
    missing = [c for c in ("observations", RESPONSE) if c not in cells.columns]
    if missing:
        raise ValueError(f"cells table lacks column(s) {missing}")
    df = pd.DataFrame(
        {
            "observations": [canonical_observations(o, factors) for o in cells["observations"]],
            "y": pd.to_numeric(cells[RESPONSE], errors="coerce").to_numpy(dtype=float),
        }
    )
    if not np.isfinite(df["y"]).all():
        raise ValueError(f"{RESPONSE} missing or not finite in the cells table")
    rows = []
    for obs, g in df.groupby("observations", sort=False):
        y = np.sort(g["y"].to_numpy())
        best = y[n_dropped(len(y), trim, min_keep) :]
        se = best.std(ddof=1) / np.sqrt(len(best)) if len(best) > 1 else np.nan
        rows.append(
            {
                "observations": obs,
                "n": len(y),
                "n_best": len(best),
                "mean_all": y.mean(),
                "best_mean": best.mean(),
                "best_se": se,
            }
        )
    return pd.DataFrame(rows)


def validation_table(
    cells: pd.DataFrame, validation: pd.DataFrame, model: dict, predictions: pd.DataFrame
) -> pd.DataFrame:
    """Rank the design runs and the validation sets by their best-k mean (thesis Table 26)."""
    factors = list(model["factors"])
    trim, keep = int(model.get("trim_worst", 3)), int(model.get("trim_min_keep", 2))
    top = [canonical_observations(o, factors) for o in model["top_k"]]
    solution_of = {o: i + 1 for i, o in enumerate(top)}

    design = score_sets(cells, factors, trim, keep).assign(source="design")
    valid = score_sets(validation, factors, trim, keep).assign(source="validation")
    valid = valid[~valid["observations"].isin(_reused_sets(cells, validation, factors))]
    pred = predictions.set_index("observations")
    run_of = pred["design_run"].dropna().astype(int).to_dict() if "design_run" in pred else {}
    missing = [o for o in top if o not in set(valid["observations"]) and o not in set(design["observations"])]
    if missing:
        names = ", ".join(f"solution {solution_of[o]} ({o or '(none)'})" for o in missing)
        raise ValueError(f"no cells for {names}: it is not a design run, so it needs validation cells")

    table = pd.concat([design, valid], ignore_index=True)
    table["run"] = pd.array([run_of.get(o) for o in table["observations"]], dtype="Int64")
    table["solution"] = pd.array([solution_of.get(o) for o in table["observations"]], dtype="Int64")
    table["label"] = [_label(r) for r in table.itertuples()]
    hi = "reward_ci_upper" if "reward_ci_upper" in pred else "reward"
    lo = "reward_ci_lower" if "reward_ci_lower" in pred else "reward"
    table["predicted"] = table["observations"].map(pred["reward"])
    table["predicted_lower"] = table["observations"].map(pred[lo])
    table["predicted_upper"] = table["observations"].map(pred[hi])
    table["within_ci"] = (table["best_mean"] >= table["predicted_lower"]) & (
        table["best_mean"] <= table["predicted_upper"]
    )
    # the interval a new run's mean should fall in (issue 18): the CI is for the model's mean only
    has_pi = "reward_pi_mean_lower" in pred
    table["predicted_pi_lower"] = table["observations"].map(pred["reward_pi_mean_lower"]) if has_pi else np.nan
    table["predicted_pi_upper"] = table["observations"].map(pred["reward_pi_mean_upper"]) if has_pi else np.nan
    table["within_pi"] = (table["best_mean"] >= table["predicted_pi_lower"]) & (
        table["best_mean"] <= table["predicted_pi_upper"]
    )
    table = table.sort_values("best_mean", ascending=False, kind="stable").reset_index(drop=True)
    table.insert(0, "rank", np.arange(1, len(table) + 1))
    cols = ["rank", "label", "source", "run", "observations", "solution", "n", "n_best", "mean_all"]
    cols += ["best_mean", "best_se", "predicted", "predicted_lower", "predicted_upper", "within_ci"]
    cols += ["predicted_pi_lower", "predicted_pi_upper", "within_pi"]
    return table[cols]


def _reused_sets(cells: pd.DataFrame, validation: pd.DataFrame, factors: list[str]) -> set[str]:
    """Observation sets whose validation rewards are exactly the design cells' rewards (reused cells)."""

    def rewards(df: pd.DataFrame) -> dict[str, np.ndarray]:
        obs = [canonical_observations(o, factors) for o in df["observations"]]
        y = pd.to_numeric(df[RESPONSE], errors="coerce").to_numpy(dtype=float)
        return {o: np.sort(y[np.array(obs) == o]) for o in set(obs)}

    design, valid = rewards(cells), rewards(validation)
    return {o for o, y in valid.items() if o in design and len(design[o]) == len(y) and np.allclose(design[o], y)}


def _label(row) -> str:
    if row.source == "design" and not pd.isna(row.run):
        return f"run {row.run}"
    if not pd.isna(row.solution):
        return f"solution {row.solution}"
    return f"set {row.observations or '(none)'}"


def summary_lines(table: pd.DataFrame) -> list[str]:
    """Human-readable outcome: each solution's rank, and whether the best one beat every design run."""
    lines = []
    sol = table[table["solution"].notna()]
    for row in sol.sort_values("solution").itertuples():
        lines.append(
            f"solution {row.solution} ({row.observations or '(none)'}, {row.source}): best-k mean "
            f"{row.best_mean:.1f}, rank {row.rank} of {len(table)}, predicted {row.predicted:.1f} "
            f"CI [{row.predicted_lower:.1f}, {row.predicted_upper:.1f}]"
            + (
                f", run-mean PI [{row.predicted_pi_lower:.1f}, {row.predicted_pi_upper:.1f}]"
                if pd.notna(row.predicted_pi_lower)
                else ""
            )
        )
    if len(sol) and "within_pi" in sol:
        below_ci = int((sol["best_mean"] < sol["predicted_lower"]).sum())
        below_pi = int((sol["best_mean"] < sol["predicted_pi_lower"]).sum())
        lines.append(
            f"{below_ci} of {len(sol)} predicted sets below their CI of the mean, {below_pi} below the run-mean PI"
        )
    success = bool(len(sol)) and int(sol["rank"].min()) == 1
    lines.append(
        "model validated: a predicted set scores highest of all" if success
        else "model not validated: a design run or another set scores higher than every predicted set"
    )  # fmt: skip
    return lines


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cells", required=True, help="design cells (Parquet)")
    parser.add_argument("--validation", required=True, help="validation cells for the top-k sets (Parquet)")
    parser.add_argument("--analysis", required=True, help="directory written by `hexpipe analyze`")
    parser.add_argument("--out", required=True, help="output table (.parquet)")


def run(args: argparse.Namespace) -> int:
    from hexpipe.atomic import write_parquet

    for p in (args.cells, args.validation):
        if not Path(p).is_file():
            raise FileNotFoundError(f"cells table not found: {p}")
    model, predictions = load_analysis(args.analysis)
    table = validation_table(pd.read_parquet(args.cells), pd.read_parquet(args.validation), model, predictions)
    write_parquet(table, args.out)
    print("\n".join(summary_lines(table)))
    return 0
