"""The analysis's calibration tables for docs/analysis.md (issue 26), printed as markdown.

    .venv/bin/python benchmarks/calibration.py --replicants 3 --studies 150 --out results/calibration/r3
    .venv/bin/python benchmarks/calibration.py --replicants 10 --studies 150 --out results/calibration/r10
    .venv/bin/python benchmarks/calibration.py --print results/calibration/r3 results/calibration/r10

Each run is ``hexpipe calibrate`` (:func:`hexpipe.doe.calibrate.calibrate`) at the config's design and
analysis with that many replicants — null, sparse and lack-of-fit truths with the default settings
(s searched), the null truth again with ``analysis.scale: profile`` (written to ``OUT/profile``), and the null and
lack-of-fit truths with ``analysis.pi_reference: reduced`` (``OUT/reduced_pi``; ``--reduced-pi-only``), the
three truths with ``analysis.selection: none`` (``OUT/no_selection``) — and ``--print`` puts the shapes
side by side: rate ± Monte-Carlo SE.
"""

from __future__ import annotations

import argparse
import copy
import json
from pathlib import Path

import pandas as pd

from hexpipe.config import load_config
from hexpipe.doe import calibrate as cal

STAGES = ["all_replicants", "best_k", "transformed", "reduced", "iqm_full", "iqm_reduced", "iqm_full_z_boot"]
STAGE_NAMES = {
    "all_replicants": "all replicants, OLS",
    "best_k": "best k, OLS (thesis)",
    "transformed": "exp(Y/s), s searched, OLS (thesis)",
    "reduced": "reduced: null interaction kept (thesis)",
    "iqm_full": "IQM model, t (issue 26)",
    "iqm_reduced": "IQM reduced: null interaction kept",
    "iqm_full_z_boot": "IQM model before issue 26 (bootstrap var., z)",
}
INTERVALS = [
    ("ci_mean", "CI of the mean (thesis/Minitab)"),
    ("cell_pi", "PI of one new kept cell"),
    ("run_mean_pi", "run-mean PI (issue 26)"),
    ("run_mean_pi_issue18", "run-mean PI, issue 18's S²/m"),
    ("iqm_model_ci", "IQM model CI"),
    ("iqm_run_interval", "IQM interval per run"),
    ("iqm_factor_difference", "IQM factor difference"),
]


def run(replicants: int, studies: int, reps: int, out: Path) -> None:
    cfg = load_config()
    opts = cal.Options(
        studies=studies, bootstrap_reps=reps, replicants=replicants, scenarios=("null", "sparse", "lack_of_fit")
    )
    cal.write_outputs(cal.calibrate(cfg, opts), out)
    prof = copy.deepcopy(cfg)
    prof["analysis"]["scale"] = "profile"
    opts = cal.Options(studies=studies, bootstrap_reps=reps, replicants=replicants, scenarios=("null",))
    cal.write_outputs(cal.calibrate(prof, opts), out / "profile")
    run_reduced_pi(replicants, studies, reps, out)
    run_no_selection(replicants, studies, reps, out)


def run_no_selection(replicants: int, studies: int, reps: int, out: Path) -> None:
    """The intervals with ``analysis.selection: none`` (the final models as if fixed in advance)."""
    cfg = load_config()
    cfg["analysis"]["selection"] = "none"
    opts = cal.Options(
        studies=studies, bootstrap_reps=reps, replicants=replicants, scenarios=("null", "sparse", "lack_of_fit")
    )
    cal.write_outputs(cal.calibrate(cfg, opts), out / "no_selection")


def run_reduced_pi(replicants: int, studies: int, reps: int, out: Path) -> None:
    """The run-mean PI with ``analysis.pi_reference: reduced`` (the final model's own residual)."""
    cfg = load_config()
    cfg["analysis"]["pi_reference"] = "reduced"
    opts = cal.Options(studies=studies, bootstrap_reps=reps, replicants=replicants, scenarios=("null", "lack_of_fit"))
    cal.write_outputs(cal.calibrate(cfg, opts), out / "reduced_pi")


def fmt(d: pd.DataFrame) -> str:
    if d.empty or pd.isna(d["rate"].iloc[0]):
        return "—"
    return f"{100 * d['rate'].iloc[0]:.1f} ± {100 * d['mc_se'].iloc[0]:.1f}"


