"""hexpipe.report.figures (the package) on the small synthetic results directory of tests/synthetic.py
(fixture ``results``, tests/conftest.py; no training needed)."""

from __future__ import annotations

import json
import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from synthetic import PNG_MAGIC
from test_figures_model import NEW as MODEL_FIGURES

from hexpipe import atomic
from hexpipe.cli import main
from hexpipe.config import load_config
from hexpipe.doe.analysis import analyze, write_outputs
from hexpipe.report.figures.base import SECTIONS


def _manifest(root: Path) -> list[dict]:
    return json.loads((root / "figures" / "figures.json").read_text())


# ----------------------------------------------------------------------------------------------------


SECTIONS_ORDER = {name: i for i, name in enumerate(SECTIONS)}
EXPECTED = {
    *MODEL_FIGURES,  # the chapter-3 figures, listed once in tests/test_figures_model.py
    "fig07_joint_filter",
    "fig08_09_hopf_omega",
    "fig10_11_hopf_mu",
    "fig12_14_hopf_beta",
    "fig15_gait_transition",
    "fig16_transition_delta10",
    "fig17_transition_delta2",
    "fig18_offset_normalisation",
    "fig24_start_offsets",
    "fig25_curve_best",
    "fig26_paths_best",
    "fig27_curve_worst",
    "fig28_paths_worst",
    "fig29_run_curves",
    "fig30_run_paths",
    "fig35_run_curves_spread",
    "appB_curves",
    "appB_paths",
    "fig31_reward_histogram",
    "fig32_main_effects",
    "stages_r2",
    "scale_search",
    "residuals_all_replicants",
    "residuals_best_k",
    "residuals_transformed",
    "residuals_reduced",
    "residuals_iqm_reduced",
    "fig46_interactions",
    "predictions_top",
    "validation_ranking",
    "fig47_success_area",
    "fig48_reward_vs_success",
    "iqm_vs_trimmed_mean",
    "costs_pareto",
    "fig49_follow_alternating",
    "fig50_follow_sweep",
    "curves_bands_factor",
    "performance_profile_top",
}


def test_every_figure_is_drawn_and_valid(results):
    from PIL import Image

    manifest = _manifest(results)
    ids = [m["id"] for m in manifest]
    assert len(ids) == len(set(ids)), "duplicate figure ids"
    assert EXPECTED <= set(ids), f"missing: {sorted(EXPECTED - set(ids))}"
    for m in manifest:
        assert set(m) >= {"id", "title", "caption", "png", "svg", "section"}
        assert m["section"] in SECTIONS
        assert len(m["title"]) > 10 and len(m["caption"]) > 60, m["id"]
        png, svg = results / "figures" / m["png"], results / "figures" / m["svg"]
        data = png.read_bytes()
        assert data[:8] == PNG_MAGIC, m["png"]
        with Image.open(png) as im:
            im.verify()
        with Image.open(png) as im:
            w, h = im.size
            assert w > 300 and h > 200, (m["id"], im.size)
            # not blank: a figure has many distinct colours and its pixels are not all white
            arr = np.asarray(im.convert("L"))
            assert arr.std() > 5 and (arr < 200).mean() > 0.005, m["id"]
        root = ET.parse(svg).getroot()
        assert root.tag.endswith("svg"), m["svg"]
        assert any(el.tag.endswith("path") for el in root.iter()), m["svg"]
    # the residual plots exist only for stages with residual degrees of freedom (iqm_full is saturated)
    assert "residuals_iqm_full" not in ids


def test_the_registry_is_the_list_of_figures(results, capsys):
    """Every registered figure is drawn or skipped with a reason; a second registration of an id fails."""
    from hexpipe.report.figures.base import REGISTRY, Figure, figure
    from hexpipe.report.figures.draw import plan
    from hexpipe.report.reader import load_results

    ids = {f.id for f in REGISTRY if isinstance(f, Figure)}
    assert EXPECTED - {i for i in EXPECTED if i.startswith("residuals_")} <= ids
    specs, skipped = plan(load_results(results), cpg=True)
    planned = [s.id for s in specs] + [line.split(":")[0] for line in skipped]
    assert ids <= set(planned)
    assert [SECTIONS_ORDER[s.section] for s in specs] == sorted(SECTIONS_ORDER[s.section] for s in specs)
    n = len(REGISTRY)
    with pytest.raises(ValueError, match="registered twice"):
        figure("fig31_reward_histogram", "experiment", "Figure 31")(lambda res: None)
    with pytest.raises(ValueError, match="unknown section"):
        figure("fig99_new", "nowhere", "—")
    assert len(REGISTRY) == n  # the failed registrations added nothing


