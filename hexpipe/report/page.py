"""``hexpipe report``: one self-contained HTML page of the whole study, in place of the thesis's Chapter 5.

    hexpipe report --results results/demo --config results/demo/config.yaml --out results/demo/report.html

The page holds the design and alias tables, the run summary (thesis Table 17), every analysis stage
with its fit statistics and residual plots, the term table (Table 21), the final model equation, the
top predictions with intervals (Table 25), the validation ranking (Table 26), test-path success counts,
path following, the CPG figures and the provenance (preset, full config, seeds, library versions, git
commit, per-stage wall times). Every figure of ``figures.json`` (``hexpipe figures``) is embedded as a
base64 PNG, so the file needs nothing else: it can be mailed, archived or opened offline.

Each section starts with a short narrative; every number in it is computed from the results (the
thesis's own findings are quoted as such, for comparison). The file is written atomically.
"""

from __future__ import annotations

import argparse
import base64
import dataclasses
import datetime as _dt
import html
import json
import math
import platform
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pandas as pd

from hexpipe import atomic
from hexpipe import results as L
from hexpipe.doe.design import BLOCK
from hexpipe.observations import label
from hexpipe.provenance import git_commit

TEMPLATES = Path(__file__).resolve().parent / "templates"
#: the page's style sheet (templates/report.css), inlined so the page stays self-contained
CSS = (TEMPLATES / "report.css").read_text()


def templates():
    """The Jinja2 environment of the report's templates (templates/*.j2); HTML autoescaped."""
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


# ----------------------------------------------------------------------------------------------------
# HTML helpers
# ----------------------------------------------------------------------------------------------------


def esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def fmt_num(v: Any, digits: int = 1) -> str:
    """A number for a table cell: fixed decimals, '' for missing, integers without decimals."""
    if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return "n/a" if math.isnan(f) else ("∞" if f > 0 else "−∞")
    return f"{f:,.{digits}f}".replace("-", "−")


def pct(v: Any) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return ""
    return "n/a" if not math.isfinite(f) else f"{100 * f:.1f} %".replace("-", "−")


def table(
    df: pd.DataFrame,
    columns: dict[str, str] | None = None,
    formats: dict[str, Callable[[Any], str]] | None = None,
    digits: int = 1,
    bold: Iterable[bool] | None = None,
    highlight: Iterable[bool] | None = None,
    caption: str | None = None,
    text_cols: Iterable[str] = (),
) -> str:
    """An HTML table of ``df`` (templates/table.html.j2): ``columns`` maps column -> header (and picks and
    orders them); ``formats`` gives a column its own formatter, which returns HTML; other numbers get
    ``digits`` decimals, text is escaped. ``bold`` and ``highlight`` mark rows; ``caption`` is HTML."""
    from markupsafe import Markup

    columns = columns or {c: c for c in df.columns}
    formats = formats or {}
    text_cols = set(text_cols)
    bold = list(bold) if bold is not None else [False] * len(df)
    highlight = list(highlight) if highlight is not None else [False] * len(df)
    rows = []
    for i, (_, row) in enumerate(df.iterrows()):
        cells = []
        for c in columns:
            v = row.get(c)
            if c in formats:
                text = Markup(formats[c](v))
            elif isinstance(v, str) or c in text_cols:
                text = v if v is not None and not (isinstance(v, float) and math.isnan(v)) else ""
            else:
                text = fmt_num(v, digits)
            cells.append({"text": text, "txt": c in text_cols or isinstance(v, str)})
        cls = " ".join(k for k, on in (("bold", bold[i]), ("hl", highlight[i])) if on)
        rows.append({"cls": cls, "cells": cells})
    heads = [{"text": h, "txt": c in text_cols} for c, h in columns.items()]
    html = (
        templates()
        .get_template("table.html.j2")
        .render(caption=Markup(caption) if caption else None, heads=heads, rows=rows)
    )
    return html.rstrip("\n")


def obs_label(o: Any) -> str:
    return esc(label(o)) if isinstance(o, str) else "none"


def cost_label(o: Any) -> str:
    """A cost answer's set: its label, or that no set was certified as good (None)."""
    return obs_label(o) if isinstance(o, str) else "no certified set"


def pm(v: Any) -> str:
    return "+" if int(v) > 0 else "−"


# ----------------------------------------------------------------------------------------------------
# The report
# ----------------------------------------------------------------------------------------------------


#: Chapter-3 figures of the "cpg" section in the thesis's order (those not drawn are skipped; the rest follow).
CPG_ORDER = (
    "fig02_control_loop",
    "fig03_pipeline",
    "fig04_robot",
    "table_robot_parameters",
    "fig05_hip_range",
    "fig06_leg_range",
    "fig07_joint_filter",
    "fig08_09_hopf_omega",
    "fig10_11_hopf_mu",
    "fig12_14_hopf_beta",
    "fig15_gait_transition",
    "fig16_transition_delta10",
    "fig17_transition_delta2",
    "table04_mapping_ranges",
    "table07_reward_factors",
    "fig18_offset_normalisation",
    "fig19_torque_normalisation",
    "fig20_height_normalisation",
    "fig21_vertical_motion",
    "fig22_actor_network",
    "fig23_critic_network",
    "fig24_start_offsets",
)


