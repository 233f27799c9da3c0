"""Issue 26: published, replicated factorial examples through hexpipe's analysis.

Both are from D. C. Montgomery, *Design and Analysis of Experiments* (Wiley); the data and the ANOVA
numbers below are the book's (8th edition: Example 6.1 is the 2^2 chemical process in Section 6.2, the
plasma etch is Example 6.1's 2^3 of Section 6.4, Table 6.4 data and Table 6.6 ANOVA). Every number the tests
assert is also recomputed independently here (statsmodels' formula OLS and ANOVA, with the factors as
±1 codes), and compared with the book at the book's printed precision.

hexpipe's additions are checked for sanity on the same data: the run-mean PI lies between the CI of the
mean and the one-cell PI and is the OLS PI of the run means; the IQM model (3 and 2 replicants: the IQM
is the mean) gives the same coefficients as OLS, with t tests on Σ(n − 1) degrees of freedom — i.e.
exactly the textbook's tests — where before issue 26 its z tests on bootstrap variances gave the etch's
gap (A) p ≈ 1e-9 against the book's 0.0027.
"""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from statsmodels.stats.anova import anova_lm

from hexpipe.config import load_config
from hexpipe.doe import analysis as an
from hexpipe.doe import ols
from hexpipe.doe.terms import model_matrix

# Montgomery, 2^2 chemical process (A reactant concentration 15/25 %, B catalyst 1/2 lb), yield, 3
# replicates; treatment totals (1) 80, a 100, b 60, ab 90.
YIELD = {"": [28, 25, 27], "A": [36, 32, 32], "B": [18, 19, 23], "AB": [31, 30, 29]}
# Montgomery, 2^3 plasma etch (A gap, B C2F6 gas flow, C RF power), etch rate in Å/min, 2 replicates.
ETCH = {
    "": [550, 604],
    "A": [669, 650],
    "B": [633, 601],
    "AB": [642, 635],
    "C": [1037, 1052],
    "AC": [749, 868],
    "BC": [1075, 1063],
    "ABC": [729, 860],
}


def cells_of(data: dict[str, list[float]]) -> pd.DataFrame:
    rows = [
        {"observations": o, "replicant": r + 1, "final_average_reward": float(y)}
        for o, ys in data.items()
        for r, y in enumerate(ys)
    ]
    return pd.DataFrame(rows)


def config_for(factors: str) -> dict:
    """The study's config on a full factorial in ``factors``: untransformed, nothing trimmed."""
    c = copy.deepcopy(load_config())
    c["design"] = {"factors": {f: f"factor {f}" for f in factors}, "generators": {}, "model_order": len(factors)}
    c["costs"] = {"unit": "USD", "groups": {f: 1.0 for f in factors}}
    c["analysis"].update(trim_worst=0, transform="none", bootstrap_reps=200)
    return c


def reference_anova(data: dict[str, list[float]], factors: str):
    """statsmodels: OLS on ±1 codes with every interaction, and its type-I ANOVA table."""
    cells = cells_of(data)
    for f in factors:
        cells[f] = np.where(cells["observations"].str.contains(f), 1.0, -1.0)
    formula = "final_average_reward ~ " + "*".join(factors)
    ols = smf.ols(formula, cells).fit()
    return ols, anova_lm(ols)


@pytest.fixture(scope="module")
def chemical():
    return an.analyze(cells_of(YIELD), config_for("AB"))


@pytest.fixture(scope="module")
def etch():
    return an.analyze(cells_of(ETCH), config_for("ABC"))


def terms_of(result, stage: str = "all_replicants") -> pd.DataFrame:
    return result.term_tables()[stage].set_index("term")


def test_chemical_process_2x2_effects_and_anova(chemical):
    """Book: effects A 8.33, B −5.00, AB 1.67; SS_A 208.33, SS_B 75.00, SS_AB 8.33, SS_E 31.34 on 8 df
    (MS_E 3.92); F 53.15, 19.13, 2.13; p A < 0.0001, B 0.0024, AB 0.1826; ŷ = 27.5 + 4.17 x₁ − 2.50 x₂."""
    t = terms_of(chemical)
    assert t.loc[["A", "B", "AB"], "effect"].round(2).tolist() == [8.33, -5.00, 1.67]
    assert round(t.loc["1", "coef"], 2) == 27.50
    fit = chemical.fits["all_replicants"]
    assert fit.df_resid == 8 and round(fit.sse, 2) == 31.33  # the book prints 31.34 (from rounded SS)
    assert round(fit.sigma2, 2) == 3.92
    assert t.loc["A", "p"] < 1e-4 and round(t.loc["B", "p"], 4) == 0.0024
    assert round(t.loc["AB", "p"], 3) == 0.183  # the book prints 0.1826 (from its rounded sums of squares)
    f_stat = t["t"] ** 2
    assert [round(f_stat[x], 2) for x in ("A", "B", "AB")] == [53.19, 19.15, 2.13]  # book: 53.15, 19.13, 2.13
    ols, aov = reference_anova(YIELD, "AB")
    assert np.allclose(aov["sum_sq"].to_numpy()[:3], [208.3333, 75.0, 8.3333], atol=1e-3)
    assert np.allclose([t.loc[x, "p"] for x in ("A", "B", "AB")], aov["PR(>F)"].to_numpy()[:3])
    assert np.isclose(fit.r2, ols.rsquared) and round(fit.r2, 4) == 0.9030