def load(root: Path) -> dict:
    out = {name: pd.read_parquet(root / f"{name}.parquet") for name in cal.TABLES}
    out["summary"] = json.loads((root / "summary.json").read_text())
    prof = root / "profile"
    out["profile"] = pd.read_parquet(prof / "levels.parquet") if prof.is_dir() else None
    red = root / "reduced_pi" / "coverage.parquet"
    out["reduced_pi"] = pd.read_parquet(red) if red.is_file() else None
    nosel = root / "no_selection" / "coverage.parquet"
    out["no_selection"] = pd.read_parquet(nosel) if nosel.is_file() else None
    out["profile_summary"] = json.loads((prof / "summary.json").read_text()) if prof.is_dir() else None
    return out


def print_tables(roots: list[Path]) -> None:
    data = [load(r) for r in roots]
    shapes = [f"{d['summary']['replicants']} reps (best {d['summary']['kept_per_run']})" for d in data]
    s0 = data[0]["summary"]
    print(
        f"{s0['design_runs']} runs; {', '.join(str(d['summary']['studies']) for d in data)} studies per truth; "
        f"cells {s0['mean']:g} + {s0['sd']:g}·N(0,1) (lack of fit: + {s0['lof_sd']:g}·N(0,1) per set); "
        f"bootstrap {s0['bootstrap_reps']}; rate ± 1 Monte-Carlo SE, in %.\n"
    )
    print(
        "**Tests: share of terms significant at α = 0.05** "
        "(null: false positives; sparse: power on the planted chains)\n"
    )
    print(
        "| stage | "
        + " | ".join(f"null, {s}" for s in shapes)
        + " | "
        + " | ".join(f"power, {s}" for s in shapes)
        + " |"
    )
    print("|---" * (1 + 2 * len(data)) + "|")
    for st in STAGES:
        cells = []
        for d in data:
            lv = d["levels"]
            cells.append(fmt(lv[(lv.scenario == "null") & (lv.measure == "false_positive") & (lv.stage == st)]))
        for d in data:
            lv = d["levels"]
            cells.append(fmt(lv[(lv.scenario == "sparse") & (lv.measure == "power") & (lv.stage == st)]))
        print(f"| {STAGE_NAMES[st]} | " + " | ".join(cells) + " |")
    if all(d["profile"] is not None for d in data):
        cells = []
        for d in data:
            lv = d["profile"]
            cells.append(fmt(lv[(lv.measure == "false_positive") & (lv.stage == "transformed")]))
        print(
            "| exp(Y/s), s by profile likelihood, OLS | "
            + " | ".join(cells)
            + " | "
            + " | ".join("" for _ in data)
            + " |"
        )
    print()
    med = [d["summary"]["median_scale"].get("null") for d in data]
    medp = [(d["profile_summary"] or {}).get("median_scale", {}).get("null") for d in data]
    print(
        "Median s under the null: searched "
        + ", ".join(f"{m:.0f}" if m else "—" for m in med)
        + "; profile "
        + ", ".join(f"{m:.0f}" if m else "—" for m in medp)
        + ".\n"
    )
    print("**Intervals: coverage** (nominal 90 %, IQM bootstrap intervals 95 %; design sets | other sets)\n")
    scen = ["null", "sparse", "lack_of_fit"]
    print("| interval | " + " | ".join(f"{sc}, {s}" for sc in scen for s in shapes) + " |")
    print("|---" * (1 + len(scen) * len(data)) + "|")
    rows = list(INTERVALS)
    if all(d["no_selection"] is not None for d in data):
        rows.insert(
            rows.index(("iqm_model_ci", "IQM model CI")) + 1,
            ("no_selection:iqm_model_ci", "IQM model CI, selection: none"),
        )
        rows.insert(3, ("no_selection:run_mean_pi", "run-mean PI, selection: none"))
    if all(d["reduced_pi"] is not None for d in data):
        rows.insert(3, ("reduced_pi:run_mean_pi", "run-mean PI, pi_reference: reduced"))
    for key, name in rows:
        cells = []
        for sc in scen:
            for d in data:
                cv = d["coverage"]
                if ":" in key:
                    source, key_ = key.split(":", 1)
                    cv = d[source]
                    c = cv[(cv.scenario == sc) & (cv.interval == key_)]
                    if c.empty:
                        cells.append("—")
                    else:
                        cells.append(fmt(c[c["where"] == "design sets"]) + " \\| " + fmt(c[c["where"] == "other sets"]))
                    continue
                c = cv[(cv.scenario == sc) & (cv.interval == key)]
                if c.empty:
                    cells.append("—")
                elif (c["where"] == "design sets").any():
                    cells.append(fmt(c[c["where"] == "design sets"]) + " \\| " + fmt(c[c["where"] == "other sets"]))
                else:
                    cells.append(fmt(c[c["where"] == "all"]))
        print(f"| {name} | " + " | ".join(cells) + " |")
    print()
    print("**Selection and the cost answer** (sparse truth)\n")
    print("| claim | " + " | ".join(shapes) + " |")
    print("|---" * (1 + len(data)) + "|")
    rows = [
        ("top 3 (final model) contain a true best set", "selection", "top_k_hit", "final"),
        ("top 1 (final model) is a true best set", "selection", "top_1_hit", "final"),
        ("top 3 (IQM model) contain a true best set", "selection", "top_k_hit", "iqm"),
        ("as_good sets truly below the best by > margin (final)", "costs", "as_good_wrong", "final"),
        ("studies with any such set (final)", "costs", "as_good_any_wrong", "final"),
        ("as_good sets truly below the best by > margin (IQM)", "costs", "as_good_wrong", "iqm"),
    ]
    for name, table, measure, model in rows:
        cells = []
        for d in data:
            t = d[table]
            cells.append(fmt(t[(t.scenario == "sparse") & (t.measure == measure) & (t.model == model)]))
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\n(margin {s0['margin']:g}; sparse truth {s0['sparse_truth']} in units of the noise SD)")
    print_validation(data, shapes)


