"""The anytime analysis (issue 25 item 1, hexpipe.doe.budgets): the study at several training budgets from its
own learning curves, and the budget × factor test."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import signal, stats
from synthetic import EPISODES, STUDY_TABLE

from hexpipe import results as L
from hexpipe.cli import main
from hexpipe.config import load_config
from hexpipe.doe.analysis import analyze
from hexpipe.doe.budgets import analyze_budgets, change_test, resolve_budgets, return_matrix, window_means

FACTORS = list("ABCDEFG")


# -- the response at a budget ----------------------------------------------------------------------------


def test_response_at_a_budget_is_the_running_average_at_that_episode():
    # two cells, returns 1..6 and 10, 20, ..., 60; window 3
    curves = pd.DataFrame(
        {
            "observations": ["A"] * 6 + [""] * 6,
            "replicant": 0,
            "episode": list(range(6)) * 2,
            "return": [1.0, 2, 3, 4, 5, 6] + [10.0, 20, 30, 40, 50, 60],
        }
    ).iloc[::-1]  # order in the table does not matter
    keys = pd.DataFrame({"observations": ["", "A"], "replicant": [0, 0]})
    returns, available = return_matrix(curves, keys, FACTORS)
    assert available == 6
    y = window_means(returns, [1, 2, 3, 5, 6], window=3)
    # by hand: e < window averages the e episodes there are (what a cell trained for e episodes reports)
    assert y[1].tolist() == [1.0, 1.5, 2.0, 4.0, 5.0]
    assert y[0].tolist() == [10.0, 15.0, 20.0, 40.0, 50.0]
    # the training loop's own running average (hexpipe.rl.train: np.mean(rets[-window:])) at each episode
    rets = [1.0, 2, 3, 4, 5, 6]
    assert [np.mean(rets[:e][-3:]) for e in (1, 2, 3, 5, 6)] == y[1].tolist()


def test_response_matches_the_running_average_column_of_the_synthetic_curves(results):
    cells = pd.read_parquet(results / L.CELLS_TABLE)
    curves = pd.read_parquet(results / L.CURVES_TABLE)
    window = int(load_config(results / "config.yaml")["presets"]["smoke"]["window"])
    r = pd.read_parquet(results / L.budget_table("responses"))
    merged = r.merge(
        curves.assign(budget=curves["episode"] + 1)[["observations", "replicant", "budget", "running_average"]],
        on=["observations", "replicant", "budget"],
    )
    assert len(merged) == len(r) == len(cells) * r["budget"].nunique()
    np.testing.assert_allclose(merged["final_average_reward"], merged["running_average"], rtol=1e-12)
    assert window == 3 and sorted(r["budget"].unique()) == [9, 18, 27, 36, 40]


def test_auto_budgets_and_bad_budgets():
    assert resolve_budgets("auto", 60, 20) == [20, 40, 60]  # demo
    assert resolve_budgets("auto", 1000, 250) == [250, 500, 750, 1000]  # thesis
    assert resolve_budgets("auto", 6, 3) == [3, 6]  # smoke
    assert resolve_budgets("auto", 70, 20) == [20, 40, 60, 70]
    assert resolve_budgets("auto", 1000, 20) == [180, 360, 540, 720, 900, 1000]  # at most 6 multiples, strided
    assert resolve_budgets("auto", 10, 20) == [5, 10]  # window longer than training
    assert resolve_budgets([60, 20], 60, 20) == [20, 60]
    assert resolve_budgets("10,30", 60, 20) == [10, 30]
    for spec, msg in (
        ([0, 20], "below 1"),
        ([20, 61], "exceeds the 60 episodes"),
        ([20, 20], "repeat"),
        ([20.5, 40], "whole number"),
        (["x", 40], "not a number"),
        ([40], "at least two"),
        (7, "auto"),
    ):
        with pytest.raises(ValueError, match=msg):
            resolve_budgets(spec, 60, 20)


# -- the analysis at each budget --------------------------------------------------------------------------


def test_at_the_full_budget_the_analysis_is_the_ordinary_one(results):
    cfg = load_config(results / "config.yaml")
    cells = pd.read_parquet(results / L.CELLS_TABLE)
    curves = pd.read_parquet(results / L.CURVES_TABLE)
    a = analyze_budgets(cells, curves, cfg, budgets=[20, EPISODES])
    plain, full = analyze(cells, cfg), a.results[EPISODES]
    assert full.final.terms == plain.final.terms
    np.testing.assert_allclose(full.final.params, plain.final.params, rtol=1e-9)
    assert full.scale == pytest.approx(plain.scale, rel=1e-9)
    assert full.top_k["observations"].tolist() == plain.top_k["observations"].tolist()
    for model in ("model", "iqm"):
        got, want = full.model_document()["costs"][model], plain.model_document()["costs"][model]
        assert got.keys() == want.keys()
        for key, v in want.items():
            assert got[key] == (pytest.approx(v, rel=1e-6) if isinstance(v, float) else v), key
    s = a.tables["summary"].set_index("budget")
    assert s.loc[EPISODES, "cost_cheapest_as_good"] == plain.model_document()["costs"]["model"]["cheapest_as_good"]
    assert s.loc[EPISODES, "r2_pred"] == pytest.approx(plain.final.r2_pred)
    # the effects table is the all-replicants model's main effects on Y, with a t interval
    e = a.tables["effects"].set_index(["budget", "factor"])
    t = plain.fits["all_replicants"].term_table().set_index("term")
    q = stats.t.ppf(0.975, plain.fits["all_replicants"].df_resid)
    assert e.loc[(EPISODES, "C"), "effect"] == pytest.approx(t.loc["C", "effect"])
    assert e.loc[(EPISODES, "C"), "ci_upper"] == pytest.approx(t.loc["C", "effect"] + 2 * q * t.loc["C", "se_coef"])
    # and at 20 episodes it is analyze() on the responses at 20
    at20 = cells.assign(
        final_average_reward=a.tables["responses"].query("budget == 20")["final_average_reward"].to_numpy()
    )
    assert analyze(at20, cfg).final.terms == a.results[20].final.terms
    terms20 = a.tables["terms"].query("budget == 20")["term"].tolist()
    assert terms20 == [x for x in a.results[20].final.terms if x != "1"]


def test_cells_and_curves_of_different_studies_are_refused(results):
    cfg = load_config(results / "config.yaml")
    cells = pd.read_parquet(results / L.CELLS_TABLE)
    curves = pd.read_parquet(results / L.CURVES_TABLE)
    other = cells.copy()
    other.loc[5, "final_average_reward"] += 1.0
    with pytest.raises(ValueError, match="not the mean of its curve's last 3 returns"):
        analyze_budgets(other, curves, cfg)
    with pytest.raises(ValueError, match="no learning curve"):
        analyze_budgets(cells, curves[curves["replicant"] != 1], cfg)
    gap = curves[~((curves["observations"] == "A") & (curves["episode"] == 3))]
    with pytest.raises(ValueError, match="not episodes 0, 1, 2"):
        analyze_budgets(cells, gap, cfg)


# -- the budget × factor test ----------------------------------------------------------------------------

X_STUDY = np.repeat(STUDY_TABLE[FACTORS].to_numpy(float), 3, axis=0)  # 32 runs x 3 replicants


def test_with_two_budgets_the_test_is_the_paired_t_test():
    import statsmodels.api as sm

    rng = np.random.default_rng(3)
    y0 = rng.normal(0, 100, len(X_STUDY))
    y = np.column_stack([y0, y0 + 30 * X_STUDY[:, 1] + rng.normal(0, 20, len(X_STUDY))])
    ct = change_test(y, X_STUDY, FACTORS, 0.05).set_index("factor")
    ols = sm.OLS(y[:, 1] - y[:, 0], sm.add_constant(X_STUDY)).fit()
    np.testing.assert_allclose(ct["p"].to_numpy(), ols.pvalues[1:], rtol=1e-8)
    np.testing.assert_allclose(ct["change"].to_numpy(), 2 * ols.params[1:], rtol=1e-10)
    np.testing.assert_allclose(ct["se"].to_numpy(), 2 * ols.bse[1:], rtol=1e-10)
    assert ct.loc["B", "significant"] and ct.loc["B", "change"] == pytest.approx(60, abs=10)
    # effect at each end: the difference of means on - off
    on = X_STUDY[:, 2] > 0
    assert ct.loc["C", "effect_first"] == pytest.approx(y[on, 0].mean() - y[~on, 0].mean())


def null_curves(rng, X: np.ndarray, change: float = 0.0, episodes: int = 60) -> np.ndarray:
    """Returns (cells × episodes) of the cells with ±1 levels ``X`` under a null where the factors' effects
    never change with training, but every cell carries a heavy-tailed offset, a learn-or-fail switch at a
    random episode (independent of the factors; mean 2/3 of the training) and AR(1) noise through all its
    episodes: the budgets' responses of a cell correlate strongly (≈ 0.85 between 20 and 40 of 60
    episodes). ``change`` adds a drift of B's effect over the training (the alternative)."""
    n = len(X)
    t = np.arange(episodes)
    g = 1800 * X[:, 2] + 600 * X[:, 1] - 250 * X[:, 5]
    offset = 2000 * rng.standard_t(3, n)
    learn = rng.geometric(1.5 / episodes, n)
    level = np.where(t[None, :] >= learn[:, None], 0.0, -8000.0)
    noise = signal.lfilter([1.0], [1.0, -0.7], rng.normal(0, 800, (n, episodes)), axis=1)
    drift = change * X[:, 1:2] * (t[None, :] / episodes)
    return -2000 + g[:, None] + offset[:, None] + level + noise + drift


