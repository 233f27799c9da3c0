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
its template, ``templates/sections/<anchor>.html.j2``; each section's facts, tables and figures are
computed by its module in :mod:`hexpipe.report.sections` (``build(report)``), and
:meth:`hexpipe.report.document.Report.section` renders the template with them, so the page's text is
edited without touching Python and a section's Python without reading the others'. The file is written atomically.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hexpipe import atomic
from hexpipe import results as L
from hexpipe.report import sections
from hexpipe.report.document import Report
from hexpipe.report.reader import load_manifest, load_results


def assemble(report: Report) -> str:
    """Every section in the page's order (:data:`hexpipe.report.sections.ORDER`), the figures no section
    showed under "Other figures" before the provenance, and the page around them."""
    for section in sections.ORDER:
        if section is sections.provenance:
            leftover = [m["id"] for m in report.manifest if m["id"] not in report.used]
            if leftover:
                report.add("other", "Other figures", report.figures(leftover))
        section.build(report)
    return report.page()


def build_report(results: str | Path, config: str | Path | None = None, figures: str | Path | None = None) -> str:
    """The report's HTML for a results directory (figures from ``figures``, default RESULTS/figures)."""
    res = load_results(results, config)
    fig_dir = Path(figures) if figures else Path(results) / L.FIGURES
    manifest = load_manifest(fig_dir)
    return assemble(Report(res, manifest, fig_dir))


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
