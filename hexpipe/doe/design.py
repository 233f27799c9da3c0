"""Two-level fractional factorial designs 2^(k-p), as Minitab builds them (SPEC §6).

A design is a list of factor letters plus generator words: each *generated* factor is the product of
*base* factors, e.g. the study's ``F = ABCD, G = ABDE``. The base factors run through a full factorial
in Minitab's standard (Yates) order: run ``i`` (1-based) has base factor ``j`` at ``+1`` exactly when
bit ``j`` of ``i - 1`` is set, so the first base factor changes fastest. Generated columns are the
products of their words.

Words are multiplied modulo squares (``X·X = I``), i.e. a product is the symmetric difference of the
letters. The defining relation is the set of all products of the generator words ``F·ABCD = ABCDF``,
``G·ABDE = ABDEG``, ``ABCDF·ABDEG = CEFG``; the resolution is the length of its shortest word; the alias
chain of a term ``t`` is ``{t·w : w ∈ {I} ∪ defining relation}``.

Model terms are chosen as Minitab does: walk all terms up to the model order by (order, letters) and
keep a term unless a term already kept (or the constant) is in its alias chain. For the study this gives
the 32 terms of SPEC §6 (constant, 7 main effects, 18 two-factor and 6 three-factor interactions).

A generator naming an unknown factor, a repeated factor, or a design whose defining relation has a word
of length <= 2 (two main effects, or a main effect and the constant, confounded) is refused.
"""

from __future__ import annotations

import argparse
import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
import pandas as pd

from hexpipe.atomic import write_parquet
from hexpipe.config import add_config_options, config_from_args
from hexpipe.observations import parse

#: Name of the constant term in model-term lists and coefficient tables (thesis Table 18 labels it "1").
CONSTANT = "1"
#: Name of the identity word in alias chains (Minitab prints "I").
IDENTITY = "I"
#: Name of the block term of a folded design's model (coded -1 for the first half, +1 for the fold; a
#: prediction averages the blocks, block = 0)
BLOCK = "Block"

#: Minitab's default generators (its "Summary of two-level designs"), keyed by (factors, runs).
MINITAB_GENERATORS: dict[tuple[int, int], dict[str, str]] = {
    (3, 4): {"C": "AB"},
    (4, 8): {"D": "ABC"},
    (5, 8): {"D": "AB", "E": "AC"},
    (5, 16): {"E": "ABCD"},
    (6, 8): {"D": "AB", "E": "AC", "F": "BC"},
    (6, 16): {"E": "ABC", "F": "BCD"},
    (6, 32): {"F": "ABCDE"},
    (7, 8): {"D": "AB", "E": "AC", "F": "BC", "G": "ABC"},
    (7, 16): {"E": "ABC", "F": "BCD", "G": "ACD"},
    (7, 32): {"F": "ABCD", "G": "ABDE"},
    (7, 64): {"G": "ABCDEF"},
}

_ROMAN = {3: "III", 4: "IV", 5: "V", 6: "VI", 7: "VII", 8: "VIII", 9: "IX", 10: "X"}


class DesignError(ValueError):
    """The factor list or the generators do not define a usable two-level design."""


# ----------------------------------------------------------------------------------------------------
# Factors, generators and word algebra
# ----------------------------------------------------------------------------------------------------


def normalise_factors(factors: Mapping[str, str] | Iterable[str] | str) -> list[str]:
    """Factor letters in their given order from a dict (letter -> name), a list, or a string "ABC"."""
    letters = list(factors.keys()) if isinstance(factors, Mapping) else list(factors)
    bad = [f for f in letters if not (isinstance(f, str) and re.fullmatch(r"[A-Z]", f)) or f == IDENTITY]
    if bad:
        raise DesignError(f"factors must be single capital letters other than I; got {bad}")
    dupes = sorted({f for f in letters if letters.count(f) > 1})
    if dupes:
        raise DesignError(f"duplicated factor(s): {', '.join(dupes)}")
    if len(letters) < 2:
        raise DesignError("a design needs at least two factors")
    return letters


