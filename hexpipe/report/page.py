"""``hexpipe report``: one self-contained HTML page of the whole study, in place of the thesis's Chapter 5.

    hexpipe report --results results/demo --config results/demo/config.yaml --out results/demo/report.html

The page holds the design and alias tables, the run summary (thesis Table 17), every analysis stage
with its fit statistics and residual plots, the term table (Table 21), the final model equation, the
top predictions with intervals (Table 25), the validation ranking (Table 26), test-path success counts,
path following, the CPG figures and the provenance (preset, full config, seeds, library versions, git
commit, per-stage wall times). Every figure of ``figures.json`` (``hexpipe figures``) is embedded as a
base64 PNG, so the file needs nothing else: it can be mailed, archived or opened offline.

Each section starts with a short narrative; every number in it is computed from the results (the
thesis's own findings are quoted as such, for comparison). The narrative and markup of each section are
its template, ``templates/sections/<anchor>.html.j2``: the ``sec_*`` methods below compute the section's
facts and the HTML tables and figures, and :meth:`Report.section` renders the template with them, so the
page's text is edited without touching Python. The file is written atomically.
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
import yaml
from markupsafe import Markup

from hexpipe import atomic
from hexpipe import results as L
from hexpipe.doe.budgets import findings
from hexpipe.doe.design import BLOCK
from hexpipe.doe.validation import summary_lines
from hexpipe.observations import label
from hexpipe.provenance import git_commit
from hexpipe.report.reader import load_manifest, load_results, main_effects_table
from hexpipe.rl.hyperparameters import Hyperparameters, scenario_of

TEMPLATES = Path(__file__).resolve().parent / "templates"
#: the page's style sheet (templates/report.css), inlined so the page stays self-contained
CSS = (TEMPLATES / "report.css").read_text()


def templates():
    """The Jinja2 environment of the report's templates (templates/*.j2); HTML autoescaped."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    # the page's number and set formats, for the section templates (templates/sections/)
    env.filters.update(
        num=fmt_num,
        pct=pct,
        label=lambda o: label(o) if isinstance(o, str) else "none",
        certified=lambda o: label(o) if isinstance(o, str) else "no certified set",  # a cost answer's set
    )
    return env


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
    """Builds the HTML page from a :class:`hexpipe.report.reader.Results` and its figure manifest."""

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

    def section(self, anchor: str, title: str, **data: Any) -> None:
        """Add the section whose prose and markup are ``templates/sections/<anchor>.html.j2``, rendered with
        ``data``; pieces of HTML built here (tables, figures) go in as ``markupsafe.Markup``."""
        body = templates().get_template(f"sections/{anchor}.html.j2").render(**data)
        self.add(anchor, title, body.strip("\n"))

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

        scenario = scenario_of(r.cfg)[0]
        title = f"hexpipe report — preset {r.cfg.get('preset', '?')}" + (
            f", scenario {scenario}" if scenario != "flat" else ""
        )
        man, model = self.fig_dir / Path(L.MANIFEST).name, r.root / L.MODEL
        stale = man.is_file() and model.is_file() and man.stat().st_mtime < model.stat().st_mtime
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
        name, env = scenario_of(r.cfg)
        self.section(
            "summary",
            "Summary of findings",
            limits=self.limits(),
            design=m.get("design", r.design_obj.describe()),
            n_runs=len(s),
            replicants=int(r.cells.groupby("observations").size().max()),
            n_cells=len(r.cells),
            preset=r.cfg.get("preset"),
            scenario={"name": name, "env": env},
            **self.findings(),
        )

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
                f"{default}): at this budget agents have barely begun to learn, so the factors' effects are "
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

    def findings(self) -> dict[str, Any]:
        """The summary's facts (templates/sections/summary.html.j2 says them)."""
        r, m = self.res, self.res.model
        me = main_effects_table(r).pivot(index="factor", columns="level", values="mean")
        diff = (me["on"] - me["off"]).reindex(r.factors)
        top = diff.abs().idxmax()
        s = r.summary()
        full = "".join(r.factors)
        row_all = s[s["observations"] == full]
        all_run = None
        if len(row_all):
            ra = row_all.iloc[0]
            all_run = {
                "run": int(ra["run"]),
                "mean": ra["mean"],
                "n_better": int((s["mean"] > ra["mean"]).sum()),
                "rank": int((s["best_mean"] > ra["best_mean"]).sum()) + 1,
            }
        best = s.sort_values("best_mean", ascending=False).iloc[0]
        st = r.analysis("stages")
        terms = [t for t in m.get("terms", []) if t not in ("1", BLOCK)]
        v = r.table(L.VALIDATION)
        su = r.successes()
        return {
            "top": {
                "factor": top,
                "name": r.factor_names.get(top, top),
                "off": me.loc[top, "off"],
                "on": me.loc[top, "on"],
                "diff": diff[top],
            },
            "all_run": all_run,
            "full": full,
            "n_factors": len(r.factors),
            "best": {"run": int(best["run"]), "observations": best["observations"], "best_mean": best["best_mean"]},
            "stages": None if st is None else [x for x in st.itertuples() if not x.stage.startswith("iqm")],
            "n_main": len([t for t in terms if len(t) == 1]),
            "interactions": [t for t in terms if len(t) > 1],
            "top_k": list(zip(m.get("top_k", []), m.get("top_k_reward", []), strict=False)),
            "validation": summary_lines(v)[-1] if v is not None and v["solution"].notna().any() else None,
            "successes": None if su is None else (int(su["successes"].sum()), int(su["n_paths"].sum())),
        }

    # 2 --------------------------------------------------------------------------------------------------
    def sec_design(self) -> None:
        r = self.res
        d = r.design.copy()
        for f in r.factors:
            d[f] = d[f].map(pm)
        d["observations"] = [label(o) for o in d["observations"]]
        block_col = {"block": "block"} if "block" in d else {}
        tables = [
            table(
                d,
                {"run": "run", **{f: f for f in r.factors}, **block_col, "observations": "observations"},
                text_cols=["observations"],
                caption="Design runs",
            )
        ]
        al = r.table(L.ALIASES)
        n_alias = None
        if al is not None:
            n_alias = max(len(c.split(" + ")) for c in al["chain"]) - 1
            al = al.copy()
            al["term"] = al["term"].replace({"1": "constant"})
            cols = {"term": "term", "in_model": "in model", "chain": "alias chain"}
            tables.append(table(al, cols, text_cols=["term", "chain"], caption="Alias structure (thesis Appendix A)"))
        self.section(
            "design",
            "Design and alias structure",
            describe=r.design_obj.describe(),
            factor_names=r.factor_names,
            n_alias=n_alias,
            fold=self.fold_facts(),
            tables=Markup("".join(tables)),
            figures=Markup(self.rest_of("design")),
        )

    def fold_facts(self) -> dict[str, Any] | None:
        """A folded design (issue 18): what the fold resolved, and how the final model changed
        (templates/sections/fold.html.j2); None for a design without a fold."""
        f = self.res.model.get("fold") or {}
        if not f:
            return None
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
        return {
            **f,
            "what": "every factor" if f["fold"] == "all" else f"factor {f['fold']}",
            "n": int(self.res.design["run"].max()),
            "resolved": resolved,
            "still": still,
            "half_terms": [t for t in f["half_terms"] if t != "1"],
            "terms": [t for t in f["terms"] if t != "1"],
        }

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
        self.section(
            "experiment",
            "Designed experiment results",
            drop_text=drop_text,
            n_bold=sum(bool(b) for b in bold),
            table=Markup(
                table(s, cols, bold=bold, text_cols=["observations"], caption="Run summary (thesis Table 17)")
            ),
            figures=Markup(
                "\n".join([self.figures(["fig31_reward_histogram", "fig32_main_effects"]), self.rest_of("experiment")])
            ),
        )

    def sec_learning(self) -> None:
        if not any(m["section"] == "learning" for m in self.manifest):
            return
        self.section("learning", "Learning curves and test paths", figures=Markup(self.rest_of("learning")))

    # 4 --------------------------------------------------------------------------------------------------
    def sec_analysis(self) -> None:
        r, m = self.res, self.res.model
        st = r.analysis("stages")
        if st is None:
            self.section("analysis", "Regression analysis", missing=True)
            return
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
        stage_table = table(
            st,
            cols,
            formats=pf,
            text_cols=["label", "response"],
            caption="Fit of each model stage (thesis Tables 19, 20, 22, 23)",
        )
        figures_top = self.figures(["stages_r2", "scale_search"])
        stages = [
            {
                "label": row.label,
                "thesis": self.stage_thesis(row.stage),
                "n_obs": int(row.n_obs),
                "n_terms": int(row.n_terms),
                "r2": row.r2,
                "r2_adj": row.r2_adj,
                "r2_pred": row.r2_pred,
                "figure": Markup(self.figure(f"residuals_{row.stage}")),
            }
            for row in st.itertuples()
        ]
        full_terms, elimination_table, reduced_table = self.term_tables()
        self.section(
            "analysis",
            "Regression analysis",
            missing=False,
            alpha=float(m.get("alpha", 0.05)),
            stage_table=Markup(stage_table),
            figures_top=Markup(figures_top),
            scale=r.scale,
            stages=stages,
            full_terms=full_terms,
            elimination_table=Markup(elimination_table),
            reduced_table=Markup(reduced_table),
            equation=self.equation(),
            calibration=self.calibration_facts(),
            figures=Markup("\n".join([self.figure("fig46_interactions"), self.rest_of("analysis")])),
        )

    def calibration_facts(self) -> dict[str, Any] | None:
        """Issue 26: each claim's error rate measured by ``hexpipe calibrate`` at this study's design and
        replication (R/analysis/calibration/): false-positive rates of the tests, the run-mean PI's
        coverage, the top-k hit rate. None when the study has not been calibrated."""
        path = self.res.root / L.CALIBRATION_SUMMARY
        if not path.is_file():
            return None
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
                "validation_level": "validation rejects a top set whose true mean equals its prediction",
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
        facts = {
            **{k: summary[k] for k in ("design_runs", "replicants", "kept_per_run", "studies", "alpha", "confidence")},
            "fp_thesis": rate(head.get("false_positive_transformed") or head.get("false_positive_best_k")),
            "fp_iqm": rate(head.get("false_positive_iqm_full")),
            "pi_lof_other": rate(head.get("run_mean_pi_lack_of_fit_other")),
            "table": Markup(""),
        }
        if rows:
            facts["table"] = Markup(
                table(
                    pd.DataFrame(rows),
                    {"claim": "claim", "truth": "truth", "nominal": "nominal", "rate": "measured", "mc_se": "MC SE"},
                    formats={"nominal": pct, "rate": pct, "mc_se": pct},
                    text_cols=["claim", "truth"],
                    caption="Calibrated error rates at this study's design and replication (issue 26)",
                )
            )
        return facts

    @staticmethod
    def stage_thesis(stage: str) -> str:
        """What the thesis found at this stage (the analysis section's sentence after ours)."""
        return {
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
        }.get(stage, "")

    def term_tables(self) -> tuple[dict[str, Any] | None, str, str]:
        """The full model's terms (their table and what it was fitted to), the elimination's steps and the
        final model's terms, as HTML tables (the analysis section's)."""
        r, m = self.res, self.res.model
        stage = "transformed" if r.analysis("terms_transformed") is not None else "best_k"
        t = r.analysis(f"terms_{stage}")
        full_terms, elimination, reduced = None, "", ""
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
            html_table = table(
                t,
                cols,
                formats=fm,
                bold=t["significant"].tolist(),
                text_cols=["term"],
                caption=f"Terms of the full model on {label} (thesis Table 21)",
            )
            full_terms = {"n": len(t), "response": label, "table": Markup(html_table)}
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
            elimination = table(el, cols, formats=fm, caption="Backward elimination, step by step")
        tr = r.analysis("terms_reduced")
        if tr is not None:
            tr = tr.copy()
            tr["term"] = tr["term"].replace({"1": "constant"})
            nd = 5 if tr["coef"].abs().max() < 10 else 2
            cols = {"term": "term", "effect": "effect", "coef": "coefficient", "se_coef": "SE coef", "p": "p"}
            fm = {c: (lambda v, nd=nd: fmt_num(v, nd)) for c in ("effect", "coef", "se_coef")}
            fm["p"] = lambda v: fmt_num(v, 3)
            reduced = table(
                tr,
                cols,
                formats=fm,
                bold=tr["significant"].tolist(),
                text_cols=["term"],
                caption="Terms of the final reduced model",
            )
        return full_terms, elimination, reduced

    def equation(self) -> dict[str, Any] | None:
        """The final model's equation in coded units (the analysis section shows it), or None."""
        r, m = self.res, self.res.model
        terms, coef = m.get("terms", []), m.get("coefficients", {})
        if not terms:
            return None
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
        return {
            "text": f"{lhs} = " + "".join(pieces),
            "scale": r.scale,
            "S": float(m.get("residual_std", float("nan"))),
            "df": m.get("df_resid", "?"),
        }

    # 5 --------------------------------------------------------------------------------------------------

    def _steepness(self, first) -> dict | None:
        """s/σ̂ of the validation table, its band, and the calibrated false-alarm rate of the verdict in that
        band (the study's own ``calibrate`` output, null truth), or None without a steepness column."""
        ratio = first.get("steepness")
        if ratio is None or pd.isna(ratio) or not np.isfinite(float(ratio)):
            return None
        band = str(first.get("steepness_band", ""))
        out = {"ratio": float(ratio), "band": band, "rate": None, "mc_se": None, "studies": None}
        sel = self.res.table(f"{L.CALIBRATION}/selection.parquet")
        if sel is not None and "where" in sel:
            d = sel[(sel["scenario"] == "null") & (sel["measure"] == "validation_level_by_steepness")]
            d = d[(d["where"] == band) & (d["count"] > 0)]
            if len(d):
                row = d.iloc[0]
                out.update(rate=float(row["rate"]), mc_se=float(row["mc_se"]), studies=int(row["studies"]))
        return out

    def sec_validation(self) -> None:
        r, m = self.res, self.res.model
        top_k, validation, success = None, None, None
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
            top_k = {
                "n_combos": 2 ** len(r.factors),
                "n": len(tk),
                "table": Markup(
                    table(
                        tk,
                        cols,
                        formats=fm,
                        text_cols=["observations", "ci", "rci", "rpi"],
                        caption="Top predicted observation sets (thesis Table 25)",
                    )
                ),
            }
        predictions_figure = self.figure("predictions_top")
        v = r.table(L.VALIDATION)
        if v is not None:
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
            shortfall = None
            if "shortfall_p" in v:
                first = v.iloc[0]
                alpha, target = float(first.get("alpha", 0.05)), float(first.get("target_power", 0.8))
                stated = float(first.get("stated_shortfall", np.nan))
                sol = v[v["solution"].notna()]
                fresh = not sol["in_sample"].astype(bool).any() if len(sol) else True
                tested = sol[sol["shortfall_p"].notna()]
                shortfall = {
                    "alpha": alpha,
                    "target": target,
                    "stated": stated,
                    "fresh": fresh,
                    "variance_from": first.get("variance_from", "residual"),
                    "steepness": self._steepness(first),
                    "tested": [
                        {"observations": o, "detectable": d if np.isfinite(d) else None, "power": pw}
                        for o, d, pw in zip(
                            tested["observations"], tested["detectable_shortfall"], tested["power"], strict=True
                        )
                    ],
                }
            validation = {
                "shortfall": shortfall,
                "summary_lines": summary_lines(v),
                "table": Markup(
                    table(
                        v,
                        cols,
                        formats={"shortfall_p": lambda x: "" if pd.isna(x) else f"{x:.3g}"},
                        highlight=v["solution"].notna().tolist(),
                        text_cols=["label", "observations", "source"],
                        caption="Validation ranking (thesis Table 26); highlighted: the predicted sets",
                    )
                ),
            }
        ranking_figure = self.figure("validation_ranking")
        su = r.successes()
        if su is not None:
            su = su.copy()
            su["rate"] = su["successes"] / su["n_paths"]
            tp = r.test_paths
            su["observations"] = [label(o) for o in su["observations"]]
            success = {
                "seconds": float(tp.get("seconds", 30)),
                "n_offsets": len(tp.get("offsets", [])),
                "success_x": float(tp.get("success_x", 4)),
                "success_band": float(tp.get("success_band", 0.25)),
                "table": table(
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
                ),
            }
            success["table"] = Markup(success["table"])
        figures = "\n".join(
            [self.figures(["fig47_success_area", "fig48_reward_vs_success"]), self.rest_of("validation")]
        )
        self.section(
            "validation",
            "Predictions and validation",
            top_k=top_k,
            predictions_figure=Markup(predictions_figure),
            validation=validation,
            ranking_figure=Markup(ranking_figure),
            success=success,
            figures=Markup(figures),
        )

    def sec_robust(self) -> None:
        r = self.res
        iqm = r.analysis("iqm")
        if iqm is None:
            return
        iqm = iqm.copy()
        conf = float(iqm["confidence"].iloc[0]) if "confidence" in iqm else 0.95
        iqm["observations"] = [label(o) for o in iqm["observations"]]
        itk = r.model.get("iqm", {}).get("top_k", [])
        cols = {
            "run": "run",
            "observations": "observations",
            "iqm": "IQM",
            "iqm_lower": f"{100 * conf:.0f} % CI low",
            "iqm_upper": "CI high",
        }
        self.section(
            "robust",
            "Robust statistics (beyond the thesis)",
            iqm_figure=Markup(self.figure("iqm_vs_trimmed_mean")),
            iqm_top_k=itk,
            n_common=len(set(itk) & set(r.model.get("top_k", []))),
            table=Markup(table(iqm, cols, text_cols=["observations"], caption="IQM per run")),
            figures=Markup(self.rest_of("robust")),
        )

    def sec_cost(self) -> None:
        r = self.res
        t = r.analysis("costs")
        doc = r.model.get("costs")
        if t is None or not doc:
            return
        m, q = doc["model"], doc["iqm"]
        unit = m.get("unit", "")
        if "margin" not in m:  # a model.json from before issue 26
            self.section("cost", "Sensor cost (beyond the thesis)", outdated=True)
            return
        margin = float(m["margin"])
        front = t[t["pareto"]].sort_values("cost").copy()
        front["observations"] = [label(o) for o in front["observations"]]
        front["trained"] = np.where(front["trained"], "design run", "predicted only")
        front_table = table(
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
        self.section(
            "cost",
            "Sensor cost (beyond the thesis)",
            outdated=False,
            unit=unit,
            margin=margin,
            confidence=100 * float(m["confidence"]),
            n_sets=len(t),
            model=m,
            iqm=q,
            figure=Markup(self.figure("costs_pareto")),
            table=Markup(front_table),
            figures=Markup(self.rest_of("cost")),
        )

    def sec_budget(self) -> None:
        """How the answer moves with training (issue 25): the anytime analysis of hexpipe.doe.budgets."""
        r = self.res
        t = {n: r.table(L.budget_table(n)) for n in L.BUDGET_TABLES}
        if any(v is None for v in t.values()):
            return
        s, ch = t["summary"], t["changes"]
        fd = findings(s, t["terms"], t["top_k"], ch)
        b = fd["budgets"]
        top_of = {e: g.sort_values("solution")["observations"].tolist() for e, g in t["top_k"].groupby("budget")}
        changes_table = table(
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
        shown = s.assign(top=[", ".join(label(o) for o in top_of[e]) for e in s["budget"]])
        cols = {"budget": "episodes", "final_terms": "final model", "top": "top sets"}
        if "cost_cheapest_as_good" in shown:
            shown["cost_cheapest_as_good"] = [label(o) for o in shown["cost_cheapest_as_good"]]
            cols["cost_cheapest_as_good"] = "cheapest as good"
        cols.update({"r2": "R²", "r2_pred": "pred. R²", "S": "S"})
        answers_table = table(
            shown,
            cols,
            formats={"r2": pct, "r2_pred": pct, "S": lambda v: f"{v:.4g}"},
            text_cols=["final_terms", "top", "cost_cheapest_as_good"],
            caption="The answer at each budget (final model on its own scale: s differs between budgets)",
        )
        self.section(
            "budget",
            "How the answer moves with training",
            fd=fd,
            window=int(s["window"].iloc[0]),
            alpha=float(ch["alpha"].iloc[0]),
            n_factors=len(ch),
            top_last=top_of[b[-1]],
            effects_figure=Markup(self.figure("budget_effects")),
            changes_table=Markup(changes_table),
            terms_figure=Markup(self.figure("budget_terms")),
            answers_table=Markup(answers_table),
            figures=Markup(self.rest_of("budget")),
        )

    def sec_deployment(self) -> None:
        r = self.res
        if not any(m["section"] == "deployment" for m in self.manifest):
            return
        fj = r.root / L.FOLLOW_META
        self.section(
            "deployment",
            "Path following",
            follow=atomic.read_json(fj) if fj.is_file() else None,
            figures=Markup(self.rest_of("deployment")),
        )

    def sec_cpg(self) -> None:
        if not any(m["section"] == "cpg" for m in self.manifest):
            return
        # thesis order: control loop and pipeline, the robot, filtering, CPG, mapping, reward, normalisations,
        # networks, start offsets
        figures = "\n".join([self.figures(CPG_ORDER), self.rest_of("cpg")])
        self.section("cpg", "Central pattern generator and environment", figures=Markup(figures))

    # 6 --------------------------------------------------------------------------------------------------
    def sec_provenance(self) -> None:
        r = self.res
        cell = self.cell_meta()
        hp = (cell[1].get("hyperparameters") or {}) if cell is not None else {}
        if hp:
            # a field missing from an older cell.json was trained at the trainer's default for it
            hp = {**dataclasses.asdict(Hyperparameters()), **hp}
            if "behaviour" not in cell[1]:  # behaviour 1 (before the reward's [48] form) had only this form
                hp["reward_form"] = cell[1]["hyperparameters"].get("reward_form", "ts_weighted")
        lib = {"python": platform.python_version()}
        for mod in ("numpy", "pandas", "scipy", "statsmodels", "matplotlib"):
            try:
                lib[mod] = __import__(mod).__version__
            except Exception:  # noqa: BLE001
                pass
        rows = []
        if cell is not None:
            rows += [
                {"library": k, "version": v, "where": "training (cell.json)"}
                for k, v in sorted(cell[1].get("versions", {}).items())
            ]
        rows += [{"library": k, "version": v, "where": "analysis/report (this run)"} for k, v in lib.items()]
        seeds = None
        if "seed" in r.cells:
            c = r.cells[["observations", "replicant", "seed"]].copy()
            c["observations"] = [label(o) for o in c["observations"]]
            c["seed"] = c["seed"].astype(str)
            seeds = Markup(table(c, text_cols=["observations", "seed"]))
        cfg_path = r.root / L.CONFIG
        self.section(
            "provenance",
            "Provenance",
            preset=r.cfg.get("preset"),
            base_seed=r.cfg.get("base_seed"),
            common_starts=r.cfg.get("common_starts", True),
            hp=hp or None,
            behaviour=cell[1].get("behaviour", 1) if cell is not None else None,
            cell_path=str(cell[0].relative_to(r.root)) if cell is not None else None,
            cell_commit=cell[1].get("git_commit", "?") if cell is not None else None,
            report_commit=git_commit() or "unknown",
            library_table=Markup(
                table(pd.DataFrame(rows), text_cols=["library", "version", "where"], caption="Library versions")
            ),
            wall_times=self.wall_times(),
            seeds_table=seeds,
            config_text=cfg_path.read_text() if cfg_path.is_file() else yaml.safe_dump(r.cfg, sort_keys=True),
        )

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

    def wall_times(self) -> dict[str, Any] | None:
        """Wall time per stage (the provenance section's table), or None without any record."""
        rows = self._benchmarks()
        source = "Snakemake's benchmark files (<code>benchmarks/</code>)" if rows else "no Snakemake benchmark files"
        if not any(x["stage"] == "train" for x in rows):
            # no (or partial) benchmarks: training from the cells' own records
            for name, df in self._cell_walls():
                rows += [{"stage": name, "s": float(v), "cpu": np.nan, "rss": np.nan} for v in df["wall_seconds"]]
            source += "; training wall times from the cells table"
        if not rows:
            return None
        g = pd.DataFrame(rows).groupby("stage", sort=False)
        g = g.agg(jobs=("s", "size"), total=("s", "sum"), mean=("s", "mean"), max=("s", "max"),
                  cpu=("cpu", lambda x: x.sum(min_count=1)), rss=("rss", "max")).reset_index()  # fmt: skip
        cols = {"stage": "stage", "jobs": "jobs", "total": "wall total (s)", "mean": "mean (s)", "max": "max (s)",
                "cpu": "CPU total (s)", "rss": "max RSS (MB)"}  # fmt: skip
        return {
            "source": Markup(source),
            "total": g["total"].sum(),
            "table": Markup(table(g, cols, text_cols=["stage"], caption="Per-stage wall times")),
        }


def build_report(results: str | Path, config: str | Path | None = None, figures: str | Path | None = None) -> str:
    """The report's HTML for a results directory (figures from ``figures``, default RESULTS/figures)."""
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
