"""Intervals after backward elimination (issue 26): the kept interactions' variance counts κ times."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from scipy import integrate, stats
from synthetic import cells_from  # noqa: I001

from hexpipe.config import load_config
from hexpipe.doe import analysis as an
from hexpipe.doe import ols
from hexpipe.doe.design import Design

STUDY = Design.create(list("ABCDEFG"), {"F": "ABCD", "G": "ABDE"})
TABLE = STUDY.table()
TERMS = STUDY.model_terms(3)


def conditional_mse(mu: float, c: float) -> float:
    """E[(Z − μ)² | |Z| ≥ c] for Z ~ N(μ, 1), by quadrature."""

    def part(lo: float, hi: float) -> tuple[float, float]:
        m = integrate.quad(lambda z: (z - mu) ** 2 * stats.norm.pdf(z - mu), lo, hi)[0]
        return m, stats.norm.cdf(hi - mu) - stats.norm.cdf(lo - mu)

    (m1, p1), (m2, p2) = part(c, np.inf), part(-np.inf, -c)
    return (m1 + m2) / (p1 + p2)


def test_kappa_is_the_conditional_mean_square_and_bounds_every_truth():
    assert np.isclose(ols.selection_inflation(0.0), 1.0)
    assert np.isclose(ols.selection_inflation(1.959964), 5.582, atol=1e-3)
    z = np.random.default_rng(0).standard_normal(2_000_000)
    kept = z[np.abs(z) >= 1.96]
    assert np.isclose(np.mean(kept**2), ols.selection_inflation(1.96), rtol=0.02)
    for c in (0.7, 1.96, 2.6):
        k = ols.selection_inflation(c)
        assert np.isclose(conditional_mse(0.0, c), k, rtol=1e-6)
        # the worst case over the true coefficient is μ = 0: κ bounds a real term's error too
        assert max(conditional_mse(mu, c) for mu in np.linspace(0.1, 6, 30)) < k
    # with the SE estimated on df degrees of freedom the test keeps |Z| ≥ c·√W, W ~ χ²_df/df
    rng = np.random.default_rng(1)
    df, c = 24, stats.t.isf(0.025, 24)
    w = rng.chisquare(df, z.size) / df
    k = ols.selection_inflation(c, df)
    assert np.isclose(np.mean(z[np.abs(z) >= c * np.sqrt(w)] ** 2), k, rtol=0.02)
    assert k < ols.selection_inflation(c)  # an estimated SE keeps smaller draws than a known one
    for mu in (0.5, 1.0, 2.0, 3.0):
        kept = np.abs(z + mu) >= c * np.sqrt(w)
        assert np.mean(z[kept] ** 2) < k


def test_elimination_marks_the_terms_it_kept_and_only_those_are_inflated():
    rng = np.random.default_rng(5)
    truth = 1.5 * TABLE["C"].to_numpy() + 1.0 * (TABLE["B"] * TABLE["D"]).to_numpy()
    cells = an.prepare_cells(cells_from(truth[:, None] + rng.normal(0, 1, (32, 3))), STUDY)
    fit, _ = ols.backward_eliminate(lambda t: ols.fit_model(cells, t, cells["y"], "r"), TERMS, 0.05, "main")
    assert "BD" in fit.selected and set(fit.selected) == set(ols.removable_terms(fit.terms))
    full = ols.fit_model(cells, TERMS, cells["y"], "full")
    assert full.selected == () and np.allclose(full.selection_cov(), full.cov)
    factor = fit.selection_factor()
    c = stats.t.isf(0.025, fit.test_df)
    k = ols.selection_inflation(c, fit.test_df)
    for t, f in zip(fit.terms, factor, strict=True):
        assert np.isclose(f, k if t in fit.selected else 1.0)
    # a covariance wider than the test's moves the threshold: c' = c·SE_test/SE
    wide = 4.0 * fit.cov
    assert np.isclose(fit.selection_factor(wide)[fit.terms.index("BD")], ols.selection_inflation(c / 2, fit.test_df))


def _null_iqm_runs(rng: np.random.Generator) -> "an.pd.DataFrame":
    """One null study at run level, as the IQM model sees 3 replicants: the run mean, its variance s²/3
    on 2 degrees of freedom."""
    y = rng.normal(0.0, 1.0, (32, 3))
    return TABLE.assign(iqm=y.mean(axis=1), iqm_var=y.var(axis=1, ddof=1) / 3, iqm_df=2)


def test_reduced_iqm_ci_covers_as_a_model_fixed_in_advance_only_with_the_selection_counted():
    """Null studies at the default shape (32 runs, 3 replicants): the reduced IQM model's 90 % CI of
    every set's mean (truth 0). Without κ the kept spurious interactions make it cover ~84 %
    (docs/analysis.md, Calibration); with it, as the main-effects model fixed in advance covers
    (~91 %: the Welch–Satterthwaite df of 2-df run variances errs wide), within Monte-Carlo error."""
    rng = np.random.default_rng(26)
    combos = ols.all_combinations(STUDY)
    rates = {"worst_case": [], "none": [], "fixed": []}
    for _ in range(150):
        runs = _null_iqm_runs(rng)

        def fitter(t, runs=runs):
            y, v = runs["iqm"], runs["iqm_var"]
            return ols.fit_known_variance(runs, t, y, v, "iqm", 0.05, df=64.0, run_df=runs["iqm_df"])

        fit, _ = ols.backward_eliminate(fitter, TERMS, 0.05, "iqm")
        fixed = fitter(["1", *STUDY.factors])
        for mode, f in (("worst_case", fit), ("none", copy.copy(fit)), ("fixed", fixed)):
            if mode == "none":
                f.selected = ()
            frame = f.interval_frame(combos, 0.90)
            rates[mode].append(np.mean((frame["ci_lower"] <= 0) & (frame["ci_upper"] >= 0)))
    wc, none, fixed = (np.mean(rates[m]) for m in ("worst_case", "none", "fixed"))
    se = np.std(np.subtract(rates["worst_case"], rates["fixed"])) / np.sqrt(150)
    assert 0.88 <= fixed <= 0.93
    assert abs(wc - fixed) < max(3 * se, 0.01), (wc, fixed, se)
    assert none < wc - 0.03


def test_analysis_selection_setting(tmp_path):
    cfg = load_config()
    rng = np.random.default_rng(2)
    truth = 1.5 * TABLE["C"].to_numpy()
    cells = cells_from(truth[:, None] + rng.normal(0, 1, (32, 3)))
    cfg["analysis"].update(transform="none", bootstrap_reps=50)
    on = an.analyze(cells, cfg)
    cfg["analysis"]["selection"] = "none"
    off = an.analyze(cells, cfg)
    assert off.final.selected == () and off.fits["iqm_reduced"].selected == ()
    assert on.final.terms == off.final.terms  # the setting changes intervals, never the model
    width = lambda r: (r.predictions["pi_mean_upper"] - r.predictions["pi_mean_lower"]).to_numpy()  # noqa: E731
    if on.final.selected:
        assert (width(on) >= width(off) - 1e-12).all() and (width(on) > width(off)).any()
    else:
        assert np.allclose(width(on), width(off))
    cfg["analysis"]["selection"] = "sometimes"
    with pytest.raises(ValueError, match="analysis.selection"):
        an.Settings.from_config(cfg)


def test_predict_costs_from_model_json_is_the_analysis_cost_answer(tmp_path):
    """model.json carries Cov(b) with the selection counted: `hexpipe predict --costs` on it gives the
    analysis's own MCB bounds, not the ones of a model fixed in advance."""
    import pandas as pd

    from hexpipe.cli import main

    cfg = load_config()
    rng = np.random.default_rng(7)
    truth = 1500 * TABLE["C"].to_numpy() + 600 * (TABLE["B"] * TABLE["D"]).to_numpy() - 3000
    cells = cells_from(truth[:, None] + rng.normal(0, 600, (32, 3)))
    cfg["analysis"].update(transform="none", bootstrap_reps=50)
    result = an.analyze(cells, cfg)
    assert result.final.selected  # BD (at least) was chosen by the data
    an.write_outputs(result, tmp_path / "a")
    out = tmp_path / "ranking.parquet"
    assert main(["predict", "--coefficients", str(tmp_path / "a" / "model.json"), "--costs", "config/design.yaml",
                 "--out", str(out)]) == 0  # fmt: skip
    mine = pd.read_parquet(out).set_index("observations")
    theirs = result.costs.set_index("observations").loc[mine.index]
    assert np.allclose(mine["se_diff"], theirs["se_diff"], equal_nan=True)
    # the critical values are a seeded Monte Carlo over the sets in ranking order: equal within its error
    assert np.allclose(mine["mcb_lower"], theirs["mcb_lower"], rtol=0.03, equal_nan=True)
    doc = json.loads((tmp_path / "a" / "model.json").read_text())
    del doc["cov_params_selection"]  # a model.json from before: Cov(b) of the model as if fixed
    (tmp_path / "old.json").write_text(json.dumps(doc))
    assert main(["predict", "--coefficients", str(tmp_path / "old.json"), "--costs", "config/design.yaml",
                 "--out", str(out)]) == 0  # fmt: skip
    old = pd.read_parquet(out).set_index("observations").loc[mine.index]
    assert (old["se_diff"] < mine["se_diff"] - 1e-9).any() and (old["se_diff"] <= mine["se_diff"] + 1e-9).all()