def parse_generators(factors: list[str], generators: Mapping[str, str] | Iterable[str] | None) -> dict[str, str]:
    """Validate generators given as ``{"F": "ABCD"}`` or ``["F=ABCD"]``; return ``{letter: word}``.

    Refused: a generated factor or a word letter that is not a factor, a letter repeated in a word, a
    word that uses a generated factor (it must be built from base factors), an empty word, and a factor
    generated twice.
    """
    if generators is None:
        return {}
    if isinstance(generators, Mapping):
        pairs = [(str(k).strip(), str(v).strip()) for k, v in generators.items()]
    else:
        pairs = []
        for g in generators:
            m = re.fullmatch(r"\s*([A-Za-z])\s*=\s*([A-Za-z]*)\s*", str(g))
            if not m:
                raise DesignError(f"generator {g!r} is not of the form 'F=ABCD'")
            pairs.append((m.group(1), m.group(2)))
    out: dict[str, str] = {}
    for gen, word in pairs:
        label = f"generator {gen}={word}"
        gen, word = gen.upper(), word.upper()
        if gen not in factors:
            raise DesignError(f"{label}: {gen} is not a factor (factors: {''.join(factors)})")
        if gen in out:
            raise DesignError(f"{label}: factor {gen} is generated twice")
        if not word:
            raise DesignError(f"{label}: empty word (would confound {gen} with the constant)")
        unknown = [c for c in word if c not in factors]
        if unknown:
            raise DesignError(f"{label}: unknown factor {''.join(unknown)} (factors: {''.join(factors)})")
        repeated = sorted({c for c in word if word.count(c) > 1})
        if repeated:
            raise DesignError(f"{label}: factor {''.join(repeated)} repeated in the word")
        if gen in word:
            raise DesignError(f"{label}: {gen} appears in its own word")
        out[gen] = word
    generated_in_words = {c for w in out.values() for c in w if c in out}
    if generated_in_words:
        raise DesignError(
            f"generator words may use base factors only; {''.join(sorted(generated_in_words))} is itself generated"
        )
    return out


def multiply(*words: str, order: Iterable[str] | None = None) -> str:
    """Product of words modulo squares: the symmetric difference of their letters, ``""`` for I.

    Letters come back in ``order`` (default alphabetical), e.g. ``multiply("ABCDF", "ABDEG") == "CEFG"``.
    """
    letters: set[str] = set()
    for w in words:
        if w in (IDENTITY, CONSTANT):
            continue
        letters ^= set(w)
    rank = {c: i for i, c in enumerate(order)} if order is not None else None
    return "".join(sorted(letters, key=(lambda c: rank[c]) if rank else None))


def _flips(word: str, fold: str) -> bool:
    """Whether a defining word changes sign under the fold ("all": odd length; a letter: contains it)."""
    return len(word) % 2 == 1 if fold == "all" else fold in word


def _generators_of(words: list[str], factors: tuple[str, ...]) -> dict[str, str]:
    """Generators ``{letter: word}`` whose defining relation is the group spanned by ``words``.

    Gaussian elimination over GF(2): each basis word gets as pivot its last letter (in factor order) that
    no other basis word contains, so the pivots are the generated factors and the words use base factors.
    """
    rank = {c: i for i, c in enumerate(factors)}
    basis: list[set[str]] = []
    for w in sorted(words, key=lambda w: (len(w), w)):
        v = set(w)
        for b in basis:  # reduce by the pivots found so far
            if b["pivot"] in v:
                v ^= b["word"]
        if v:
            pivot = max(v, key=rank.get)
            for b in basis:  # keep the pivot out of every other basis word
                if pivot in b["word"]:
                    b["word"] ^= v
            basis.append({"word": v, "pivot": pivot})
    gens = {b["pivot"]: "".join(sorted(b["word"] - {b["pivot"]}, key=rank.get)) for b in basis}
    return dict(sorted(gens.items(), key=lambda kv: rank[kv[0]]))


def minitab_generators(n_factors: int, runs: int) -> dict[str, str]:
    """Minitab's default generators for ``n_factors`` factors in ``runs`` runs ({} for the full factorial)."""
    if runs == 2**n_factors:
        return {}
    try:
        return dict(MINITAB_GENERATORS[(n_factors, runs)])
    except KeyError:
        known = sorted(r for (k, r) in MINITAB_GENERATORS if k == n_factors) + [2**n_factors]
        raise DesignError(
            f"no stored Minitab default generators for {n_factors} factors in {runs} runs "
            f"(stored: {known}); give the generators explicitly"
        ) from None