def print_validation(data: list[dict], shapes: list[str]) -> None:
    """The validation verdict's rows of ``selection.parquet`` (docs/analysis.md, "The validation verdict,
    calibrated"): per shape and truth, the top sets rejected as they are, the level at truth = prediction,
    the power against the stated shortfall, and the level by the study's s/σ̂ band (top sets counted)."""

    def cell(t: pd.DataFrame) -> str:
        return "—" if t.empty or pd.isna(t["rate"].iloc[0]) else f"{fmt(t)} % ({int(t['count'].iloc[0])})"

    bands = ["s/σ < 1", "1 ≤ s/σ < 3", "s/σ ≥ 3"]
    measures = ["validation_rejected", "validation_level", "validation_power"]
    for shape, d in zip(shapes, data, strict=True):
        sel = d["selection"]
        print(f"\n**The validation verdict, {shape}** (rate ± Monte-Carlo SE, top sets counted)\n")
        print("| truth | rejected as they are | level (nominal 5 %) | power | " + " | ".join(bands) + " |")
        print("|---" * (4 + len(bands)) + "|")
        for sc in ("null", "sparse", "lack_of_fit"):
            t = sel[(sel.scenario == sc) & (sel.model == "final")]
            cells = [cell(t[t.measure == m]) for m in measures]
            by = t[t.measure == "validation_level_by_steepness"]
            cells += [cell(by[by["where"] == b]) for b in bands]
            print(f"| {sc.replace('_', ' ')} | " + " | ".join(cells) + " |")


def time_analyze(repeats: int = 5) -> None:
    """Seconds per ``analyze()`` on a null study at 3 and 10 replicants, 2000 and 200 bootstrap resamples
    (median of ``repeats``; one process, on whatever else the machine is running)."""
    import time

    import numpy as np

    from hexpipe.doe import analysis as an

    cfg = load_config()
    design = an.design_from_config(cfg["design"])
    print("| replicants | bootstrap 2000 | bootstrap 200 |\n|---|---|---|")
    for n in (3, 10):
        cells = cal.cells_table(design, -3000 + 1000 * np.random.default_rng(n).standard_normal((32, n)))
        row = []
        for reps in (2000, 200):
            c = cal.study_config(cfg, reps, 0)
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                an.analyze(cells, c, design)
                times.append(time.perf_counter() - t0)
            row.append(f"{np.median(times):.2f} s")
        print(f"| {n} | " + " | ".join(row) + " |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--replicants", type=int)
    p.add_argument("--studies", type=int, default=150)
    p.add_argument("--bootstrap-reps", type=int, default=200)
    p.add_argument("--out", type=Path)
    p.add_argument("--print", nargs="+", type=Path, dest="roots")
    p.add_argument("--reduced-pi-only", action="store_true", help="only the pi_reference: reduced runs")
    p.add_argument("--time", action="store_true", help="time analyze() at 3 and 10 replicants")
    a = p.parse_args()
    if a.time:
        time_analyze()
    elif a.reduced_pi_only and a.replicants and a.out:
        run_reduced_pi(a.replicants, a.studies, a.bootstrap_reps, a.out)
    elif a.roots:
        print_tables(a.roots)
    elif a.replicants and a.out:
        run(a.replicants, a.studies, a.bootstrap_reps, a.out)
        print_tables([a.out])
    else:
        p.error("give --replicants and --out, or --print DIR...")


if __name__ == "__main__":
    main()
