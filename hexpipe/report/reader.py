"""Reading a finished (or partly finished) results directory for the report: :class:`Results` (the
study's tables, loaded on first use, with each row's design run), :func:`load_results`, the figure
manifest (:func:`load_manifest`) and the tables the figures and the page both show
(:func:`main_effects_table`). The file names come from :mod:`hexpipe.results`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from hexpipe import atomic
from hexpipe import results as L
from hexpipe.config import load_config, test_paths
from hexpipe.doe.analysis import RESPONSE, n_dropped
from hexpipe.doe.design import canonical_observations, design_from_config
from hexpipe.doe.effects import main_effects_of
from hexpipe.observations import label


class Results:
    """A results directory (``results/<preset>``) and its configuration; tables load on first use."""

    def __init__(self, root: str | Path, cfg: dict[str, Any]):
        self.root = Path(root)
        self.cfg = cfg
        if not self.root.is_dir():
            raise FileNotFoundError(f"results directory not found: {self.root}")
        self.factors: list[str] = list(cfg["design"]["factors"])
        self.factor_names: dict[str, str] = dict(cfg["design"]["factors"])
        self.design_obj = design_from_config(cfg["design"])
        self._canon = lambda o: canonical_observations(o, self.factors)
        for rel in (L.DESIGN, L.CELLS_TABLE, L.MODEL):
            if not (self.root / rel).is_file():
                raise FileNotFoundError(f"{self.root / rel} not found (run the pipeline up to this stage first)")
        self.model: dict[str, Any] = atomic.read_json(self.root / L.MODEL)
        self.design = pd.read_parquet(self.root / L.DESIGN)
        self.design["observations"] = [self._canon(o) for o in self.design["observations"]]
        self.run_of: dict[str, int] = dict(zip(self.design["observations"], self.design["run"].astype(int)))
        cells = pd.read_parquet(self.root / L.CELLS_TABLE)
        missing = [c for c in ("observations", "replicant", RESPONSE) if c not in cells]
        if missing:
            raise ValueError(f"{self.root / 'tables/cells.parquet'} lacks column(s) {missing}")
        self.cells = self._with_runs(cells)
        self._cache: dict[str, pd.DataFrame | None] = {}

    # -- helpers ---------------------------------------------------------------------------------------
    def _with_runs(self, df: pd.DataFrame) -> pd.DataFrame:
        df = df.copy()
        raw = df["observations"].fillna("").astype(str)
        canon = {o: self._canon(o) for o in raw.unique()}  # per distinct set: path tables have millions of rows
        df["observations"] = raw.map(canon)
        runs = {o: self.run_of.get(o) for o in canon.values()}
        df["run"] = pd.array(df["observations"].map(runs), dtype="Int64")
        return df

    def table(self, rel: str) -> pd.DataFrame | None:
        """``R/<rel>`` as a DataFrame (with a ``run`` column where it has observations), or None."""
        if rel not in self._cache:
            p = self.root / rel
            df = pd.read_parquet(p) if p.is_file() else None
            if df is not None and "observations" in df and "run" not in df:
                df = self._with_runs(df)
            self._cache[rel] = df
        return self._cache[rel]

    def analysis(self, name: str) -> pd.DataFrame | None:
        return self.table(L.analysis_table(name))

    @property
    def curves(self) -> pd.DataFrame | None:
        return self.table(L.CURVES_TABLE)

    @property
    def paths(self) -> pd.DataFrame | None:
        return self.table(L.PATHS_TABLE)

    @property
    def test_paths(self) -> dict[str, Any]:
        """``test_paths`` of the config, with the preset's ``test_seconds`` (if any) as the path length."""
        return test_paths(self.cfg)

    @property
    def scale(self) -> float | None:
        s = self.model.get("s")
        return None if self.model.get("transform") == "none" or s is None else float(s)

    def label(self, obs: str) -> str:
        return label(obs)

    def run_label(self, obs: str) -> str:
        run = self.run_of.get(obs)
        return f"run {run} ({self.label(obs)})" if run is not None else f"set {self.label(obs)}"

    def summary(self) -> pd.DataFrame:
        """Per design run: observations, n, mean, se, best_mean, best_se (from the analysis if present)."""
        rs = self.analysis("run_summary")
        if rs is not None:
            rs = rs.copy()
            rs["observations"] = [self._canon(o) for o in rs["observations"]]
            return rs

        trim = int(self.model.get("trim_worst", self.cfg.get("analysis", {}).get("trim_worst", 3)))
        keep = int(self.model.get("trim_min_keep", self.cfg.get("analysis", {}).get("trim_min_keep", 2)))
        rows = []
        for obs, g in self.cells.groupby("observations"):
            y = np.sort(g[RESPONSE].to_numpy(float))
            best = y[n_dropped(len(y), trim, keep) :]
            rows.append(
                {
                    "run": self.run_of.get(obs),
                    "observations": obs,
                    "n": len(y),
                    "mean": y.mean(),
                    "se": y.std(ddof=1) / math.sqrt(len(y)) if len(y) > 1 else np.nan,
                    "best_n": len(best),
                    "best_mean": best.mean(),
                    "best_se": best.std(ddof=1) / math.sqrt(len(best)) if len(best) > 1 else np.nan,
                }
            )
        return pd.DataFrame(rows).sort_values("run").reset_index(drop=True)

    def successes(self) -> pd.DataFrame | None:
        """Per design run: successful test paths and paths tried (None when no cell was evaluated)."""
        c = self.cells
        if "successes" not in c or c["successes"].isna().all():
            return None
        g = c.groupby("observations").agg(successes=("successes", "sum"), n_paths=("n_paths", "sum"))
        g = g.reset_index()
        g["run"] = [self.run_of.get(o) for o in g["observations"]]
        return g.sort_values("run").reset_index(drop=True)


def load_manifest(directory: str | Path) -> list[dict[str, Any]]:
    """Read ``figures.json`` and check every figure it names exists."""
    d = Path(directory)
    p = d / Path(L.MANIFEST).name
    if not p.is_file():
        raise FileNotFoundError(f"figure manifest not found: {p} (run `hexpipe figures` first)")
    manifest = atomic.read_json(p)
    for entry in manifest:
        for key in ("png", "svg"):
            if not (d / entry[key]).is_file():
                raise FileNotFoundError(f"{p} names {entry[key]}, which is missing (rerun `hexpipe figures`)")
    return manifest


def load_results(results: str | Path, config: str | Path | None = None) -> Results:
    """A :class:`Results` for ``results`` with its config (default ``results/config.yaml``)."""
    results = Path(results)
    if not results.is_dir():
        raise FileNotFoundError(f"results directory not found: {results}")
    cfg_path = Path(config) if config else results / L.CONFIG
    if not cfg_path.is_file():
        raise FileNotFoundError(f"config not found: {cfg_path}")
    return Results(results, load_config(cfg_path))


def main_effects_table(res: Results) -> pd.DataFrame:
    """:func:`main_effects_of` the design cells of a results directory (thesis Fig. 32)."""
    return main_effects_of(res.cells.dropna(subset=["run"]), res.factors)