# ----------------------------------------------------------------------------------------------------
# The design object
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Design:
    """A validated 2^(k-p) design: factor letters (in order) and generators ``{letter: word}``."""

    factors: tuple[str, ...]
    generators: dict[str, str] = field(default_factory=dict)
    #: fold-over (Minitab's "Fold Design"): "" none, "all" every factor's signs reversed, or one letter
    fold: str = ""
    #: the generators of the half the fold was made from ({} unless folded); ``generators`` are then the
    #: combined design's, whose defining relation is the half's words that the fold leaves unchanged
    half_generators: dict[str, str] = field(default_factory=dict)

    @classmethod
    def create(cls, factors, generators=None, fold: str | None = None) -> "Design":
        letters = normalise_factors(factors)
        gens = parse_generators(letters, generators)
        design = cls(tuple(letters), gens)
        design.check_main_effects_clear()
        if fold:
            design = design.folded(fold)
        return design

    def folded(self, fold: str) -> "Design":
        """This design with its fold-over half added (Minitab's Fold Design), as one design of twice the runs.

        ``fold = "all"`` reverses every factor's signs in the new half: the words of odd length change
        sign and leave the defining relation. A letter reverses that factor only: the words containing it
        leave. The words that leave are confounded with the block (the half a run is in).
        """
        if self.fold:
            raise DesignError("a folded design cannot be folded again")
        if not self.generators:
            raise DesignError("design.fold needs a fractional design (a full factorial has nothing to fold)")
        f = str(fold).strip()
        if f != "all" and f not in self.factors:
            raise DesignError(f"design.fold must be 'all' or one of the factors {''.join(self.factors)}, got {fold!r}")
        kept = [w for w in self.defining_relation() if not _flips(w, f)]
        return Design(self.factors, _generators_of(kept, self.factors), f, dict(self.generators))

    @property
    def half(self) -> "Design":
        """The design a fold was made from (the design itself when not folded)."""
        return Design(self.factors, dict(self.half_generators)) if self.fold else self

    def block_words(self) -> list[str]:
        """The half's defining words the fold removed: the effects confounded with the block."""
        if not self.fold:
            return []
        return [w for w in self.half.defining_relation() if _flips(w, self.fold)]

    # -- structure ------------------------------------------------------------------------------------
    @property
    def base(self) -> list[str]:
        """Base factors (those not generated), in factor order."""
        return [f for f in self.factors if f not in self.generators]

    @property
    def k(self) -> int:
        return len(self.factors)

    @property
    def p(self) -> int:
        return len(self.generators)

    @property
    def runs(self) -> int:
        return 2 ** len(self.base)

    def word(self, letters: Iterable[str]) -> str:
        """Canonical spelling of a word: letters in factor order, ``""`` for I."""
        return multiply("".join(letters), order=self.factors)

    def sort_key(self, term: str) -> tuple[int, tuple[int, ...]]:
        """Minitab's term order: by number of letters, then by factor order."""
        return len(term), tuple(self.factors.index(c) for c in term)

    def defining_relation(self) -> list[str]:
        """All non-identity products of the generator words ``g·word(g)``, shortest first."""
        gen_words = [self.word(g + w) for g, w in self.generators.items()]
        words = set()
        for r in range(1, len(gen_words) + 1):
            for combo in itertools.combinations(gen_words, r):
                words.add(multiply(*combo, order=self.factors))
        return sorted(words, key=self.sort_key)

    def resolution(self) -> int | None:
        """Length of the shortest defining word; ``None`` for a full factorial (nothing aliased)."""
        words = self.defining_relation()
        return min(len(w) for w in words) if words else None

    def resolution_label(self) -> str:
        r = self.resolution()
        return "full" if r is None else _ROMAN.get(r, str(r))

    def check_main_effects_clear(self) -> None:
        """Refuse a design in which a main effect is aliased with the constant or another main effect."""
        for w in self.defining_relation():
            if len(w) == 1:
                raise DesignError(f"defining word {w}: main effect {w} is confounded with the constant")
            if len(w) == 2:
                raise DesignError(
                    f"design cannot estimate the main effects clear of each other: defining word {w} "
                    f"aliases {w[0]} with {w[1]} (generators {self.generators_text()})"
                )

    def generators_text(self) -> str:
        return ", ".join(f"{g} = {w}" for g, w in self.generators.items()) or "none (full factorial)"

    def describe(self) -> str:
        """One line, e.g. ``2^(7-2) resolution IV, 32 runs; F = ABCD, G = ABDE; I = CEFG + ...``."""
        words = self.defining_relation()
        rel = " + ".join([IDENTITY] + words) if words else "no aliasing"
        text = (
            f"2^({self.k}-{self.p}) resolution {self.resolution_label()}, {self.runs} runs; "
            f"{self.generators_text()}; {rel}"
        )
        if self.fold:
            what = "all factors" if self.fold == "all" else f"factor {self.fold}"
            text += (
                f"; folded on {what} from {self.half.generators_text()} ({self.half.runs} runs each half), "
                f"block = {' = '.join(self.block_words())}"
            )
        return text

    # -- aliasing -------------------------------------------------------------------------------------
    def alias_chain(self, term: str) -> list[str]:
        """``[term] + [term·w for w in defining relation]`` (``""`` stands for I)."""
        t = "" if term in (CONSTANT, IDENTITY) else self.word(term)
        return [t] + [multiply(t, w, order=self.factors) for w in self.defining_relation()]

    def all_terms(self, max_order: int) -> list[str]:
        """Every interaction word of 1..max_order letters, in Minitab's term order."""
        out = []
        for r in range(1, min(max_order, self.k) + 1):
            out.extend("".join(c) for c in itertools.combinations(self.factors, r))
        return out

    def model_terms(self, max_order: int = 3, include_constant: bool = True) -> list[str]:
        """The estimable terms Minitab fits: first term of each alias chain, walking by term order.

        A term is skipped when its chain holds the constant or a term already chosen, so the list is at
        most ``runs`` long (constant included).
        """
        used = {frozenset(self.alias_chain(CONSTANT))}
        used |= {frozenset(self.alias_chain(w)) for w in self.block_words()}  # confounded with the block
        terms = []
        for t in self.all_terms(max_order):
            chain = frozenset(self.alias_chain(t))
            if chain in used:
                continue
            used.add(chain)
            terms.append(t)
        return ([CONSTANT] if include_constant else []) + terms

    def alias_table(self, max_order: int = 3, alias_order: int | None = None) -> pd.DataFrame:
        """One row per alias chain (``runs`` rows), thesis Appendix A.

        Columns: ``term`` (the chain's model term, ``"1"`` for the constant, else its lowest-order
        member), ``order``, ``in_model`` (whether the model of ``max_order`` fits it), ``aliases`` (the
        other members with at most ``alias_order`` letters, joined by " + "), ``chain`` (Minitab's
        spelling of the whole chain, e.g. ``"A + BCDF + BDEG + ACEFG"``).
        """
        model = set(self.model_terms(max_order))
        rows = []
        for u in self._base_words():
            chain = sorted(self.alias_chain(u), key=self.sort_key)
            term = CONSTANT if chain[0] == "" else chain[0]
            others = [w for w in chain[1:] if alias_order is None or len(w) <= alias_order]
            rows.append(
                {
                    "term": term,
                    "order": len(chain[0]),
                    "in_model": term in model,
                    "block": bool(set(chain) & set(self.block_words())),
                    "aliases": " + ".join(others),
                    "chain": " + ".join(w or IDENTITY for w in chain),
                }
            )
        rows.sort(key=lambda r: (0, ()) if r["term"] == CONSTANT else self.sort_key(r["term"]))
        return pd.DataFrame(rows)

    def _base_words(self) -> list[str]:
        """One representative per alias chain: every word over the base factors (incl. ``""``)."""
        base = self.base
        return ["".join(c) for r in range(len(base) + 1) for c in itertools.combinations(base, r)]

    # -- the run table --------------------------------------------------------------------------------
    def table(self) -> pd.DataFrame:
        """Runs in standard order: ``run`` (1..N), one ±1 column per factor, ``observations``. A folded
        design lists the half's runs (block 1) and then, in the same order, their folds (block 2), with a
        ``block`` column, as Minitab's Fold Design does."""
        if self.fold:
            first = self.half.table()
            second = first.copy()
            flip = list(self.factors) if self.fold == "all" else [self.fold]
            second[flip] = -second[flip]
            second["run"] = second["run"] + len(first)
            both = pd.concat([first.assign(block=1), second.assign(block=2)], ignore_index=True)
            levels = both[list(self.factors)].to_numpy()
            both["observations"] = [observation_string(row, self.factors) for row in levels]
            both["block"] = both["block"].astype("int64")
            return both[["run", *self.factors, "block", "observations"]]
        idx = np.arange(self.runs)
        cols: dict[str, np.ndarray] = {}
        for j, f in enumerate(self.base):
            cols[f] = np.where((idx >> j) & 1, 1, -1)
        for g, w in self.generators.items():
            cols[g] = np.prod([cols[c] for c in w], axis=0)
        df = pd.DataFrame({"run": idx + 1})
        for f in self.factors:
            df[f] = cols[f].astype("int64")
        levels = df[list(self.factors)].to_numpy()
        df["observations"] = [observation_string(row, self.factors) for row in levels]
        return df