class Report:
    """Builds the HTML page from a :class:`hexpipe.report.figures.Results` and its figure manifest."""

    def __init__(self, res, manifest: list[dict[str, Any]], figures_dir: Path):
        self.res = res
        self.manifest = manifest
        self.fig_dir = Path(figures_dir)
        self.by_id = {m["id"]: m for m in manifest}
        self.used: set[str] = set()
        self.sections: list[tuple[str, str, str]] = []  # (anchor, title, html)

    # -- figures ---------------------------------------------------------------------------------------
    def figure(self, fig_id: str) -> str:
        m = self.by_id.get(fig_id)
        if m is None or fig_id in self.used:
            return ""
        self.used.add(fig_id)
        data = base64.b64encode((self.fig_dir / m["png"]).read_bytes()).decode("ascii")
        return (
            f'<figure id="fig-{esc(fig_id)}"><img src="data:image/png;base64,{data}" alt="{esc(m["title"])}">'
            f"<figcaption><b>{esc(m['title'])}.</b> {esc(m['caption'])}</figcaption></figure>"
        )

    def figures(self, ids: Iterable[str]) -> str:
        return "\n".join(self.figure(i) for i in ids)

    def rest_of(self, section: str) -> str:
        """Every figure of ``section`` not shown yet, in manifest order."""
        return self.figures(m["id"] for m in self.manifest if m["section"] == section and m["id"] not in self.used)

    def add(self, anchor: str, title: str, body: str) -> None:
        self.sections.append((anchor, title, body))

    # -- sections --------------------------------------------------------------------------------------
    def build(self) -> str:
        self.sec_summary()
        self.sec_design()
        self.sec_experiment()
        self.sec_learning()
        self.sec_analysis()
        self.sec_validation()
        self.sec_robust()
        self.sec_cost()
        self.sec_budget()
        self.sec_deployment()
        self.sec_cpg()
        leftover = [m["id"] for m in self.manifest if m["id"] not in self.used]
        if leftover:
            self.add("other", "Other figures", self.figures(leftover))
        self.sec_provenance()
        return self.page()

    def page(self) -> str:
        r = self.res
        from hexpipe.rl.hyperparameters import scenario_of

        scenario = scenario_of(r.cfg)[0]
        title = f"hexpipe report — preset {r.cfg.get('preset', '?')}" + (
            f", scenario {scenario}" if scenario != "flat" else ""
        )
        man, model = self.fig_dir / Path(L.MANIFEST).name, r.root / L.MODEL
        stale = man.is_file() and model.is_file() and man.stat().st_mtime < model.stat().st_mtime
        from markupsafe import Markup

        return (
            templates()
            .get_template("report.html.j2")
            .render(
                title=title,
                css=Markup(CSS),
                results=str(r.root),
                generated=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                stale=bool(stale),
                sections=[{"anchor": a, "title": t, "body": Markup(h)} for a, t, h in self.sections],
            )
        )

    # 1 --------------------------------------------------------------------------------------------------
    def sec_summary(self) -> None:
        r, m = self.res, self.res.model
        s = r.summary()
        n_cells = len(r.cells)
        reps = r.cells.groupby("observations").size()
        parts = [
            self.conclusions_warning(),
            f"<p>A MuJoCo hexapod walks with a central pattern generator; a DDPG agent modulates the gait to walk "
            f"onto and along a goal line. Seven observation groups A–G were switched on and off by a "
            f"{esc(m.get('design', r.design_obj.describe()))} design: {len(s)} runs × {reps.max()} replicants = "
            f"{n_cells} training cells (preset <b>{esc(r.cfg.get('preset'))}</b>). Each cell's response is its final "
            f"average reward.</p>",
            self.scenario_note(),
            "<ul>" + "".join(f"<li>{x}</li>" for x in self.findings()) + "</ul>",
        ]
        self.add("summary", "Summary of findings", "\n".join(parts))

    def limits(self) -> list[str]:
        """Why this study cannot support conclusions (issue 29): a training budget below the default
        study's, or a final model that predicts worse than the mean (predicted R² < 0). Empty: no such
        reason (which does not make its answer right: the calibration and validation sections say how far)."""
        r, m = self.res, self.res.model
        out = []
        default = str(r.cfg.get("default_preset", "demo"))
        presets = r.cfg.get("presets", {})
        here = presets.get(r.cfg.get("preset"), {}).get("episodes")
        ref = presets.get(default, {}).get("episodes")
        if here is not None and ref is not None and int(here) < int(ref):
            out.append(
                f"each cell trained {int(here)} episodes, below the default study's {int(ref)} (preset "
                f"{esc(default)}): at this budget agents have barely begun to learn, so the factors' effects are "
                "those of the first episodes"
            )
        stages = {row.get("stage"): row for row in m.get("stages", []) if isinstance(row, dict)}
        r2p = stages.get("reduced", {}).get("r2_pred")
        if r2p is not None and np.isfinite(float(r2p)) and float(r2p) < 0:
            out.append(
                f"the final model's predicted R² is {100 * float(r2p):.1f} %: it predicts a left-out run worse "
                "than the mean of all runs does"
            )
        return out

    def conclusions_warning(self) -> str:
        reasons = self.limits()
        if not reasons:
            return ""
        return (
            '<p class="warn"><b>This study cannot support conclusions about which sensors a hexapod needs:</b> '
            + "; ".join(reasons)
            + ". Read it as a test of the pipeline.</p>"
        )

    def scenario_note(self) -> str:
        """Which world the study ran in (issue 17): the thesis's flat one, or a named scenario's settings."""
        from hexpipe.rl.hyperparameters import scenario_of

        name, env = scenario_of(self.res.cfg)
        if name == "flat":
            return "<p>Scenario <b>flat</b>: the thesis's world (flat ground, exact sensors, start along the line).</p>"
        settings = ", ".join(f"{esc(k)} = {esc(v)}" for k, v in env.items())
        return (
            f"<p>Scenario <b>{esc(name)}</b> (the thesis's future work, §6.2): {settings}. Every cell trained and "
            "was tested in it; <code>snakemake compare</code> sets it beside the flat study.</p>"
        )

    def findings(self) -> list[str]:
        from hexpipe.report.figures import main_effects_table

        r, m = self.res, self.res.model
        out = []
        me = main_effects_table(r).pivot(index="factor", columns="level", values="mean")
        diff = (me["on"] - me["off"]).reindex(r.factors)
        top = diff.abs().idxmax()
        out.append(
            f"Largest main effect: <b>{top}</b> ({esc(r.factor_names.get(top, top))}), mean final reward "
            f"{fmt_num(me.loc[top, 'off'])} off → {fmt_num(me.loc[top, 'on'])} on "
            f"({'+' if diff[top] >= 0 else ''}{fmt_num(diff[top])}). "
            "The thesis found body tilt C had by far the largest effect."
        )
        s = r.summary()
        full = "".join(r.factors)
        row_all = s[s["observations"] == full]
        if len(row_all):
            ra = row_all.iloc[0]
            better = s[s["mean"] > ra["mean"]]
            rank = int((s["best_mean"] > ra["best_mean"]).sum()) + 1
            lesson = (
                "As in the thesis, more observations is not better (its run 32 was beaten by 9 runs)."
                if len(better)
                else "Here it is the best run; in the thesis it was beaten by 9 runs with fewer observations."
            )
            out.append(
                f"Run {int(ra['run'])} with all {len(r.factors)} groups ({full}) averages {fmt_num(ra['mean'])} over "
                f"all replicants; {len(better)} of {len(s) - 1} runs with fewer observations do better, and it ranks "
                f"{rank} of {len(s)} by the best-replicant mean. {lesson}"
            )
        best = s.sort_values("best_mean", ascending=False).iloc[0]
        out.append(
            f"Best design run: run {int(best['run'])} ({obs_label(best['observations'])}), best-replicant mean "
            f"{fmt_num(best['best_mean'])}."
        )
        st = r.analysis("stages")
        if st is not None:
            chain = "; ".join(
                f"{esc(x.label)} {pct(x.r2)} / {pct(x.r2_adj)} / {pct(x.r2_pred)}"
                for x in st.itertuples()
                if not x.stage.startswith("iqm")
            )
            out.append(f"Model fit, R² / adjusted / predicted: {chain}.")
        terms = [t for t in m.get("terms", []) if t not in ("1", BLOCK)]
        inter = [t for t in terms if len(t) > 1]
        out.append(
            f"Final model: the {len([t for t in terms if len(t) == 1])} main effects plus "
            f"{', '.join(inter) if inter else 'no interactions'}."
        )
        topk = m.get("top_k", [])
        rewards = m.get("top_k_reward", [])
        out.append(
            "Predicted best observation sets: "
            + ", ".join(f"<b>{obs_label(o)}</b> ({fmt_num(y)})" for o, y in zip(topk, rewards, strict=False))
            + "."
        )
        v = r.table(L.VALIDATION)
        if v is not None and v["solution"].notna().any():
            from hexpipe.doe.validation import summary_lines

            out.append("Validation: " + esc(summary_lines(v)[-1]) + ".")
        su = r.successes()
        if su is not None:
            out.append(
                f"Test paths: {int(su['successes'].sum())} of {int(su['n_paths'].sum())} reached the success area."
            )
        return out

    # 2 --------------------------------------------------------------------------------------------------
    def sec_design(self) -> None:
        r = self.res
        d = r.design.copy()
        for f in r.factors:
            d[f] = d[f].map(pm)
        d["observations"] = [label(o) for o in d["observations"]]
        block_col = {"block": "block"} if "block" in d else {}
        names = ", ".join(f"{f} = {esc(n)}" for f, n in r.factor_names.items())
        text = (
            f"<p>{esc(r.design_obj.describe())}. Factors: {names}. Runs are in Minitab's standard order; '+' "
            "means the observation group is part of the agent's input. Every cell also observes the 73 always-on "
            "signals (joint angles and velocities, Hopf x states, previous actions and the offset).</p>"
        )
        tables = [
            table(
                d,
                {"run": "run", **{f: f for f in r.factors}, **block_col, "observations": "observations"},
                text_cols=["observations"],
                caption="Design runs",
            )
        ]
        al = r.table(L.ALIASES)
        if al is not None:
            n_alias = max(len(c.split(" + ")) for c in al["chain"]) - 1
            text += (
                f"<p>Because the design is a fraction, every estimable term is confounded with {n_alias} others "
                "(thesis Appendix A: groups of four); the model estimates the first of each chain.</p>"
            )
            al = al.copy()
            al["term"] = al["term"].replace({"1": "constant"})
            cols = {"term": "term", "in_model": "in model", "chain": "alias chain"}
            tables.append(table(al, cols, text_cols=["term", "chain"], caption="Alias structure (thesis Appendix A)"))
        text += self.fold_text()
        self.add(
            "design",
            "Design and alias structure",
            text + '<div class="cols">' + "".join(tables) + "</div>" + self.rest_of("design"),
        )

    def fold_text(self) -> str:
        """A folded design (issue 18): what the fold resolved, and how the final model changed."""
        f = self.res.model.get("fold") or {}
        if not f:
            return ""
        what = "every factor" if f["fold"] == "all" else f"factor {f['fold']}"
        # the chains' main effects and two-factor interactions, before and after the fold
        resolved, still = [], []
        for c in f["chains"]:
            low = [m for m in c["chain"].split(" = ") if len(m) <= 2]
            if len(low) < 2:
                continue
            groups = [[m for m in g if m in low] for g in c.get("groups", [low])]
            groups = [g for g in groups if g]
            if len(groups) > 1:
                resolved.append(" = ".join(low) + " → " + " | ".join(" = ".join(g) for g in groups))
            else:
                still.append(" = ".join(low))
        n = int(self.res.design["run"].max())
        parts = [
            f"<p><b>Fold-over on {esc(what)}</b> (Minitab's Fold Design): runs {n // 2 + 1}–{n} reverse the signs "
            f"of {esc(what)} in runs 1–{n // 2}. "
            f"The half's defining relation {esc(f['half_relation'])} (resolution {esc(f['half_resolution'])}) "
            f"becomes {esc(f['relation'])} (resolution {esc(f['resolution'])}); the words the fold removed, "
            f"{esc(' = '.join(f['block_words']))}, are confounded with the block, which the model fits as a term. "
            + (
                f"Chains of two-factor terms it separated: {esc('; '.join(resolved))}. "
                if resolved
                else "It separated no chain of two-factor terms. "
            )
            + (f"Still aliased: {esc('; '.join(still))}. " if still else "")
            + "</p>",
            f"<p>The half's final model alone: {esc(', '.join(t for t in f['half_terms'] if t != '1'))}. The combined "
            f"design's: {esc(', '.join(t for t in f['terms'] if t != '1'))}"
            + (f"; added {esc(', '.join(f['added_terms']))}" if f["added_terms"] else "")
            + (f"; dropped {esc(', '.join(f['dropped_terms']))}" if f["dropped_terms"] else "")
            + ".</p>",
        ]
        return "".join(parts)

    # 3 --------------------------------------------------------------------------------------------------
    def sec_experiment(self) -> None:
        r = self.res
        s = r.summary().copy()
        full = "".join(r.factors)
        ref = s.loc[s["observations"] == full, "mean"]
        bold = (s["mean"] > ref.iloc[0]).tolist() if len(ref) else [False] * len(s)
        s["observations"] = [label(o) for o in s["observations"]]
        su = r.successes()
        cols = {
            "run": "run",
            "observations": "observations",
            "n": "n",
            "mean": "mean (all)",
            "sd": "SD",
            "se": "SE",
            "best_n": "n best",
            "best_mean": "mean (best)",
            "best_se": "SE (best)",
        }
        if su is not None:
            s = s.merge(su[["run", "successes", "n_paths"]], on="run", how="left")
            cols.update({"successes": "successful paths", "n_paths": "paths"})
        dropped = sorted(set((s["n"] - s["best_n"]).astype(int))) if "best_n" in s else []
        drop_text = (
            f"dropping the {'/'.join(map(str, dropped))} worst of each run" if dropped and max(dropped) > 0
            else "dropping none (too few replicants to trim)"
        )  # fmt: skip
        body = [
            f"<p>Final average reward per run over all its replicants and over the best ones after {drop_text} "
            f"(the thesis dropped 3 of 10: “best 7”). Bold: runs whose mean beats the run with all seven "
            f"observations ({len([b for b in bold if b])} runs; in the thesis 9).</p>",
            table(s, cols, bold=bold, text_cols=["observations"], caption="Run summary (thesis Table 17)"),
            self.figures(["fig31_reward_histogram", "fig32_main_effects"]),
            self.rest_of("experiment"),
        ]
        self.add("experiment", "Designed experiment results", "\n".join(body))

    def sec_learning(self) -> None:
        if not any(m["section"] == "learning" for m in self.manifest):
            return
        body = [
            "<p>What the response means: a cell's learning curve (episode reward and its running average, whose "
            "last value is the final average reward) and the paths its final agent walks from seven start "
            "offsets. The thesis found learning often has a “point of discovery” after which the reward climbs, "
            "and that replicants of one run can differ widely — a few fail outright, the reason the worst "
            "replicants are dropped before modelling.</p>",
            self.rest_of("learning"),
        ]
        self.add("learning", "Learning curves and test paths", "\n".join(body))

    # 4 --------------------------------------------------------------------------------------------------
    def sec_analysis(self) -> None:
        r, m = self.res, self.res.model
        st = r.analysis("stages")
        body = []
        if st is None:
            self.add("analysis", "Regression analysis", '<p class="warn">No analysis tables found.</p>')
            return
        body.append(
            "<p>The analysis follows the thesis (§5.3): fit the full model to all replicants, drop the worst "
            "replicants of each run, transform the response Y' = exp(Y/s), and reduce the model by backward "
            f"elimination at α = {m.get('alpha', 0.05):g} keeping every main effect and the hierarchy. R² measures "
            "the fit, adjusted R² penalises terms, predicted R² (leave-one-out) detects overfitting.</p>"
        )
        cols = {
            "label": "stage",
            "response": "response",
            "n_obs": "n",
            "n_terms": "terms",
            "df_resid": "df",
            "S": "S",
            "r2": "R²",
            "r2_adj": "adjusted R²",
            "r2_pred": "predicted R²",
        }
        pf = {c: pct for c in ("r2", "r2_adj", "r2_pred")}
        pf["S"] = lambda v: f"{float(v):.4g}"
        body.append(
            table(
                st,
                cols,
                formats=pf,
                text_cols=["label", "response"],
                caption="Fit of each model stage (thesis Tables 19, 20, 22, 23)",
            )
        )
        body.append(self.figures(["stages_r2", "scale_search"]))
        if r.scale is None:
            body.append(
                '<p class="note">The configuration uses <code>transform: none</code>, so there is no '
                "transformed stage and the reduced model is fitted to Y itself.</p>"
            )
        else:
            body.append(f"<p>Chosen scale s = {r.scale:.6g} (the thesis used s = 7500 for its rewards).</p>")
        for row in st.itertuples():
            fig = self.figure(f"residuals_{row.stage}")
            note = self.stage_note(row)
            if fig or note:
                body.append(f"<h3>{esc(row.label)}</h3><p>{note}</p>{fig}")
        body.append(self.term_section())
        body.append(self.equation())
        body.append(self.calibration_section())
        body.append(self.figure("fig46_interactions"))
        body.append(self.rest_of("analysis"))
        self.add("analysis", "Regression analysis", "\n".join(body))

    def calibration_section(self) -> str:
        """Issue 26: each claim's error rate measured by ``hexpipe calibrate`` at this study's design and
        replication (R/analysis/calibration/): false-positive rates of the tests, the run-mean PI's
        coverage, the top-k hit rate."""
        path = self.res.root / L.CALIBRATION_SUMMARY
        if not path.is_file():
            return (
                '<h3>Calibration</h3><p class="note">Not calibrated: run <code>hexpipe calibrate</code> '
                "(the workflow's <code>calibrate</code> rule) for the error rates at this study's shape.</p>"
            )
        summary = atomic.read_json(path)
        levels = self.res.table(f"{L.CALIBRATION}/levels.parquet")
        coverage = self.res.table(f"{L.CALIBRATION}/coverage.parquet")
        selection = self.res.table(f"{L.CALIBRATION}/selection.parquet")

        def rate(v) -> str:
            return f"{pct(v['rate'])} ± {pct(v['mc_se'])}" if v else "—"

        rows = []
        if levels is not None:
            names = {
                "all_replicants": "all replicants, OLS",
                "best_k": "best replicants, OLS (thesis)",
                "transformed": "transformed, OLS (thesis, s searched)",
                "reduced": "reduced model: a null interaction kept",
                "iqm_full": "IQM model (t, issue 26)",
                "iqm_reduced": "IQM reduced: a null interaction kept",
            }
            null = levels[(levels["scenario"] == "null") & (levels["measure"] == "false_positive")]
            for stage, what in names.items():
                d = null[null["stage"] == stage]
                if len(d):
                    rows.append({"claim": f"term significant at α — {what}", "nominal": d["nominal"].iloc[0],
                                 "rate": d["rate"].iloc[0], "mc_se": d["mc_se"].iloc[0], "truth": "null"})  # fmt: skip
        if coverage is not None:
            for sc in ("null", "lack_of_fit"):
                for where in ("design sets", "other sets"):
                    d = coverage[(coverage["scenario"] == sc) & (coverage["interval"] == "run_mean_pi")]
                    d = d[d["where"] == where]
                    if len(d):
                        rows.append({"claim": f"run-mean PI covers a new run's mean ({where})",
                                     "nominal": d["nominal"].iloc[0], "rate": d["rate"].iloc[0],
                                     "mc_se": d["mc_se"].iloc[0], "truth": sc.replace("_", " ")})  # fmt: skip
        if selection is not None:
            for sc in ("sparse", "learn_fail"):
                d = selection[(selection["scenario"] == sc) & (selection["measure"] == "top_k_hit")]
                d = d[d["model"] == "final"]
                if len(d):
                    k = len(self.res.model.get("top_k", [])) or 3
                    rows.append({"claim": f"top {k} contain a true best set", "nominal": float("nan"),
                                 "rate": d["rate"].iloc[0], "mc_se": d["mc_se"].iloc[0],
                                 "truth": sc.replace("_", "/")})  # fmt: skip
            verdicts = {
                "validation_level": "validation rejects a top set whose true mean is at or above its prediction",
                "validation_power": "validation rejects a top set truly the stated shortfall or more below it",
                "validation_rejected": "validation rejects a top set (any)",
            }
            alpha_v = float((self.res.cfg.get("validation") or {}).get("alpha", summary["alpha"]))
            for measure, what in verdicts.items():
                for sc in ("null", "sparse", "lack_of_fit"):
                    d = selection[(selection["scenario"] == sc) & (selection["measure"] == measure)]
                    d = d[(d["model"] == "final") & (d["count"] > 0)]
                    if len(d):
                        rows.append({"claim": f"{what} (one block of fresh replicants)",
                                     "nominal": alpha_v if measure == "validation_level" else float("nan"),
                                     "rate": d["rate"].iloc[0], "mc_se": d["mc_se"].iloc[0],
                                     "truth": sc.replace("_", " ")})  # fmt: skip
        head = summary.get("headline", {})
        intro = (
            f"<h3>Calibration</h3><p>How often the analysis's claims are wrong at this study's shape "
            f"({summary['design_runs']} runs × {summary['replicants']} replicants, {summary['kept_per_run']} kept; "
            f"{summary['studies']} synthetic studies per truth, analysed by the same code; ± one Monte-Carlo SE; "
            "<code>hexpipe calibrate</code>, docs/analysis.md). With no effect at all, "
            f"{rate(head.get('false_positive_transformed') or head.get('false_positive_best_k'))} of the thesis "
            f"procedure's terms come out significant (nominal {summary['alpha']:g}), "
            f"{rate(head.get('false_positive_iqm_full'))} of the IQM model's; the run-mean PI covers a new run "
            f"of a set outside the design {rate(head.get('run_mean_pi_lack_of_fit_other'))} of the time under "
            f"run-level lack of fit (nominal {pct(summary['confidence'])}).</p>"
        )
        if not rows:
            return intro
        df = pd.DataFrame(rows)
        return intro + table(
            df,
            {"claim": "claim", "truth": "truth", "nominal": "nominal", "rate": "measured", "mc_se": "MC SE"},
            formats={"nominal": pct, "rate": pct, "mc_se": pct},
            text_cols=["claim", "truth"],
            caption="Calibrated error rates at this study's design and replication (issue 26)",
        )

    def stage_note(self, row) -> str:
        thesis = {
            "all_replicants": "The thesis's full model on all 320 cells fitted poorly (R² 35 %, predicted 20 %): "
            "a long left tail of failed replicants skews the residuals.",
            "best_k": "Dropping the three worst replicants of each run more than doubled the thesis's R² (73 %), "
            "but the residuals-vs-fits plot showed a horn shape.",
            "transformed": "The exponential transform made the thesis's residuals more normal (R² 77 %).",
            "reduced": "The thesis's reduced model: R² 75 %, adjusted 73 %, predicted 72 % — less overfitting.",
            "iqm_full": "Beyond the thesis: the same model fitted to each run's interquartile mean, with the IQMs' "
            "estimated variances (bootstrap, or s²/n where the IQM is the mean) and t tests; saturated (as many "
            "terms as runs), so it has no residuals.",
            "iqm_reduced": "Beyond the thesis: the IQM model reduced by the same rule.",
        }.get(row.stage, "")
        ours = (
            f"Here: {int(row.n_obs)} observations, {int(row.n_terms)} terms, R² {pct(row.r2)}, adjusted "
            f"{pct(row.r2_adj)}, predicted {pct(row.r2_pred)}."
        )
        return f"{ours} {thesis}"

    def term_section(self) -> str:
        r, m = self.res, self.res.model
        stage = "transformed" if r.analysis("terms_transformed") is not None else "best_k"
        t = r.analysis(f"terms_{stage}")
        out = []
        final = set(m.get("terms", []))
        if t is not None:
            t = t.copy()
            t["in_final"] = t["term"].isin(final)
            t["term"] = t["term"].replace({"1": "constant"})
            t.loc[t["term"] == "constant", "in_final"] = True
            nd = 5 if t["coef"].abs().max() < 10 else 2
            cols = {
                "term": "term",
                "effect": "effect",
                "coef": "coefficient",
                "se_coef": "SE coef",
                "t": "t",
                "p": "p",
                "vif": "VIF",
                "in_final": "in final model",
            }
            fm = {c: (lambda v, nd=nd: fmt_num(v, nd)) for c in ("effect", "coef", "se_coef")}
            fm.update({"t": lambda v: fmt_num(v, 2), "p": lambda v: fmt_num(v, 3), "vif": lambda v: fmt_num(v, 2)})
            label = dict(transformed="the transformed response", best_k="the best replicants")[stage]
            out.append(
                f"<h3>Terms of the full model</h3><p>Effect (= 2 × coefficient), coefficient, standard error, t and "
                f"p of all {len(t)} terms fitted to {label} in coded ±1 units. <b>Bold</b>: significant at α = "
                f"{m.get('alpha', 0.05):g}; the last column says which terms survive backward elimination (main "
                "effects always do; a kept interaction keeps its lower-order parts).</p>"
            )
            out.append(
                table(
                    t,
                    cols,
                    formats=fm,
                    bold=t["significant"].tolist(),
                    text_cols=["term"],
                    caption=f"Terms of the full model on {label} (thesis Table 21)",
                )
            )
        el = r.analysis("elimination")
        if el is not None:
            el = el[el["model"] == "main"]
            cols = {
                "step": "step",
                "removed": "term removed",
                "p_removed": "its p",
                "n_terms": "terms left",
                "r2": "R²",
                "r2_adj": "adjusted R²",
                "r2_pred": "predicted R²",
            }
            fm = {c: pct for c in ("r2", "r2_adj", "r2_pred")}
            fm["p_removed"] = lambda v: fmt_num(v, 3)
            fm["removed"] = lambda v: esc(v) if isinstance(v, str) else "(full model)"
            out.append(table(el, cols, formats=fm, caption="Backward elimination, step by step"))
        tr = r.analysis("terms_reduced")
        if tr is not None:
            tr = tr.copy()
            tr["term"] = tr["term"].replace({"1": "constant"})
            nd = 5 if tr["coef"].abs().max() < 10 else 2
            cols = {"term": "term", "effect": "effect", "coef": "coefficient", "se_coef": "SE coef", "p": "p"}
            fm = {c: (lambda v, nd=nd: fmt_num(v, nd)) for c in ("effect", "coef", "se_coef")}
            fm["p"] = lambda v: fmt_num(v, 3)
            out.append(
                table(
                    tr,
                    cols,
                    formats=fm,
                    bold=tr["significant"].tolist(),
                    text_cols=["term"],
                    caption="Terms of the final reduced model",
                )
            )
        return "\n".join(out)

    def equation(self) -> str:
        r, m = self.res, self.res.model
        terms, coef = m.get("terms", []), m.get("coefficients", {})
        if not terms:
            return ""
        # decimals from the largest non-constant coefficient: 5 for thesis-like Y' values (0.18580 C), fewer
        # for rewards, more when a large s makes every coefficient tiny
        mx = max([abs(float(coef[t])) for t in terms if t != "1"] or [abs(float(coef[terms[0]]))])
        nd = min(12, max(0, 4 - int(math.floor(math.log10(mx))))) if mx > 0 else 2
        lhs = "Y′" if r.scale is not None else "Ŷ"
        pieces = []
        for i, t in enumerate(terms):
            c = float(coef[t])
            name = "" if t == "1" else " " + (t if t == BLOCK else "·".join(t))
            if i == 0:
                pieces.append(f"{c:.{nd}f}{name}".replace("-", "−"))
            else:
                pieces.append(f" {'−' if c < 0 else '+'} {abs(c):.{nd}f}{name}")
        eq = f"{lhs} = " + "".join(pieces)
        extra = ""
        if r.scale is not None:
            extra = f"<br>Y = {r.scale:.6g} · ln(Y′)   (back-transformation of Y′ = exp(Y / {r.scale:.6g}))"
        s_line = f"S = {float(m.get('residual_std', float('nan'))):.5g} on {m.get('df_resid', '?')} degrees of freedom"
        return (
            "<h3>Final model</h3><p>In coded units (each letter is +1 when its observation group is on, −1 when "
            f"off), from <code>model.json</code>; {esc(s_line)}. The thesis's eq. 26 kept the seven main effects, "
            "AC, AE, BC, CE and ACE.</p>"
            f'<div class="eq">{esc(eq)}{extra}</div>'
        )

    # 5 --------------------------------------------------------------------------------------------------
    def sec_validation(self) -> None:
        r, m = self.res, self.res.model
        body = []
        tk = r.analysis("top_k")
        conf = float(m.get("confidence", 0.9))
        if tk is not None:
            tk = tk.copy()
            for f in r.factors:
                tk[f] = tk[f].map(pm)
            tk["observations"] = [label(o) for o in tk["observations"]]
            cols = {
                "solution": "solution",
                **{f: f for f in r.factors},
                "observations": "observations",
                "design_run": "design run",
                "fit": "Y′ fit" if r.scale else "fit",
            }
            nd = 5 if r.scale else 1
            fm = {"fit": lambda v: fmt_num(v, nd)}
            if "ci_lower" in tk:
                tk["ci"] = [
                    f"[{fmt_num(a, nd)}, {fmt_num(b, nd)}]" for a, b in zip(tk["ci_lower"], tk["ci_upper"], strict=True)
                ]
                cols["ci"] = f"{100 * conf:.0f} % CI"
            cols["reward"] = "predicted reward"
            if "reward_ci_lower" in tk:
                tk["rci"] = [
                    f"[{fmt_num(a)}, {fmt_num(b)}]"
                    for a, b in zip(tk["reward_ci_lower"], tk["reward_ci_upper"], strict=True)
                ]
                tk["rpi"] = [
                    f"[{fmt_num(a)}, {fmt_num(b)}]"
                    for a, b in zip(tk["reward_pi_lower"], tk["reward_pi_upper"], strict=True)
                ]
                cols["rci"] = f"reward {100 * conf:.0f} % CI"
                cols["rpi"] = f"reward {100 * conf:.0f} % PI (one new cell)"
            body.append(
                f"<p>The final model predicts all {2 ** len(r.factors)} combinations; the top {len(tk)} are trained "
                "again to validate it. The thesis predicted ABCD (711), ABCDE (680) and BCDE = run 31 (656), with "
                "overlapping intervals.</p>"
            )
            body.append(
                table(
                    tk,
                    cols,
                    formats=fm,
                    text_cols=["observations", "ci", "rci", "rpi"],
                    caption="Top predicted observation sets (thesis Table 25)",
                )
            )
        body.append(self.figure("predictions_top"))
        v = r.table(L.VALIDATION)
        if v is not None:
            from hexpipe.doe.validation import summary_lines

            v = v.copy()
            v["observations"] = [label(o) for o in v["observations"]]
            cols = {
                "rank": "rank",
                "label": "label",
                "observations": "observations",
                "source": "source",
                "n": "n",
                "n_best": "n best",
                "mean_all": "mean (all)",
                "best_mean": "mean (best)",
                "best_se": "SE (best)",
            }
            if "mean_model_scale" in v:
                cols["mean_model_scale"] = "mean, model's scale"
            cols.update(
                predicted="predicted", predicted_lower="CI low", predicted_upper="CI high", within_ci="within CI"
            )
            if "within_pi" in v:
                cols.update(predicted_pi_lower="run-mean PI low", predicted_pi_upper="PI high", within_pi="within PI")
            if "shortfall_p" in v:
                cols.update(shortfall_p="shortfall p", rejected="below", detectable_shortfall="detectable at power")
            body.append(
                "<p>The model's CI (Minitab's \u201c90 % CI\u201d of the thesis's Table 25) bounds the mean "
                "response the model predicts; a validation run's mean of new replicants carries their own noise "
                "as well, which only the run-mean prediction interval (PI) covers.</p>"
            )
            if "shortfall_p" in v:
                first = v.iloc[0]
                alpha, target = float(first.get("alpha", 0.05)), float(first.get("target_power", 0.8))
                stated = float(first.get("stated_shortfall", np.nan))
                sol = v[v["solution"].notna()]
                fresh = not sol["in_sample"].astype(bool).any() if len(sol) else True
                how = (
                    "Every predicted set was trained afresh from the validation seed stream "
                    "(<code>validation.mode: fresh</code>): no prediction is scored from the cells it was fitted to."
                    if fresh
                    else "A predicted set that is a design run is scored from its design cells, as in the thesis "
                    "(<code>validation.mode: reuse</code>): in sample, so it is not tested."
                )
                tested = sol[sol["shortfall_p"].notna()]
                power_txt = (
                    "; ".join(
                        f"{esc(label(o))}: {fmt_num(d)} (power {100 * p:.0f} % against {fmt_num(stated)})"
                        if np.isfinite(d)
                        else f"{esc(label(o))}: no shortfall (power {100 * p:.0f} % against {fmt_num(stated)})"
                        for o, d, p in zip(
                            tested["observations"], tested["detectable_shortfall"], tested["power"], strict=True
                        )
                    )
                    or "none tested"
                )
                body.append(
                    f"<p>{how} The prediction and a validation run's mean are compared on one scale, the model's: "
                    "the mean of Y′ = exp(Y/s) over the kept replicants against ŷ′ and its intervals, shown "
                    "back-transformed as s·ln (\u201cmean, model's scale\u201d; the arithmetic best-k mean would "
                    "sit below s·ln ŷ′ even for a perfect prediction, since s·ln E[exp(Y/s)] ≥ E[Y]). The verdict is a "
                    f"one-sided test of \u201cthe set's mean is below its prediction\u201d at α = {alpha:g} with the "
                    "run-mean PI's variance (σ²_lof + σ²_pe/m + SE_fit²). Its power: the smallest shortfall from the "
                    f"prediction (reward units) each validation detects with {100 * target:.0f} % probability — "
                    f"{power_txt}. Variance used: {esc(first.get('variance_from', 'residual'))}. The ranking by "
                    "the arithmetic best-k mean is the thesis's Table 26.</p>"
                )
            body.append(
                "<p>Every design run and validation set ranked by the mean of its best replicants (thesis Table 26). "
                "The thesis counts the model validated when a predicted set scores at least as high as every "
                "design run; its solution 2 (ABCDE) did, at 585.</p>"
            )
            body.append('<div class="note">' + "<br>".join(esc(x) for x in summary_lines(v)) + "</div>")
            body.append(
                table(
                    v,
                    cols,
                    formats={"shortfall_p": lambda x: "" if pd.isna(x) else f"{x:.3g}"},
                    highlight=v["solution"].notna().tolist(),
                    text_cols=["label", "observations", "source"],
                    caption="Validation ranking (thesis Table 26); highlighted: the predicted sets",
                )
            )
        else:
            body.append('<p class="warn">No validation table (tables/validation.parquet) yet.</p>')
        body.append(self.figure("validation_ranking"))
        su = r.successes()
        if su is not None:
            su = su.copy()
            su["rate"] = su["successes"] / su["n_paths"]
            tp = r.test_paths
            body.append(
                f"<h3>Test-path success</h3><p>Every cell's final agent walked {tp.get('seconds', 30):g} s from each "
                f"of {len(tp.get('offsets', []))} start offsets; a path succeeds when it reaches x > "
                f"{tp.get('success_x', 4):g} m within |y| ≤ {tp.get('success_band', 0.25):g} m (thesis Table 24).</p>"
            )
            su["observations"] = [label(o) for o in su["observations"]]
            body.append(
                table(
                    su,
                    {
                        "run": "run",
                        "observations": "observations",
                        "successes": "successful paths",
                        "n_paths": "paths",
                        "rate": "rate",
                    },
                    formats={"rate": pct},
                    text_cols=["observations"],
                    caption="Successful test paths per run",
                )
            )
        body.append(self.figures(["fig47_success_area", "fig48_reward_vs_success"]))
        body.append(self.rest_of("validation"))
        self.add("validation", "Predictions and validation", "\n".join(body))

    def sec_robust(self) -> None:
        r = self.res
        iqm = r.analysis("iqm")
        if iqm is None:
            return
        iqm = iqm.copy()
        conf = float(iqm["confidence"].iloc[0]) if "confidence" in iqm else 0.95
        iqm["observations"] = [label(o) for o in iqm["observations"]]
        body = [
            "<p>Beyond the thesis: with few replicants per run, Agarwal et al. (2021) recommend the interquartile "
            "mean (IQM) with stratified-bootstrap confidence intervals over the mean or a one-sided trim. The IQM "
            "drops a quarter of the replicants from each end instead of the worst ones only.</p>",
            self.figure("iqm_vs_trimmed_mean"),
        ]
        itk = r.model.get("iqm", {}).get("top_k", [])
        if itk:
            same = set(itk) & set(r.model.get("top_k", []))
            body.append(
                f"<p>The IQM model's top sets: {', '.join(f'<b>{obs_label(o)}</b>' for o in itk)} "
                f"({len(same)} in common with the main analysis).</p>"
            )
        body.append(
            table(
                iqm,
                {
                    "run": "run",
                    "observations": "observations",
                    "iqm": "IQM",
                    "iqm_lower": f"{100 * conf:.0f} % CI low",
                    "iqm_upper": "CI high",
                },
                text_cols=["observations"],
                caption="IQM per run",
            )
        )
        body.append(self.rest_of("robust"))
        self.add("robust", "Robust statistics (beyond the thesis)", "\n".join(body))

    def sec_cost(self) -> None:
        r = self.res
        t = r.analysis("costs")
        doc = r.model.get("costs")
        if t is None or not doc:
            return
        m, q = doc["model"], doc["iqm"]
        unit = m.get("unit", "")
        if "margin" not in m:  # a model.json from before issue 26
            self.add(
                "cost",
                "Sensor cost (beyond the thesis)",
                "<p>This analysis predates the simultaneous cost answer (issue 26): rerun the analysis.</p>",
            )
            return
        margin, conf = float(m["margin"]), 100 * float(m["confidence"])

        def answer(s: dict, model: str) -> str:
            head = (
                f"{model}: the best set is <b>{obs_label(s['best'])}</b> ({s['best_cost']:g} {esc(unit)}, "
                f"predicted {s['best_reward']:.0f}"
            )
            head += ", a design run)" if s.get("best_trained") else ", never trained: predicted only)"
            if s["cheapest_as_good"] is None:
                return (
                    head + "; <b>no set</b> is certified within the margin of the best: the experiment is too noisy "
                    "to name one."
                )
            kind = "a design run" if s["cheapest_is_trained"] else "<b>predicted only, never trained</b>"
            text = (
                f"{head}; {s['n_as_good']} of {len(t)} sets are as good, the cheapest "
                f"<b>{obs_label(s['cheapest_as_good'])}</b> "
                f"({kind}; {s['cheapest_cost']:g} {esc(unit)}, predicted {s['cheapest_reward']:.0f}, MCB lower bound "
                f"{s['cheapest_lower']:.0f})"
            )
            if not s["cheapest_is_trained"]:
                text += (
                    f"; the cheapest trained set as good is <b>{obs_label(s['cheapest_trained'])}</b> "
                    f"({s['cheapest_trained_cost']:g} {esc(unit)}, predicted {s['cheapest_trained_reward']:.0f}, "
                    f"MCB lower bound {s['cheapest_trained_lower']:.0f})"
                    if s["cheapest_trained"] is not None
                    else "; no trained set is as good"
                )
            return text + "."

        body = [
            "<p>Beyond the thesis (issues 18, 26): the thesis's motivation is to avoid paying for sensors the robot "
            "does not need. Each observation group has a cost (config <code>costs:</code>, in "
            f"<b>{esc(unit)}</b>); a set costs the sum of its groups'. The question a designer asks is which "
            "cheaper set is as good as the best. Here a set is <i>as good</i> when the experiment shows, with "
            f"{conf:.0f} % confidence simultaneously for all {len(t)} sets, that its mean reward is at most the margin "
            f"<b>{margin:g}</b> reward units per episode (config <code>costs.margin</code>) below the best of all "
            "the other sets: Hsu's multiple comparisons with the best (MCB), its lower bound for "
            "μ<sub>i</sub> − max<sub>j≠i</sub> μ<sub>j</sub> at least −margin, on the reward scale with the "
            "model's covariance of the predictions. This is non-inferiority, not “not shown worse”: a noisier "
            "experiment certifies fewer sets. A set that is not a design run was never trained; its prediction "
            "rests on the model alone, and it is labelled so.</p>",
            f"<p>{answer(m, 'Final model')} {answer(q, 'IQM model')}</p>",
            self.figure("costs_pareto"),
        ]
        front = t[t["pareto"]].sort_values("cost").copy()
        front["observations"] = [label(o) for o in front["observations"]]
        front["trained"] = np.where(front["trained"], "design run", "predicted only")
        body.append(
            table(
                front,
                {
                    "observations": "observations",
                    "cost": f"cost ({unit})",
                    "reward": "predicted reward",
                    "mcb_lower": "MCB lower bound",
                    "as_good": "as good",
                    "trained": "trained",
                },
                formats={"mcb_lower": lambda v: fmt_num(v, 0), "cost": lambda v: f"{v:g}"},
                text_cols=["observations", "as_good", "trained"],
                caption=f"The Pareto front of the final model, cheapest first (as good: MCB lower bound ≥ −{margin:g})",
            )
        )
        body.append(self.rest_of("cost"))
        self.add("cost", "Sensor cost (beyond the thesis)", "\n".join(body))

    def sec_budget(self) -> None:
        """How the answer moves with training (issue 25): the anytime analysis of hexpipe.doe.budgets."""
        from hexpipe.doe.budgets import findings

        r = self.res
        t = {n: r.table(L.budget_table(n)) for n in L.BUDGET_TABLES}
        if any(v is None for v in t.values()):
            return
        s, ch = t["summary"], t["changes"]
        fd = findings(s, t["terms"], t["top_k"], ch)
        b = fd["budgets"]
        window = int(s["window"].iloc[0])
        alpha = float(ch["alpha"].iloc[0])
        terms = lambda xs: ", ".join(f"<b>{esc(x)}</b>" for x in xs) or "none"  # noqa: E731
        sets = lambda xs: ", ".join(f"<b>{obs_label(o)}</b>" for o in xs)  # noqa: E731
        top_of = {e: g.sort_values("solution")["observations"].tolist() for e, g in t["top_k"].groupby("budget")}
        body = [
            "<p>Beyond the thesis (issue 25): a cell's first <i>e</i> episodes are exactly a cell trained for "
            f"<i>e</i> episodes, so this one study also holds the studies of {', '.join(map(str, b[:-1]))} episodes. "
            "At each budget a cell's response is the mean return of the window ending there (the preset's "
            f"window, {window} episodes; fewer when <i>e</i> is shorter than the window, as a cell trained that long "
            "would report), and the whole analysis above runs again unchanged: trimming, its own s, elimination, "
            "predictions and the cost answer.</p>",
        ]
        if fd["below_window"]:
            body.append(
                f"<p>Budgets {', '.join(map(str, fd['below_window']))} are shorter than the window: their responses "
                "average fewer episodes.</p>"
            )
        body.append(
            f"<p>Terms in the final model at every budget: {terms(fd['always'])}; at only some: "
            f"{terms(fd['sometimes'])}. "
            + (
                f"The top {len(top_of[b[-1]])} sets are the same at every budget ({sets(top_of[b[-1]])})"
                if fd["top_same"]
                else f"The top sets changed with the budget; they have been {sets(top_of[b[-1]])} since "
                f"{fd['top_since']} episodes"
            )
            + (
                f", and the best set is {obs_label(fd['top1'][b[-1]])} throughout. "
                if fd["top1_same"]
                else "; the best set was " + ", ".join(f"{obs_label(fd['top1'][e])} at {e}" for e in b) + ". "
            )
            + (
                (
                    "The cheapest set as good as the best (within the margin, MCB) is "
                    f"{cost_label(fd['cost'][b[-1]])} at every budget."
                    if fd["cost_since"] == b[0]
                    else f"The cheapest set as good as the best (within the margin, MCB) settled on "
                    f"{cost_label(fd['cost'][b[-1]])} at {fd['cost_since']} episodes (before: "
                    + ", ".join(f"{cost_label(fd['cost'][e])} at {e}" for e in b if e < fd["cost_since"])
                    + ")."
                    if fd["cost_since"] < b[-1]
                    else "The cheapest set as good as the best (within the margin, MCB) changed at the last budget, to "
                    f"{cost_label(fd['cost'][b[-1]])}: the cost answer has not settled."
                )
                if fd["cost"]
                else ""
            )
            + "</p>"
        )
        body.append(
            "<p>Does a factor's effect change with the budget? The budgets are repeated measures of the same cells, "
            "so the test works on each cell's own changes between consecutive budgets (all replicants, raw reward), "
            "regressed on the coded factors; Hotelling's T² of a factor's row (an exact F test; with two budgets the "
            f"paired t test), Holm over the {len(ch)} factors at α = {alpha:g}. Whatever a cell carries through all "
            "budgets cancels. Factors whose effect changes: "
            f"{terms(fd['changing'])}. Not rejecting is not evidence that an effect is stable, and the test says "
            f"nothing about budgets beyond {b[-1]} episodes.</p>"
        )
        body.append(self.figure("budget_effects"))
        body.append(
            table(
                ch,
                {
                    "factor": "factor",
                    "effect_first": f"effect at {b[0]}",
                    "effect_last": f"effect at {b[-1]}",
                    "change": "change",
                    "se": "SE",
                    "F": "F",
                    "p": "p",
                    "p_holm": "p (Holm)",
                    "significant": "changes",
                },
                formats={"p": lambda v: f"{v:.3g}", "p_holm": lambda v: f"{v:.3g}", "F": lambda v: f"{v:.2f}"},
                text_cols=["factor", "significant"],
                caption=f"Budget × factor test (effects in reward units; change from {b[0]} to {b[-1]} episodes)",
            )
        )
        body.append(self.figure("budget_terms"))
        shown = s.assign(top=[", ".join(label(o) for o in top_of[e]) for e in s["budget"]])
        cols = {"budget": "episodes", "final_terms": "final model", "top": "top sets"}
        if "cost_cheapest_as_good" in shown:
            shown["cost_cheapest_as_good"] = [label(o) for o in shown["cost_cheapest_as_good"]]
            cols["cost_cheapest_as_good"] = "cheapest as good"
        cols.update({"r2": "R²", "r2_pred": "pred. R²", "S": "S"})
        body.append(
            table(
                shown,
                cols,
                formats={"r2": pct, "r2_pred": pct, "S": lambda v: f"{v:.4g}"},
                text_cols=["final_terms", "top", "cost_cheapest_as_good"],
                caption="The answer at each budget (final model on its own scale: s differs between budgets)",
            )
        )
        body.append(self.rest_of("budget"))
        self.add("budget", "How the answer moves with training", "\n".join(body))

    def sec_deployment(self) -> None:
        r = self.res
        if not any(m["section"] == "deployment" for m in self.manifest):
            return
        info = ""
        fj = r.root / L.FOLLOW_META
        if fj.is_file():
            meta = atomic.read_json(fj)
            info = (
                f" The agent is the best validation cell, <code>{esc(meta.get('cell', '?'))}</code> "
                f"(observations {obs_label(meta.get('observations', ''))})."
            )
        body = [
            "<p>Trained on one straight goal line, the agent can follow any path a planner hands it as a sequence "
            f"of goal lines (thesis §5.5).{info} Unlike the thesis, which switched goals at fixed times, the "
            "goal here switches by the robot's position along the path.</p>",
            self.rest_of("deployment"),
        ]
        self.add("deployment", "Path following", "\n".join(body))

    def sec_cpg(self) -> None:
        if not any(m["section"] == "cpg" for m in self.manifest):
            return
        body = [
            "<p>The controller underneath: six Hopf oscillators (one per leg, leader–follower coupled), mapping "
            "functions from oscillator states to joint angles whose 30 parameters the agent sets, and the servo "
            "model. These figures reproduce the thesis's characterisation (§3.5–3.7) with hexpipe's code.</p>",
            # thesis order: control loop and pipeline, the robot, filtering, CPG, mapping, reward, normalisations,
            # networks, start offsets
            self.figures(CPG_ORDER),
            self.rest_of("cpg"),
        ]
        self.add("cpg", "Central pattern generator and environment", "\n".join(body))

    # 6 --------------------------------------------------------------------------------------------------
    def sec_provenance(self) -> None:
        r = self.res
        body = [
            f"<p>Preset <b>{esc(r.cfg.get('preset'))}</b>, base seed {esc(r.cfg.get('base_seed'))}; every cell's "
            "seed is derived from (base seed, observation set, replicant)"
            + (
                "; the start offsets of replicant <i>r</i> are the same in every observation set (common starts)"
                if r.cfg.get("common_starts", True)
                else ""
            )
            + ".</p>"
        ]
        cell = self.cell_meta()
        hp = (cell[1].get("hyperparameters") or {}) if cell is not None else {}
        if hp:
            from hexpipe.rl.hyperparameters import Hyperparameters

            # a field missing from an older cell.json was trained at the trainer's default for it
            hp = {**dataclasses.asdict(Hyperparameters()), **hp}
            if "behaviour" not in cell[1]:  # behaviour 1 (before the reward's [48] form) had only this form
                hp["reward_form"] = cell[1]["hyperparameters"].get("reward_form", "ts_weighted")
            body.append(
                f"<p>Budget per cell: {esc(hp.get('episodes'))} episodes × {esc(hp.get('episode_seconds'))} s at a "
                f"control step of {esc(hp.get('control_dt'))} s, minibatch {esc(hp.get('minibatch'))}, "
                f"{esc(hp.get('updates_per_step'))} gradient step(s) per update, "
                f"body-tilt gain {esc(hp.get('tilt_scale'))}, "
                f"final average reward over the last {esc(hp.get('window'))} episodes; DDPG τ = {esc(hp.get('tau'))}, "
                f"pre-tanh penalty {esc(hp.get('actor_preact_penalty'))}, "
                f"reward scale {esc(hp.get('reward_scale'))}, "
                f"OU θ = {esc(hp.get('ou_theta'))} /s, σ = {esc(hp.get('ou_sigma'))}, "
                f"L2 {esc(hp.get('weight_decay'))} ({esc(hp.get('rates'))} rates).</p>"
            )
            w = hp.get("reward_weights") or []
            body.append(
                f"<p>Reward (thesis eq. 12): form <b>{esc(hp.get('reward_form'))}</b>, C₁…C₅ = "
                f"{esc(', '.join(f'{float(c):g}' for c in w))}, k = 1 at Ts = {esc(hp.get('reward_reference_dt'))} s, "
                f"h_ref = {esc(hp.get('h_ref') if hp.get('h_ref') is not None else 'the nominal gait mean')}"
                f"{' m' if hp.get('h_ref') is not None else ''}, T_f = "
                f"{esc(hp.get('reward_horizon') if hp.get('reward_horizon') is not None else 'the episode length')}; "
                f"behaviour version {esc(cell[1].get('behaviour', 1))}.</p>"
            )
        lib = {"python": platform.python_version()}
        for mod in ("numpy", "pandas", "scipy", "statsmodels", "matplotlib"):
            try:
                lib[mod] = __import__(mod).__version__
            except Exception:  # noqa: BLE001
                pass
        rows = []
        if cell is not None:
            path, meta = cell
            body.append(
                f"<p>Training environment, from <code>{esc(path.relative_to(r.root))}</code>: git commit "
                f"<code>{esc(meta.get('git_commit', '?'))}</code>.</p>"
            )
            rows += [
                {"library": k, "version": v, "where": "training (cell.json)"}
                for k, v in sorted(meta.get("versions", {}).items())
            ]
        rows += [{"library": k, "version": v, "where": "analysis/report (this run)"} for k, v in lib.items()]
        commit = git_commit() or "unknown"
        body.append(f"<p>Report generated from git commit <code>{esc(commit)}</code>.</p>")
        body.append(table(pd.DataFrame(rows), text_cols=["library", "version", "where"], caption="Library versions"))
        body.append(self.wall_times())
        if "seed" in r.cells:
            c = r.cells[["observations", "replicant", "seed"]].copy()
            c["observations"] = [label(o) for o in c["observations"]]
            c["seed"] = c["seed"].astype(str)
            body.append(
                "<details><summary>Cell seeds</summary>" + table(c, text_cols=["observations", "seed"]) + "</details>"
            )
        cfg_path = r.root / L.CONFIG
        import yaml

        text = cfg_path.read_text() if cfg_path.is_file() else yaml.safe_dump(r.cfg, sort_keys=True)
        body.append(f"<details open><summary>Effective configuration</summary><pre>{esc(text)}</pre></details>")
        self.add("provenance", "Provenance", "\n".join(body))

    def cell_meta(self) -> tuple[Path, dict] | None:
        cells = self.res.root / L.CELLS
        if not cells.is_dir():
            return None
        for p in sorted(cells.glob("*/rep*/cell.json")):
            try:
                return p, json.loads(p.read_text())
            except (OSError, json.JSONDecodeError):
                continue
        return None

    def _cell_walls(self) -> list[tuple[str, pd.DataFrame]]:
        """(stage name, cells) for the design and validation cells that record wall_seconds; a validation
        set that is also a design run reuses the design cells and is not counted twice."""
        r = self.res
        out = []
        if "wall_seconds" in r.cells and len(r.cells):
            out.append(("train (cell.json, design cells)", r.cells))
        v = r.table(L.VALIDATION_CELLS)
        if v is not None and "wall_seconds" in v and len(v):
            v = v[~v["observations"].isin(set(r.cells["observations"]))]
            if len(v):
                out.append(("train (cell.json, validation cells)", v))
        return out

    def _benchmarks(self) -> list[dict[str, Any]]:
        """One row per Snakemake benchmark file: stage (its folder, or the file's stem), s, cpu, rss."""
        bench = self.res.root / L.BENCHMARKS
        rows = []
        for p in sorted(bench.rglob("*.tsv")) if bench.is_dir() else []:
            try:
                b = pd.read_csv(p, sep="\t")
            except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError):
                continue
            if "s" not in b or b.empty:
                continue
            rel = p.relative_to(bench)
            # the last line is the latest run; Snakemake writes "-" where it could not measure
            last = {k: pd.to_numeric(b[k], errors="coerce").iloc[-1] if k in b else np.nan
                    for k in ("s", "cpu_time", "max_rss")}  # fmt: skip
            if np.isfinite(last["s"]):
                rows.append({"stage": rel.parts[0] if len(rel.parts) > 1 else p.stem, "s": float(last["s"]),
                             "cpu": float(last["cpu_time"]), "rss": float(last["max_rss"])})  # fmt: skip
        return rows

    def wall_times(self) -> str:
        rows = self._benchmarks()
        source = "Snakemake's benchmark files (<code>benchmarks/</code>)" if rows else "no Snakemake benchmark files"
        if not any(x["stage"] == "train" for x in rows):
            # no (or partial) benchmarks: training from the cells' own records
            for name, df in self._cell_walls():
                rows += [{"stage": name, "s": float(v), "cpu": np.nan, "rss": np.nan} for v in df["wall_seconds"]]
            source += "; training wall times from the cells table"
        if not rows:
            return "<p>No wall-time records found.</p>"
        g = pd.DataFrame(rows).groupby("stage", sort=False)
        g = g.agg(jobs=("s", "size"), total=("s", "sum"), mean=("s", "mean"), max=("s", "max"),
                  cpu=("cpu", lambda x: x.sum(min_count=1)), rss=("rss", "max")).reset_index()  # fmt: skip
        cols = {"stage": "stage", "jobs": "jobs", "total": "wall total (s)", "mean": "mean (s)", "max": "max (s)",
                "cpu": "CPU total (s)", "rss": "max RSS (MB)"}  # fmt: skip
        return (
            f"<h3>Wall time per stage</h3><p>From {source}: {fmt_num(g['total'].sum())} s of jobs in total.</p>"
            + table(g, cols, text_cols=["stage"], caption="Per-stage wall times")
        )


def build_report(results: str | Path, config: str | Path | None = None, figures: str | Path | None = None) -> str:
    """The report's HTML for a results directory (figures from ``figures``, default RESULTS/figures)."""
    from hexpipe.report.figures import load_manifest, load_results

    res = load_results(results, config)
    fig_dir = Path(figures) if figures else Path(results) / L.FIGURES
    manifest = load_manifest(fig_dir)
    return Report(res, manifest, fig_dir).build()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--results", required=True, type=Path, help="results directory (results/<preset>)")
    p.add_argument("--config", type=Path, default=None, help="effective config (default RESULTS/config.yaml)")
    p.add_argument("--figures", type=Path, default=None, help="figures directory (default RESULTS/figures)")
    p.add_argument("--out", type=Path, default=None, help="output HTML file (default RESULTS/report.html)")


def run(args: argparse.Namespace) -> int:
    out = args.out or Path(args.results) / L.REPORT
    if out.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"--out must be an .html file, got {out}")
    text = build_report(args.results, args.config, args.figures)
    atomic.write_text(text, out)
    print(f"hexpipe report: {len(text) / 1e6:.1f} MB -> {out}")
    return 0
