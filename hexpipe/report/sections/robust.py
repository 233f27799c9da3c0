"""The "Robust statistics" section: each run's IQM and the IQM model's top sets (beyond the thesis)."""

from __future__ import annotations

from markupsafe import Markup

from hexpipe.observations import label
from hexpipe.report.document import Report
from hexpipe.report.markup import table


def build(rep: Report) -> None:
    r = rep.res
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
    rep.section(
        "robust",
        "Robust statistics (beyond the thesis)",
        iqm_figure=Markup(rep.figure("iqm_vs_trimmed_mean")),
        iqm_top_k=itk,
        n_common=len(set(itk) & set(r.model.get("top_k", []))),
        table=Markup(table(iqm, cols, text_cols=["observations"], caption="IQM per run")),
        figures=Markup(rep.rest_of("robust")),
    )
