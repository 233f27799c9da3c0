"""The "Designed experiment results" section: the run summary (thesis Table 17)."""

from __future__ import annotations

from markupsafe import Markup

from hexpipe.observations import label
from hexpipe.report.document import Report
from hexpipe.report.markup import table


def build(rep: Report) -> None:
    r = rep.res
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
    rep.section(
        "experiment",
        "Designed experiment results",
        drop_text=drop_text,
        n_bold=sum(bool(b) for b in bold),
        table=Markup(table(s, cols, bold=bold, text_cols=["observations"], caption="Run summary (thesis Table 17)")),
        figures=Markup(
            "\n".join([rep.figures(["fig31_reward_histogram", "fig32_main_effects"]), rep.rest_of("experiment")])
        ),
    )
