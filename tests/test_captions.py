"""Captions that say only what their data shows (issue 29 item 4)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from hexpipe import results as L
from hexpipe.report.figures import follow as F
from hexpipe.rl.follow import alternating_goals, goal_table


class FakeResults:
    def __init__(self, tables):
        self.tables = tables

    def table(self, rel):
        return self.tables.get(rel)


def _alternating(path_y) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A path along +x at 0.1 m/s·step whose y is path_y(x), switching goals as follow.py does (by x)."""
    goals = alternating_goals()
    xs = np.linspace(0, 9, 181)
    seg = np.minimum((xs // 1.5).astype(int), len(goals) - 1)
    switches = [(0.0, 0.0, 0.0)] + [
        (float(xs[i]), float(path_y(xs[i])), float(i)) for i in range(1, len(xs)) if seg[i] != seg[i - 1]
    ]
    path = pd.DataFrame({"scenario": "alternating", "t": np.arange(len(xs)) * 0.1, "x": xs,
                         "y": [path_y(x) for x in xs], "yaw": 0.0, "segment": seg})  # fmt: skip
    return path, goal_table("alternating", goals, switches)


def test_tracking_table_measures_the_distance_from_each_segments_line():
    path, goals = _alternating(lambda x: -1.0 if min(x // 1.5, 5) % 2 == 0 else 0.0)  # exactly on each line
    track = F.tracking_table(path, goals)
    assert len(track) == 6 and track["reached"].all()
    assert np.allclose(track["mean_abs_offset"], 0.0) and np.allclose(track["final_offset"], 0.0)
    path, goals = _alternating(lambda x: 0.0)  # stays on y = 0: 1 m off every line of lane −1
    track = F.tracking_table(path, goals)
    assert np.allclose(track.loc[track["segment"] % 2 == 0, "mean_abs_offset"], 1.0)
    assert np.allclose(track.loc[track["segment"] % 2 == 0, "final_offset"], 1.0)  # left of a +x line: +
    assert (
        track.loc[track["segment"] % 2 == 1, "reached"].all()
        and not track.loc[track["segment"] % 2 == 0, "reached"].any()
    )


def test_the_follow_caption_says_weaves_only_when_the_numbers_show_it():
    for path_y, weaves in ((lambda x: -1.0 if min(x // 1.5, 5) % 2 == 0 else 0.0, True), (lambda x: 0.0, False)):
        path, goals = _alternating(path_y)
        drawn = F.fig_follow(FakeResults({L.FOLLOW_PATHS: path, L.FOLLOW_GOALS: goals}), "alternating", 49)
        F.plt.close(drawn.fig)
        assert "5 switches" in drawn.caption  # the switches still happened: switching is by position along x
        assert ("it weaves between them" in drawn.caption) == weaves
        assert ("does not weave" in drawn.caption) == (not weaves)
        assert "Mean distance from the goal line per segment: A " in drawn.caption and "nan" not in drawn.caption


def test_a_study_that_cannot_support_conclusions_says_so_at_the_top():
    from types import SimpleNamespace

    from hexpipe.config import load_config
    from hexpipe.report.sections.summary import limits as study_limits

    cfg = load_config()

    def limits(preset, r2_pred):
        model = {"stages": [{"stage": "transformed", "r2_pred": 0.5}, {"stage": "reduced", "r2_pred": r2_pred}]}
        return study_limits(SimpleNamespace(res=SimpleNamespace(cfg={**cfg, "preset": preset}, model=model)))

    assert limits("demo", 0.75) == [] and limits("thesis", 0.75) == []
    (short,) = limits("smoke", 0.75)
    assert "trained 6 episodes, below the default study's 60" in short
    both = limits("smoke", -0.2)
    assert len(both) == 2 and "predicted R² is -20.0 %" in both[1]
    assert limits("demo", float("nan")) == []


def test_uncertainty_helpers_are_the_textbook_quantities():
    from hexpipe.report.figures import uncertainty as U

    rng = np.random.default_rng(0)
    x = rng.normal(size=50)
    assert U.probability_of_improvement(x, x, rng)[0] == 0.5  # ties count one half
    p, lo, hi = U.probability_of_improvement(x + 100, x, rng)
    assert p == 1.0 and lo == 1.0
    p, lo, hi = U.probability_of_improvement(x + 0.5, x, rng)
    assert lo < p < hi and 0.6 < p < 0.8
    curves = rng.normal(size=(40, 5)) + np.arange(5)
    mid, lo, hi = U.bootstrap_band(curves, rng)
    assert np.allclose(mid, U.iqm(curves, axis=0)) and (lo < mid).all() and (mid < hi).all()
    _, lo4, hi4 = U.bootstrap_band(np.repeat(curves, 4, axis=0), rng)  # 4× the cells: about half the width
    assert ((hi4 - lo4) < 0.7 * (hi - lo)).all()