def independence_test(y: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The version that treats every (cell, budget) response as an independent observation: one OLS on the
    stacked responses with budget, factor and factor × budget terms, the F test of each factor's
    interaction terms. Its p-values per factor."""
    n, B = y.shape
    k = X.shape[1]
    xs, bud = np.tile(X, (B, 1)), np.repeat(np.eye(B), n, axis=0)
    inter = np.column_stack([xs[:, j] * bud[:, b] for j in range(k) for b in range(1, B)])
    M, yy = np.column_stack([bud, xs, inter]), y.T.ravel()
    xtx = np.linalg.inv(M.T @ M)
    beta = xtx @ M.T @ yy
    df = len(yy) - M.shape[1]
    s2 = float(((yy - M @ beta) ** 2).sum() / df)
    p = []
    for j in range(k):
        idx = [B + k + j * (B - 1) + b for b in range(B - 1)]
        bb = beta[idx]
        F = bb @ np.linalg.solve(xtx[np.ix_(idx, idx)] * s2, bb) / (B - 1)
        p.append(stats.f.sf(F, B - 1, df))
    return np.array(p)


def test_budget_factor_test_holds_its_level_at_the_study_shape():
    """32 runs × 3 replicants, 60 episodes, window 20, budgets 20/40/60 (the demo study), 1000 studies under
    the null: each factor's test rejects at its 5 % level, and Holm keeps the family-wise rate at 5 %. The
    version that assumes independence is far too conservative here (the cells' shared offsets inflate its
    error variance) and so misses a real change that the paired test finds."""
    rng = np.random.default_rng(2025)
    budgets = resolve_budgets("auto", 60, 20)
    assert budgets == [20, 40, 60]
    p, fw, p_ind, corr = [], [], [], []
    for _ in range(1000):
        y = window_means(null_curves(rng, X_STUDY), budgets, 20)
        ct = change_test(y, X_STUDY, FACTORS, 0.05)
        p.append(ct["p"].to_numpy())
        fw.append(bool(ct["significant"].any()))
        p_ind.append(independence_test(y, X_STUDY))
        corr.append(np.corrcoef(y[:, 0], y[:, 1])[0, 1])
    p, p_ind = np.array(p), np.array(p_ind)
    assert np.median(corr) > 0.7  # strongly correlated across budgets
    level = (p < 0.05).mean()
    assert 0.04 < level < 0.06, level  # 7000 tests: SE ≈ 0.0026
    assert ((p < 0.05).mean(axis=0) < 0.075).all()
    assert np.mean(fw) < 0.065, np.mean(fw)
    assert (p_ind < 0.05).mean() < 0.005  # the independence version: ~0 rejections

    # power against a drift of B's effect by 1500 over the 60 episodes (≈ 1000 between 20 and 60)
    hit, hit_ind = [], []
    for _ in range(200):
        y = window_means(null_curves(rng, X_STUDY, change=1500.0), budgets, 20)
        hit.append(change_test(y, X_STUDY, FACTORS, 0.05).set_index("factor").loc["B", "p"] < 0.05)
        hit_ind.append(independence_test(y, X_STUDY)[1] < 0.05)
    assert np.mean(hit) > 0.6 and np.mean(hit_ind) < 0.2, (np.mean(hit), np.mean(hit_ind))


def test_a_planted_change_is_found_on_the_synthetic_study(results):
    ch = pd.read_parquet(results / L.budget_table("changes")).set_index("factor")
    # the synthetic curves approach each cell's response as y(1 − e^(−t/8)): every effect grows with training,
    # most C's (1800 per unit)
    assert ch.loc["C", "significant"] and ch.loc["C", "change"] > 0
    assert ch["p_holm"].idxmin() == "C"
    assert set(ch.columns) >= {"effect_first", "effect_last", "change", "se", "F", "df1", "df2", "p", "p_holm"}
    assert (ch["df1"] == 4).all() and (ch["df2"] == len(X_STUDY) - 7 - 1 - 4 + 1).all()


# -- the command line -----------------------------------------------------------------------------------


def test_cli_writes_its_tables_and_refuses_bad_budgets(results, tmp_path, capsys):
    out = tmp_path / "budgets"
    args = ["budgets", "--cells", str(results / L.CELLS_TABLE), "--curves", str(results / L.CURVES_TABLE)]
    args += ["--config", str(results / "config.yaml"), "--out"]
    assert main([*args, str(out), "--budgets", "2,40"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{n}.parquet" for n in L.BUDGET_TABLES)
    s = pd.read_parquet(out / "summary.parquet")
    assert s["budget"].tolist() == [2, 40] and s["window"].tolist() == [3, 3]
    assert s["full_window"].tolist() == [False, True] and s["averaged"].tolist() == [2, 3]  # below the window
    assert {"cost_cheapest_as_good", "cost_cheapest_lower", "final_terms", "r2_pred", "S"} <= set(s.columns)
    top = pd.read_parquet(out / "top_k.parquet")
    assert top.groupby("budget").size().tolist() == [3, 3]
    assert "2 episodes: final model" in capsys.readouterr().out
    for bad, msg in (("0,40", "below 1"), ("10,41", "exceeds the 40 episodes"), ("40", "at least two")):
        dest = tmp_path / f"bad{bad}"
        assert main([*args, str(dest), "--budgets", bad]) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
        assert not dest.exists()
    missing = [*args[:4], str(tmp_path / "nope.parquet"), *args[5:], str(tmp_path / "x")]
    assert main(missing) == 2
    assert "curves table not found" in capsys.readouterr().err


# -- figures and report ---------------------------------------------------------------------------------


def test_budget_figures_are_drawn(results):
    import json

    manifest = {m["id"]: m for m in json.loads((results / L.MANIFEST).read_text())}
    for fid in ("budget_effects", "budget_terms"):
        assert manifest[fid]["section"] == "budget"
        assert (results / "figures" / manifest[fid]["png"]).stat().st_size > 1000
    assert "9, 18, 27, 36, 40 episodes" in manifest["budget_effects"]["caption"]
    assert "In every budget's model: A, B, C" in manifest["budget_terms"]["caption"]


def test_report_has_the_budget_section(results):
    import re

    from hexpipe.doe.budgets import findings
    from hexpipe.report.page import build_report

    html = build_report(results)
    assert '<a href="#budget">How the answer moves with training</a>' in html
    i = html.index('<section id="budget"><h2>How the answer moves with training</h2>')
    text = re.sub(r"<[^>]+>", "", html[i : html.index("</section>", i)])
    t = {n: pd.read_parquet(results / L.budget_table(n)) for n in L.BUDGET_TABLES}
    fd = findings(t["summary"], t["terms"], t["top_k"], t["changes"])
    assert "Terms in the final model at every budget: " + ", ".join(fd["always"]) in text
    assert "Factors whose effect changes: " + ", ".join(fd["changing"]) in text
    assert ("The top 3 sets are the same at every budget" in text) == fd["top_same"]
    assert "Budget × factor test" in text
