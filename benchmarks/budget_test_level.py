"""The level (and power) of the budget × factor test of ``hexpipe budgets``, by simulation at a study's shape.

    python benchmarks/budget_test_level.py --replicants 3 --episodes 60 --window 20 --studies 2000   # demo
    python benchmarks/budget_test_level.py --replicants 10 --episodes 1000 --window 250 --studies 1000  # thesis

The 32-run design with ``--replicants`` cells per run, each with a learning curve from the null of
tests/test_budgets.py (``null_curves``: factor effects that never change with training, a heavy-tailed
offset per cell, a learn-or-fail switch at a random episode and AR(1) noise, so a cell's responses at
the budgets correlate strongly), the responses at the ``auto`` budgets. Prints, at α = 0.05, the share of
the paired (Hotelling) test's rejections per factor and over all, the family-wise rate after Holm, the
same for the version that treats the budgets as independent samples, the median correlation between the
first two budgets' responses, and both versions' power against a drift of B's effect by ``--change``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from test_budgets import FACTORS, STUDY_TABLE, independence_test, null_curves  # noqa: E402

from hexpipe.doe.budgets import change_test, resolve_budgets, window_means  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--replicants", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--window", type=int, default=20)
    ap.add_argument("--studies", type=int, default=2000)
    ap.add_argument("--change", type=float, default=1500.0, help="drift of B's effect over the training (power)")
    ap.add_argument("--seed", type=int, default=2025)
    a = ap.parse_args()
    X = np.repeat(STUDY_TABLE[FACTORS].to_numpy(float), a.replicants, axis=0)
    budgets = resolve_budgets("auto", a.episodes, a.window)
    rng = np.random.default_rng(a.seed)
    t0 = time.perf_counter()
    out = {}
    for name, change in (("null", 0.0), ("power", a.change)):
        p, fw, pi, corr = [], [], [], []
        n = a.studies if name == "null" else max(a.studies // 5, 100)
        for _ in range(n):
            y = window_means(null_curves(rng, X, change, a.episodes), budgets, a.window)
            ct = change_test(y, X, FACTORS, 0.05)
            p.append(ct["p"].to_numpy())
            fw.append(bool(ct["significant"].any()))
            pi.append(independence_test(y, X))
            corr.append(np.corrcoef(y[:, 0], y[:, 1])[0, 1])
        out[name] = (np.array(p), np.mean(fw), np.array(pi), float(np.median(corr)), n)
    p, fw, pi, corr, n = out["null"]
    print(
        f"32 runs x {a.replicants} replicants, {a.episodes} episodes, window {a.window}, budgets {budgets}; "
        f"{n} null studies (seed {a.seed}, {time.perf_counter() - t0:.0f} s)"
    )
    print(f"  median correlation of a cell's responses at {budgets[0]} and {budgets[1]}: {corr:.2f}")
    print("  paired test, rejections at 0.05 per factor: " + " ".join(f"{x:.3f}" for x in (p < 0.05).mean(axis=0)))
    print(f"  paired test, over all {p.size} tests: {(p < 0.05).mean():.4f}; family-wise after Holm: {fw:.4f}")
    k = p.shape[1]
    print(
        f"  paired test, rejections at 0.05/{k} (Holm's first step): {(p < 0.05 / k).mean():.4f} "
        f"(nominal {0.05 / k:.4f})"
    )
    print(f"  independence version, over all tests: {(pi < 0.05).mean():.4f}")
    p, _, pi, _, n = out["power"]
    print(
        f"  power against a drift of B's effect by {a.change:g} ({n} studies): paired {(p[:, 1] < 0.05).mean():.3f}, "
        f"independence version {(pi[:, 1] < 0.05).mean():.3f}"
    )


if __name__ == "__main__":
    main()
