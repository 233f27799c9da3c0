"""The "Path following" section: the best agent on the alternating lines and the sweeping turn."""

from __future__ import annotations

from markupsafe import Markup

from hexpipe import atomic
from hexpipe import results as L
from hexpipe.report.document import Report


def build(rep: Report) -> None:
    r = rep.res
    if not any(m["section"] == "deployment" for m in rep.manifest):
        return
    fj = r.root / L.FOLLOW_META
    rep.section(
        "deployment",
        "Path following",
        follow=atomic.read_json(fj) if fj.is_file() else None,
        figures=Markup(rep.rest_of("deployment")),
    )