# ----------------------------------------------------------------------------------------------------
# Observation strings
# ----------------------------------------------------------------------------------------------------


def observation_string(levels: Iterable[int], factors: Iterable[str]) -> str:
    """Letters of the factors at +1, in factor order: ``(-1,…,+1,+1)`` -> ``"FG"``."""
    factors, levels = list(factors), list(levels)
    return "".join(f for f, v in zip(factors, levels, strict=True) if v > 0)


def canonical_observations(value, factors: Iterable[str]) -> str:
    """Normalise an observation set (``"gf"``, ``"F,G"``, ``None``, ``"none"``) to ``"FG"`` / ``""``."""
    try:
        return parse(value, "".join(factors))
    except ValueError as exc:
        raise DesignError(str(exc)) from None


def levels_from_observations(observations: Iterable[str], factors: Iterable[str]) -> pd.DataFrame:
    """±1 factor columns for a list of observation strings."""
    factors = list(factors)
    obs = [canonical_observations(o, factors) for o in observations]
    return pd.DataFrame({f: [1 if f in o else -1 for o in obs] for f in factors}, dtype="int64")


# ----------------------------------------------------------------------------------------------------
# Public API used by the other stages
# ----------------------------------------------------------------------------------------------------


def build_design(factors, generators=None) -> pd.DataFrame:
    """The run table of the design given by ``factors`` and ``generators`` (see :meth:`Design.table`)."""
    return Design.create(factors, generators).table()


