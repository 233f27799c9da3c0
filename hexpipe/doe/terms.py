"""Terms of the coded model: a term is a product of distinct factor letters (``"AC"``), ``"1"`` the
constant, ``"block"`` a folded design's block; its column is the product of its factors' ±1 levels.
Also how a model document's term names and covariance are read back (:func:`canonical_term`,
:func:`cov_matrix`).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import pandas as pd

from hexpipe.doe.design import BLOCK, CONSTANT

_CONSTANT_ALIASES = {"1", "i", "constant", "const", "intercept", ""}


def block_column(levels: pd.DataFrame) -> np.ndarray:
    """The coded block of a folded design: -1 for the first half, +1 for the fold; 0 (the average of
    the blocks, as a prediction for a new set takes it) where ``levels`` has no ``block``."""
    if "block" not in levels:
        return np.zeros(len(levels))
    return np.where(levels["block"].to_numpy() == 1, -1.0, 1.0)


def term_column(levels: pd.DataFrame, term: str) -> np.ndarray:
    """The coded column of a term: the product of its factors' ±1 levels (ones for the constant)."""
    if term == CONSTANT:
        return np.ones(len(levels))
    if term == BLOCK:
        return block_column(levels)
    return np.prod([levels[c].to_numpy(dtype=float) for c in term], axis=0)


def model_matrix(levels: pd.DataFrame, terms: list[str]) -> pd.DataFrame:
    """Columns of ``terms`` (named by term) for the factor levels in ``levels``."""
    return pd.DataFrame({t: term_column(levels, t) for t in terms}, index=levels.index)


def canonical_term(name: str, factors: list[str] | None = None) -> str:
    """``"A*C"``, ``"a:c"``, ``"AC"`` -> ``"AC"``; any spelling of the constant -> ``"1"``."""
    text = str(name).strip()
    if text.lower() in _CONSTANT_ALIASES:
        return CONSTANT
    letters = [c for c in text.upper() if c not in " *:·_-"]
    if not all("A" <= c <= "Z" for c in letters) or len(set(letters)) != len(letters):
        raise ValueError(f"term {name!r} is not a product of distinct factor letters")
    if factors is not None:
        unknown = [c for c in letters if c not in factors]
        if unknown:
            raise ValueError(f"term {name!r} uses unknown factor(s) {''.join(unknown)}")
        return "".join(f for f in factors if f in letters)
    return "".join(sorted(letters))


def cov_matrix(cov_params: Mapping[str, Mapping[str, float]], terms: list[str], factors) -> np.ndarray:
    """The covariance matrix in the order of ``terms`` from a ``{term: {term: value}}`` mapping."""

    def keep(name: str) -> bool:
        return str(name).strip().lower() != BLOCK.lower()

    table = {
        canonical_term(a, factors): {canonical_term(b, factors): float(v) for b, v in row.items() if keep(b)}
        for a, row in cov_params.items()
        if keep(a)
    }
    try:
        return np.array([[table[a][b] for b in terms] for a in terms])
    except KeyError as exc:
        raise ValueError(f"cov_params lacks term {exc.args[0]!r}") from None
