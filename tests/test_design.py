"""The fractional-factorial design: thesis Table 16/17 run order, aliasing (Appendix A), model terms."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from hexpipe.cli import main
from hexpipe.config import DEFAULT_CONFIG, load_config
from hexpipe.doe.design import (
    CONSTANT,
    Design,
    DesignError,
    build_design,
    canonical_observations,
    design_from_config,
    minitab_generators,
    model_terms,
    multiply,
)

FACTORS = list("ABCDEFG")
STUDY = {"F": "ABCD", "G": "ABDE"}

# Thesis Table 17, runs 1-20 (the legible rows): the observation set of each run in standard order.
TABLE_17_SETS = [
    "FG", "A", "B", "ABFG", "CG", "ACF", "BCF", "ABCG", "D", "ADFG",
    "BDFG", "ABD", "CDF", "ACDG", "BCDG", "ABCDF", "EF", "AEG", "BEG", "ABEF",
]  # fmt: skip

# SPEC §6: the 32 model terms of the study's design.
SPEC_TERMS = (
    ["1"] + FACTORS
    + "AB AC AD AE AF AG BC BD BE BF BG CD CE CF CG DE DF DG".split()
    + "ACE ACG BCE BCG CDE CDG".split()
)  # fmt: skip


@pytest.fixture(scope="module")
def study() -> Design:
    return Design.create(FACTORS, STUDY)


def test_standard_order_matches_thesis_table_17(study):
    table = study.table()
    assert list(table.columns) == ["run", *FACTORS, "observations"]
    assert table["run"].tolist() == list(range(1, 33))
    assert table["observations"].head(20).tolist() == TABLE_17_SETS
    assert table["observations"].iloc[-1] == "ABCDEFG"  # run 32: all seven observations
    assert table["observations"].iloc[30] == "BCDE"  # run 31 (thesis: = solution 3)


def test_yates_bits_and_generated_columns(study):
    t = study.table()
    i = t["run"].to_numpy() - 1
    for j, f in enumerate("ABCDE"):
        assert np.array_equal(t[f], np.where((i >> j) & 1, 1, -1))
    assert np.array_equal(t["F"], t.A * t.B * t.C * t.D)
    assert np.array_equal(t["G"], t.A * t.B * t.D * t.E)
    assert t[FACTORS].isin([-1, 1]).all().all() and t[FACTORS].dtypes.eq("int64").all()
    assert t["observations"].is_unique


def test_defining_relation_resolution_and_aliases(study):
    assert study.defining_relation() == ["CEFG", "ABCDF", "ABDEG"]
    assert study.resolution() == 4 and study.resolution_label() == "IV"
    for a, b in [("CE", "FG"), ("CF", "EG"), ("CG", "EF")]:
        assert b in study.alias_chain(a)
    assert multiply("ABCDF", "ABDEG", order=FACTORS) == "CEFG"


def test_model_terms_are_the_spec_32(study):
    assert study.model_terms(3) == SPEC_TERMS
    assert model_terms(FACTORS, STUDY) == SPEC_TERMS
    assert model_terms(FACTORS, STUDY, include_constant=False) == SPEC_TERMS[1:]


def test_model_matrix_is_orthogonal(study):
    from hexpipe.doe.terms import model_matrix

    X = model_matrix(study.table(), SPEC_TERMS).to_numpy()
    assert np.array_equal(X.T @ X, 32 * np.eye(32))


def test_alias_table_partitions_all_128_words(study):
    aliases = study.alias_table(3)
    assert len(aliases) == 32 and aliases["in_model"].all()
    assert aliases["term"].tolist() == SPEC_TERMS
    words = [w for chain in aliases["chain"] for w in chain.split(" + ")]
    assert len(words) == 128 and len(set(words)) == 128  # every word in exactly one chain (I included)
    row = aliases.set_index("term")
    assert row.loc[CONSTANT, "chain"] == "I + CEFG + ABCDF + ABDEG"
    assert row.loc["A", "chain"] == "A + BCDF + BDEG + ACEFG"
    assert row.loc["CE", "aliases"].split(" + ")[0] == "FG"
    # aliases up to a chosen order
    short = study.alias_table(3, alias_order=3).set_index("term")
    assert short.loc["A", "aliases"] == "" and short.loc["C", "aliases"] == "EFG"


def test_alias_table_marks_chains_outside_a_lower_order_model(study):
    aliases = study.alias_table(max_order=2)
    assert len(aliases) == 32
    assert set(aliases.loc[~aliases["in_model"], "term"]) == {"ACE", "ACG", "BCE", "BCG", "CDE", "CDG"}


def test_full_factorial_128_runs():
    full = Design.create(FACTORS, {})
    t = full.table()
    assert len(t) == 128 and t["observations"].is_unique and full.resolution() is None
    assert len(full.model_terms(3)) == 1 + 7 + 21 + 35
    assert len(full.alias_table(3)) == 128


def test_minitab_16_run_eighth_fraction():
    gens = minitab_generators(7, 16)
    assert gens == {"E": "ABC", "F": "BCD", "G": "ACD"}
    d = Design.create(FACTORS, gens)
    t = d.table()
    assert len(t) == 16 and t["observations"].is_unique and d.resolution() == 4
    for f in FACTORS:  # resolution IV: main effects clear of 2-factor interactions
        assert min(len(w) for w in d.alias_chain(f)[1:]) == 3
    assert len(d.model_terms(3)) == 16


def test_minitab_defaults_reproduce_the_study():
    assert minitab_generators(7, 32) == STUDY
    assert minitab_generators(7, 128) == {}
    with pytest.raises(DesignError, match="no stored Minitab default"):
        minitab_generators(7, 24)


@pytest.mark.parametrize(
    "factors, generators, message",
    [
        (FACTORS, {"G": "ABX"}, "unknown factor X"),
        (FACTORS, {"H": "ABC"}, "H is not a factor"),
        (["A", "B", "C", "A"], {}, "duplicated factor"),
        (FACTORS, {"F": "AAB"}, "repeated in the word"),
        (FACTORS, {"F": "FAB"}, "appears in its own word"),
        (FACTORS, {"F": "ABCD", "G": "ABF"}, "base factors only"),
        (FACTORS, {"F": ""}, "empty word"),
        (FACTORS, {"F": "A"}, "aliases A with F"),
        (FACTORS, {"F": "ABC", "G": "ABC"}, "cannot estimate the main effects clear"),
        (["A", "b"], {}, "single capital letters"),
    ],
)
def test_bad_designs_are_refused(factors, generators, message):
    with pytest.raises(DesignError, match=message):
        Design.create(factors, generators)


def test_generators_as_strings():
    assert build_design(FACTORS, ["F=ABCD", "G = ABDE"]).equals(build_design(FACTORS, STUDY))
    with pytest.raises(DesignError, match="not of the form"):
        build_design(FACTORS, ["F:ABCD"])


def test_canonical_observations():
    assert canonical_observations("gf", FACTORS) == "FG"
    assert canonical_observations("A,C+B", FACTORS) == "ABC"
    assert canonical_observations(None, FACTORS) == ""
    assert canonical_observations("none", FACTORS) == ""
    with pytest.raises(DesignError, match="unknown letter"):
        canonical_observations("AZ", FACTORS)
    with pytest.raises(DesignError, match="repeated"):
        canonical_observations("AA", FACTORS)


def test_design_from_config_variants():
    cfg = load_config()["design"]
    assert design_from_config(cfg).generators == STUDY
    assert design_from_config(cfg, runs=16).runs == 16
    assert design_from_config(dict(cfg, generators="minitab", runs=16)).generators == minitab_generators(7, 16)
    with pytest.raises(DesignError, match="design.runs is not set"):
        design_from_config(dict(cfg, generators="minitab"))
    with pytest.raises(DesignError, match="not design.runs = 64"):
        design_from_config(dict(cfg, runs=64))


def test_every_word_product_is_symmetric_difference():
    for a, b in itertools.combinations(["AB", "BC", "ABC", "CEFG", ""], 2):
        assert set(multiply(a, b)) == set(a) ^ set(b)


def test_cli_design_writes_tables(tmp_path, capsys):
    assert main(["design", "--out", str(tmp_path / "d")]) == 0
    design = pd.read_parquet(tmp_path / "d" / "design.parquet")
    aliases = pd.read_parquet(tmp_path / "d" / "aliases.parquet")
    assert design["observations"].head(20).tolist() == TABLE_17_SETS
    assert design.loc[0, "observations"] == "FG" and len(aliases) == 32
    assert "resolution IV" in capsys.readouterr().out
    assert main(["design", "--out", str(tmp_path / "e"), "--runs", "16"]) == 0
    assert len(pd.read_parquet(tmp_path / "e" / "design.parquet")) == 16
    assert main(["design", "--out", str(tmp_path / "f"), "--runs", "128"]) == 0
    assert len(pd.read_parquet(tmp_path / "f" / "design.parquet")) == 128


def test_cli_bad_generator_exits_2(tmp_path, capsys):
    cfg = tmp_path / "bad.yaml"
    text = DEFAULT_CONFIG.read_text()
    cfg.write_text(text.replace("generators: {F: ABCD, G: ABDE}", "generators: {F: ABCD, G: ABDX}"))
    assert main(["design", "--config", str(cfg), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "hexpipe design: error:" in err and "unknown factor X" in err
    assert not (tmp_path / "x" / "design.parquet").exists()


def test_default_config_is_valid():
    cfg = load_config()
    assert cfg["analysis"]["scale_bounds"] == [100.0, 1.0e6]


# -- fold-over (issue 18) ------------------------------------------------------------------------------


@pytest.mark.parametrize("letter, kept", [("C", "ABDEG"), ("F", "ABDEG"), ("E", "ABCDF"), ("G", "ABCDF")])
def test_folding_on_c_e_f_or_g_removes_cefg_and_leaves_resolution_v(letter, kept):
    """Each of C, E, F, G is in CEFG and in one of the two 5-letter words: the fold removes CEFG and that
    word (issue 18 says ABDEG stays for all four; it does for C and F, E and G keep ABCDF)."""
    d = Design.create(FACTORS, {"F": "ABCD", "G": "ABDE"}, fold=letter)
    assert d.defining_relation() == [kept] and d.resolution_label() == "V" and d.runs == 64
    assert set(d.block_words()) == {"CEFG", "ABCDF", "ABDEG"} - {kept}


@pytest.mark.parametrize("fold, relation", [("all", ["CEFG"]), ("A", ["CEFG"]), ("D", ["CEFG"])])
def test_folding_on_all_or_a_factor_outside_cefg_keeps_cefg(fold, relation):
    d = Design.create(FACTORS, {"F": "ABCD", "G": "ABDE"}, fold=fold)
    assert d.defining_relation() == relation and d.resolution_label() == "IV"


@pytest.mark.parametrize("fold", ["C", "all"])
def test_folded_table_and_alias_table_match_the_defining_relation(fold):
    half = Design.create(FACTORS, {"F": "ABCD", "G": "ABDE"})
    d = half.folded(fold)
    t = d.table()
    assert len(t) == 64 and t["observations"].is_unique and t["run"].tolist() == list(range(1, 65))
    first, second = t[t.block == 1], t[t.block == 2]
    pd.testing.assert_frame_equal(
        first.drop(columns="block").reset_index(drop=True), half.table()[t.columns.drop("block")]
    )
    flipped = list(FACTORS) if fold == "all" else [fold]
    assert (second[flipped].to_numpy() == -first[flipped].to_numpy()).all()
    # every word of the combined relation is constant (+1) over all 64 runs; every block word is +1 in
    # the first half and -1 in the fold
    for w in d.defining_relation():
        assert (np.prod([t[c] for c in w], axis=0) == 1).all(), w
    for w in d.block_words():
        col = np.prod([t[c] for c in w], axis=0)
        assert (col[t.block == 1] == 1).all() and (col[t.block == 2] == -1).all(), w
    # the alias table: 64 chains, each a term times the relation, the block's chains flagged
    a = d.alias_table(3)
    assert len(a) == 64
    for row in a.itertuples():
        members = set(row.chain.split(" + "))
        rep = "" if row.term == "1" else row.term
        assert members == {w or "I" for w in d.alias_chain(rep)}
        assert row.block == bool(members & set(d.block_words()))
    assert a["block"].sum() == 1 and not a.loc[a["block"], "in_model"].any()


def test_fold_is_validated():
    base = Design.create(FACTORS, {"F": "ABCD", "G": "ABDE"})
    with pytest.raises(DesignError, match="one of the factors ABCDEFG, got 'H'"):
        base.folded("H")
    with pytest.raises(DesignError, match="full factorial"):
        Design.create(FACTORS, {}).folded("C")
    with pytest.raises(DesignError, match="folded again"):
        base.folded("C").folded("E")
    with pytest.raises(DesignError, match="one of the factors"):
        design_from_config({"factors": {f: f for f in FACTORS}, "generators": {"F": "ABCD", "G": "ABDE"}, "fold": "x"})