def test_plasma_etch_2x3_effects_and_anova(etch):
    """Book: effects A −101.625, B 7.375, C 306.125, AB −24.875, AC −153.625, BC −2.125, ABC 5.625;
    SS_E 18,020.50 on 8 df (MS_E 2252.56); p A 0.0027, C < 0.0001, AC 0.0002, B 0.7639, AB 0.3252,
    BC 0.9308, ABC 0.8186; R² 0.9661."""
    t = terms_of(etch)
    book = {"A": -101.625, "B": 7.375, "C": 306.125, "AB": -24.875, "AC": -153.625, "BC": -2.125, "ABC": 5.625}
    assert np.allclose([t.loc[k, "effect"] for k in book], list(book.values()), atol=1e-9)
    fit = etch.fits["all_replicants"]
    assert fit.df_resid == 8 and np.isclose(fit.sse, 18020.50) and round(fit.sigma2, 2) == 2252.56
    p = {k: round(t.loc[k, "p"], 4) for k in book}
    assert p == {"A": 0.0027, "B": 0.7639, "C": 0.0, "AB": 0.3252, "AC": 0.0002, "BC": 0.9308, "ABC": 0.8186}
    assert t.loc["C", "p"] < 1e-4 and round(fit.r2, 4) == 0.9661
    _, aov = reference_anova(ETCH, "ABC")
    ss = dict(zip(aov.index, aov["sum_sq"], strict=True))
    assert np.isclose(ss["A"], 41310.5625) and np.isclose(ss["C"], 374850.0625) and np.isclose(ss["A:C"], 94402.5625)
    # the elimination (α 0.05, hierarchy) keeps A, B, C (main effects stay) and AC — the book's model
    assert etch.final.terms == ["1", "A", "B", "C", "AC"]


@pytest.mark.parametrize("name", ["chemical", "etch"])
def test_iqm_model_gives_the_textbook_tests(name, request):
    """At 2–3 replicants the IQM is the mean: the IQM model's coefficients are OLS's and its t tests on
    Σ(n − 1) df with s²/n variances are the textbook's (pooled MS_E, balanced), so e.g. A's p is 0.0027."""
    result = request.getfixturevalue(name)
    ols, iqm = terms_of(result), terms_of(result, "iqm_full")
    assert np.allclose(iqm["coef"], ols["coef"])
    assert np.allclose(iqm["p"], ols["p"])
    assert result.fits["iqm_full"].test_df == result.fits["all_replicants"].df_resid
    if name == "etch":
        assert round(iqm.loc["A", "p"], 4) == 0.0027


def test_run_mean_pi_is_sane_on_textbook_data(etch):
    """Etch, final model A + B + C + AC. With ``pi_reference: reduced`` the run-mean PI of a new run of 2
    is the OLS PI of the 8 run means on that model (t with 8 − 5 = 3 df): wider than the CI of the mean,
    narrower than the one-etch PI. With the default ``main_effects`` reference the large, real AC counts as
    lack of fit (df 4): the interval is then conservative, wider than the one-observation PI."""
    c = config_for("ABC")
    c["analysis"].update(pi_reference="reduced", selection="none")  # the textbook's model, as if fixed in advance
    result = an.analyze(cells_of(ETCH), c)
    pred = result.predictions
    assert (pred["pi_mean_lower"] < pred["ci_lower"]).all() and (pred["pi_mean_upper"] > pred["ci_upper"]).all()
    assert (pred["pi_mean_upper"] < pred["pi_upper"]).all()
    comp = result.final.error_components
    assert comp.df_pure_error == 8 and comp.df_lack_of_fit == 3 and comp.df_run_mean_pi == 3
    means = cells_of(ETCH).groupby("observations")["final_average_reward"].mean()
    runs = ols.all_combinations(result.design).set_index("observations").loc[means.index]
    X = model_matrix(runs, result.final.terms).to_numpy()
    import statsmodels.api as sm

    frame = sm.OLS(means.to_numpy(), X).fit().get_prediction(X).summary_frame(alpha=0.10)
    mine = pred.set_index("observations").loc[means.index]
    assert np.allclose(mine["pi_mean_lower"], frame["obs_ci_lower"])
    # the elimination chose AC: counted κ times (selection: worst_case), the interval is wider
    selected = an.analyze(cells_of(ETCH), {**c, "analysis": {**c["analysis"], "selection": "worst_case"}})
    assert selected.final.selected == ("AC",)
    assert (selected.predictions["pi_mean_upper"] > pred["pi_mean_upper"]).all()
    default = etch.predictions
    assert etch.final.error_components.df_lack_of_fit == 4
    assert (default["pi_mean_upper"] - default["fit"] > pred["pi_mean_upper"].max() - pred["fit"].max()).all()
    with pytest.raises(ValueError, match="pi_reference"):
        an.analyze(cells_of(ETCH), {**c, "analysis": {**c["analysis"], "pi_reference": "full"}})