def test_captions_are_computed_from_the_data(results):
    manifest = {m["id"]: m for m in _manifest(results)}
    cells = pd.read_parquet(results / "tables/cells.parquet")
    best = cells.sort_values("final_average_reward").iloc[-1]
    cap = manifest["fig25_curve_best"]["caption"]
    assert f"{best['final_average_reward']:.1f}" in cap and f"replicant {best['replicant']}" in cap
    # the synthetic reward model makes body tilt C the largest main effect
    assert "Largest effect: C (body tilt)" in manifest["fig32_main_effects"]["caption"]
    model = json.loads((results / "analysis/model.json").read_text())
    inter = [t for t in model["terms"] if len(t) == 2]
    assert inter and all(t in manifest["fig46_interactions"]["caption"] for t in inter)
    assert "Figures 42–45" == manifest["residuals_reduced"]["thesis"]
    assert "run for 30 s" in manifest["fig26_paths_best"]["caption"]


def test_test_path_length_follows_the_preset(results):
    from hexpipe.report.reader import Results

    cfg = load_config(results / "config.yaml")
    assert Results(results, cfg).test_paths["seconds"] == cfg["test_paths"]["seconds"]
    cfg["presets"]["smoke"]["test_seconds"] = 5.0
    assert Results(results, cfg).test_paths["seconds"] == 5.0


def test_main_effects_table_matches_direct_computation(results):
    from hexpipe.report.reader import load_results, main_effects_table

    res = load_results(results)
    t = main_effects_table(res).set_index(["factor", "level"])
    c = res.cells
    on = c[c["observations"].str.contains("C")]["final_average_reward"]
    assert t.loc[("C", "on"), "mean"] == pytest.approx(on.mean())
    assert t.loc[("C", "on"), "se"] == pytest.approx(on.std(ddof=1) / math.sqrt(len(on)))
    assert t.loc[("C", "on"), "n"] + t.loc[("C", "off"), "n"] == len(c)


def test_missing_inputs_skip_figures_and_bad_paths_fail_cleanly(tmp_path, results, capsys):
    from hexpipe.report.figures.draw import plan
    from hexpipe.report.reader import load_results

    # a results tree without test paths, follow runs or curves, analysed with transform: none
    root = tmp_path / "r"
    shutil.copytree(
        results, root, ignore=shutil.ignore_patterns("figures", "follow", "paths.parquet", "curves.parquet")
    )
    cfg = load_config(root / "config.yaml")
    cfg["analysis"]["transform"] = "none"
    atomic.write_text(yaml.safe_dump(cfg), root / "config.yaml")
    shutil.rmtree(root / "analysis")
    write_outputs(analyze(pd.read_parquet(root / "tables/cells.parquet"), cfg), root / "analysis")
    res = load_results(root)
    specs, skipped = plan(res, cpg=False)
    ids = {s.id for s in specs}
    assert {"residuals_reduced", "fig46_interactions", "stages_r2", "fig48_reward_vs_success"} <= ids
    assert not ids & {
        "residuals_transformed",
        "scale_search",
        "fig26_paths_best",
        "fig25_curve_best",
        "appB_curves",
        "fig49_follow_alternating",
        "fig07_joint_filter",
    }
    assert any(line.startswith("scale_search:") for line in skipped)
    # the figures that depend on the transformation still draw without one
    for spec in specs:
        if spec.id in ("residuals_reduced", "fig46_interactions", "stages_r2", "predictions_top"):
            drawn = spec.draw(res, *spec.args)
            assert "exp(" not in drawn.caption
            __import__("matplotlib.pyplot").pyplot.close(drawn.fig)

    # user errors: exit 2, one line, nothing written
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["figures", "--results", str(tmp_path / "nope")]) == 2
    assert main(["figures", "--results", str(empty)]) == 2  # no config.yaml
    shutil.copy(root / "config.yaml", empty / "config.yaml")
    assert main(["figures", "--results", str(empty)]) == 2  # no design/cells/model
    err = capsys.readouterr().err
    assert "not found" in err and "Traceback" not in err
    assert not (empty / "figures").exists()