def model_terms(factors, generators=None, max_order: int = 3, include_constant: bool = True) -> list[str]:
    """Minitab's model terms for the design; the 32 of SPEC §6 (``"1"`` first) for the study's default."""
    return Design.create(factors, generators).model_terms(max_order, include_constant)


def alias_table(factors, generators=None, max_order: int = 3, alias_order: int | None = None) -> pd.DataFrame:
    return Design.create(factors, generators).alias_table(max_order, alias_order)


def design_from_config(design_cfg: Mapping, runs: int | None = None) -> Design:
    """The design of a config's ``design:`` section.

    ``generators`` is either explicit (``{F: ABCD, G: ABDE}``; ``{}`` is the full factorial) or the
    string ``minitab``, which takes Minitab's default generators for ``design.runs`` runs. A ``runs``
    argument (the CLI's ``--runs``) overrides both with Minitab's default for that many runs. When the
    generators are explicit and ``design.runs`` is also given, the two must agree.
    """
    factors = normalise_factors(design_cfg["factors"])
    generators = design_cfg.get("generators", {})
    wanted = runs if runs is not None else design_cfg.get("runs")
    if runs is not None:
        generators = minitab_generators(len(factors), int(runs))
    elif generators == "minitab":
        if wanted is None:
            raise DesignError("design.generators is 'minitab' but design.runs is not set")
        generators = minitab_generators(len(factors), int(wanted))
    design = Design.create(factors, generators)
    if wanted is not None and design.runs != int(wanted):
        raise DesignError(f"generators {design.generators_text()} give {design.runs} runs, not design.runs = {wanted}")
    fold = design_cfg.get("fold")
    return design.folded(fold) if fold else design


# ----------------------------------------------------------------------------------------------------
# CLI: hexpipe design
# ----------------------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_options(parser, help="study configuration (default config/design.yaml)")
    parser.add_argument("--out", required=True, help="output directory for design.parquet, aliases.parquet")
    parser.add_argument(
        "--runs",
        type=int,
        default=None,
        help="use Minitab's default generators for this many runs (e.g. 16, 32, 128 = full factorial)",
    )
    parser.add_argument(
        "--alias-order",
        type=int,
        default=None,
        help="list aliases with at most this many letters (default: all, as in thesis Appendix A)",
    )


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    design = design_from_config(cfg["design"], runs=args.runs)
    order = int(cfg["design"].get("model_order", 3))
    out = Path(args.out)
    write_parquet(design.table(), out / "design.parquet")
    write_parquet(design.alias_table(order, args.alias_order), out / "aliases.parquet")
    print(design.describe())
    print(f"{len(design.model_terms(order))} model terms (order <= {order}) -> {out}")
    return 0
