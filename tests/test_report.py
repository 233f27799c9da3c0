"""hexpipe.report.page: the self-contained HTML report, checked as text and rendered in headless Chromium.

The results come from tests/synthetic.py (fixture ``results`` of tests/conftest.py, one build per session).
Chromium is Debian's ``chromium`` package; the session fixture installs it (as root, apt-get) where
``/usr/bin/chromium`` is missing, so ``make test`` needs nothing else.
"""

from __future__ import annotations

import base64
import binascii
import html
import io as _io
import json
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from synthetic import PNG_MAGIC

from hexpipe import atomic
from hexpipe.cli import main
from hexpipe.config import load_config
from hexpipe.doe.analysis import analyze, write_outputs

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="session")
def report(results) -> Path:
    root = results
    out = root / "report.html"
    assert main(["report", "--results", str(root), "--config", str(root / "config.yaml"), "--out", str(out)]) == 0
    return out


class _Images(HTMLParser):
    """Collects <img src>, external references and figure ids from an HTML document."""

    def __init__(self):
        super().__init__()
        self.images: list[str] = []
        self.external: list[str] = []
        self.figures: list[str] = []
        self.scripts = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append(a.get("src", ""))
        if tag == "figure" and a.get("id"):
            self.figures.append(a["id"])
        if tag == "script":
            self.scripts += 1
        for key in ("src", "href"):
            v = a.get(key) or ""
            if re.match(r"^(https?:)?//", v) or (key == "src" and v and not v.startswith("data:")):
                self.external.append(v)


def _parse(text: str) -> _Images:
    p = _Images()
    p.feed(text)
    return p


def _decode_png(src: str):
    from PIL import Image

    assert src.startswith("data:image/png;base64,"), src[:60]
    data = base64.b64decode(src.split(",", 1)[1], validate=True)
    assert data[:8] == PNG_MAGIC
    im = Image.open(_io.BytesIO(data))
    im.verify()
    return data


# ----------------------------------------------------------------------------------------------------
# The HTML itself
# ----------------------------------------------------------------------------------------------------


def test_report_embeds_every_figure_and_nothing_external(report):
    root = report.parent
    text = report.read_text()
    manifest = json.loads((root / "figures/figures.json").read_text())
    doc = _parse(text)
    assert doc.external == [] and 'src="http' not in text and "<link" not in text and doc.scripts == 0
    assert sorted(doc.figures) == sorted(f"fig-{m['id']}" for m in manifest), "every figure embedded exactly once"
    assert len(doc.images) == len(manifest)
    by_bytes = {(root / "figures" / m["png"]).read_bytes() for m in manifest}
    for src in doc.images:
        assert _decode_png(src) in by_bytes  # the exact PNG hexpipe figures wrote
    for m in manifest:  # every title and caption is there, HTML-escaped
        assert html.escape(m["title"]) in text and html.escape(m["caption"]) in text, m["id"]


def test_report_content_comes_from_the_data(report):
    root = report.parent
    text = report.read_text()
    model = json.loads((root / "analysis/model.json").read_text())
    # the top-3 sets, with their predicted rewards, in the summary and in Table 25
    for obs, y in zip(model["top_k"], model["top_k_reward"], strict=True):
        assert f"<b>{obs}</b> ({y:,.1f})".replace("-", "−") in text
    assert "Top predicted observation sets (thesis Table 25)" in text
    assert "Not calibrated: run <code>hexpipe calibrate</code>" in text  # no R/analysis/calibration here (issue 26)
    # the final model equation: every term of model.json with its coefficient
    eq = re.search(r'<div class="eq">(.*?)</div>', text, re.S).group(1)
    assert eq.startswith("Y′ = ") and f"Y = {model['s']:.6g} · ln(Y′)" in eq
    for term in model["terms"][1:]:
        assert " " + "·".join(term) in eq
    # Table 21: significant terms bold; Table 26 and 17 present; stage table rows
    terms = pd.read_parquet(root / "analysis/terms_transformed.parquet")
    t21 = text[text.index("(thesis Table 21)") :]
    t21 = t21[: t21.index("</table>")]
    bold_terms = re.findall(r'<tr class="bold"><td class="txt">([^<]+)</td>', t21)
    expected = [("constant" if t == "1" else t) for t in terms.loc[terms["significant"], "term"]]
    assert bold_terms == expected and len(expected) > 0
    val = pd.read_parquet(root / "tables/validation.parquet")
    assert "Validation ranking (thesis Table 26)" in text
    # issue 25: fresh validation, compared on the model's scale, with its power stated per solution
    assert "trained afresh from the validation seed stream" in text and "one-sided test" in text
    sol = val[val["solution"].notna()]
    assert len(sol) == 3 and (sol["source"] == "validation").all() and sol["power"].between(0, 1).all()
    assert "detects with 80 % probability" in text
    for label in val["label"]:
        assert f">{label}<" in text
    stages = pd.read_parquet(root / "analysis/stages.parquet")
    for row in stages.itertuples():
        assert f">{row.label}<" in text and f"{100 * row.r2:.1f} %" in text
    # the narrative numbers: main effect of C and the run with all seven observations
    cells = pd.read_parquet(root / "tables/cells.parquet")
    c_on = cells[cells["observations"].str.contains("C")]["final_average_reward"].mean()
    assert f"{c_on:,.1f}".replace("-", "−") in text
    assert "Largest main effect: <b>C</b>" in text and "Scenario <b>flat</b>" in text
    assert re.search(r"Run 32 with all 7 groups \(ABCDEFG\) averages", text)
    # the cost section (issue 18) states model.json's answer and the front
    cost = text[text.index('id="cost"') :]
    cost = cost[: cost.index("</section>")]
    m = model["costs"]["model"]
    if m["cheapest_as_good"] is None:
        assert "<b>no set</b> is certified within the margin" in cost
    else:
        assert f"sets are as good, the cheapest <b>{m['cheapest_as_good'] or 'none'}</b>" in cost
        if not m["cheapest_is_trained"]:
            assert "<b>predicted only, never trained</b>" in cost
    assert f"<b>{m['margin']:g}</b> reward units per episode" in cost and f"≥ −{m['margin']:g}" in cost
    front = pd.read_parquet(root / "analysis/costs.parquet").query("pareto")
    assert all(f">{o or 'none'}<" in cost for o in front["observations"])


def test_report_provenance(report):
    root = report.parent
    text = report.read_text()
    prov = text[text.index('id="provenance"') :]
    assert "0123456789abcdef0123456789abcdef01234567" in prov  # git commit from cell.json
    assert "torch" in prov and "2.13.0+cpu" in prov and "statsmodels" in prov
    assert "Per-stage wall times" in prov and ">train<" in prov and ">analyze<" in prov
    assert "120.0" in prov  # the two train benchmark files: 61 + 59 s
    cfg = (root / "config.yaml").read_text()
    assert "base_seed: 1234" in cfg and "base_seed: 1234" in prov
    assert "Cell seeds" in prov
    assert "60 episodes × 15.0 s at a control step of 0.1 s" in prov and "last 20 episodes" in prov
    assert "common starts" in prov
    # fields this cell.json predates are reported at the trainer's defaults
    assert "1 gradient step(s) per update" in prov and "body-tilt gain 1.0" in prov


def test_report_without_transform_validation_or_benchmarks(tmp_path, report):
    root = tmp_path / "r"
    shutil.copytree(report.parent, root, ignore=shutil.ignore_patterns("benchmarks", "validation.parquet", "*.html"))
    cfg = load_config(root / "config.yaml")
    cfg["analysis"]["transform"] = "none"
    cfg["scenario"] = "rough"  # a scenario's study says which world it ran in (issue 17)
    atomic.write_text(yaml.safe_dump(cfg), root / "config.yaml")
    shutil.rmtree(root / "analysis")
    write_outputs(analyze(pd.read_parquet(root / "tables/cells.parquet"), cfg), root / "analysis")
    # the figures of the old analysis that a transform-free one does not have
    manifest = json.loads((root / "figures/figures.json").read_text())
    keep = [m for m in manifest if m["id"] not in ("residuals_transformed", "scale_search")]
    atomic.write_json(keep, root / "figures/figures.json")
    os.utime(root / "figures/figures.json", (1, 1))  # older than the new analysis
    assert main(["report", "--results", str(root)]) == 0
    text = (root / "report.html").read_text()
    assert "older than the analysis" in text  # stale figures are flagged
    assert "<title>hexpipe report — preset smoke, scenario rough</title>" in text
    assert "Scenario <b>rough</b>" in text and "terrain_rms = 0.01" in text
    assert "transform: none" in text and "Model using transformed data" not in text
    eq = re.search(r'<div class="eq">(.*?)</div>', text, re.S).group(1)
    assert eq.startswith("Ŷ = ") and "ln(" not in eq
    assert "No validation table" in text
    assert "no benchmark files; training wall times from the cells table" in text
    model = json.loads((root / "analysis/model.json").read_text())
    assert all(f"<b>{o}</b>" in text for o in model["top_k"])


def test_report_user_errors_leave_nothing(tmp_path, report, capsys):
    root = tmp_path / "r"
    shutil.copytree(report.parent, root, ignore=shutil.ignore_patterns("*.html"))
    out = root / "report.html"
    # --out that is not HTML
    assert main(["report", "--results", str(root), "--out", str(root / "report.txt")]) == 2
    # a manifest naming a missing figure: refused, no (partial) report
    manifest = json.loads((root / "figures/figures.json").read_text())
    (root / "figures" / manifest[0]["png"]).unlink()
    assert main(["report", "--results", str(root)]) == 2
    assert not out.exists()
    # no manifest at all
    (root / "figures/figures.json").unlink()
    assert main(["report", "--results", str(root)]) == 2
    assert main(["report", "--results", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "hexpipe figures" in err and "Traceback" not in err
    assert not out.exists() and not list(root.glob(".report.html.*"))


# ----------------------------------------------------------------------------------------------------
# In a real browser
# ----------------------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def chromium() -> Path:
    """Debian's chromium; installed with apt-get (as root) where it is missing."""
    if not CHROMIUM.exists():
        if os.geteuid() != 0 or shutil.which("apt-get") is None:
            pytest.skip("chromium is not installed and this user cannot apt-get install it")
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        for cmd in (["apt-get", "update"], ["apt-get", "install", "-y", "chromium"]):
            r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1200)
            if r.returncode != 0:
                # root with apt-get (CI): a failed install is a failure, not a silently skipped check
                pytest.fail(f"could not install chromium ({' '.join(cmd)}): {r.stderr.strip()[-300:]}")
    return CHROMIUM


def _chromium(binary: Path, tmp: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp / "profile"
    profile.mkdir(exist_ok=True)
    cmd = [str(binary), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args]
    r = subprocess.run(cmd, capture_output=True, timeout=180, env=dict(os.environ, HOME=str(tmp)))
    assert r.returncode == 0, r.stderr.decode(errors="replace")[-2000:]
    return r


def test_report_renders_in_headless_chromium(chromium, report, tmp_path):
    """The report as a browser draws it (headless Chromium, installed by apt-get as root): a screenshot
    that is not blank, every image a valid PNG in the parsed DOM, and each decoded by the browser."""
    from PIL import Image

    shot = tmp_path / "shot.png"
    _chromium(chromium, tmp_path, f"--screenshot={shot}", "--window-size=1200,3000", report.as_uri())
    with Image.open(shot) as im:
        assert im.size == (1200, 3000)
        grey = np.asarray(im.convert("L"), dtype=float)
    assert grey.std() > 10, "screenshot is blank"
    assert (grey < 128).mean() > 0.01, "no text or figures visible"
    assert (grey > 240).mean() > 0.3, "page background should be mostly white"

    # the DOM as Chromium parsed it: every <img> is a data URI that decodes to a valid PNG
    dom = _chromium(chromium, tmp_path, "--dump-dom", report.as_uri()).stdout.decode()
    doc = _parse(dom)
    manifest = json.loads((report.parent / "figures/figures.json").read_text())
    assert len(doc.images) == len(manifest) and doc.external == []
    for src in doc.images:
        try:
            _decode_png(src)
        except (binascii.Error, AssertionError, OSError) as exc:
            raise AssertionError(f"broken image in the rendered DOM: {src[:60]}…") from exc

    # and Chromium itself decoded every image: a probe script (in a copy of the page, not the report)
    # writes the number of loaded and broken images into the DOM after the load event
    probe = tmp_path / "probe.html"
    script = (
        "<script>addEventListener('load',()=>{const im=[...document.images];"
        "const bad=im.filter(i=>!(i.complete&&i.naturalWidth>0)).length;"
        "const p=document.createElement('pre');p.id='probe';"
        "p.textContent='images='+im.length+' broken='+bad;document.body.appendChild(p);});</script>"
    )
    probe.write_text(report.read_text().replace("</body>", script + "</body>"))
    dom = _chromium(chromium, tmp_path, "--virtual-time-budget=15000", "--dump-dom", probe.as_uri()).stdout.decode()
    m = re.search(r'<pre id="probe">images=(\d+) broken=(\d+)</pre>', dom)
    assert m, "the probe did not run"
    assert int(m.group(1)) == len(manifest) and int(m.group(2)) == 0


def test_a_folded_study_reports_what_the_fold_resolved(tmp_path):
    """Issue 18: a study with design.fold = C (64 runs, a block) goes through analysis, figures and the
    report; the design section states the two defining relations, the separated chains and both models."""
    import matplotlib.pyplot as plt
    from synthetic import build_results

    from hexpipe.report.figures import analysis as F
    from hexpipe.report.reader import load_results

    root = build_results(tmp_path / "fold", fold="C")
    model = json.loads((root / "analysis/model.json").read_text())
    assert model["fold"]["relation"] == "I + ABDEG" and "Block" in model["terms"]
    # the figures that read the design's terms and levels, drawn directly (all of them take a minute)
    res = load_results(root)
    for drawn in (F.fig_interactions(res), F.fig_main_effects(res), F.fig_residuals(res, "reduced", "r", "—")):
        assert "Block" not in drawn.title
        plt.close(drawn.fig)
    (root / "figures").mkdir()
    atomic.write_json([], root / "figures" / "figures.json")
    out = root / "report.html"
    assert main(["report", "--results", str(root), "--out", str(out)]) == 0
    text = out.read_text()
    design = text[text.index('id="design"') :]
    design = design[: design.index("</section>")]
    assert "Fold-over on factor C" in design and "becomes I + ABDEG (resolution V)" in design
    assert "CE = FG" in design and "The half's final model alone" in design
    assert "Y′ = " in text and " Block" in text  # the block term is in the model equation, not as B·l·o·c·k


def test_report_prints_no_nan_and_marks_a_study_too_short_to_conclude(report):
    """Issue 29: no `nan` anywhere a reader sees (a missing number says why), and the smoke study's 6
    episodes are flagged at the top as unable to support conclusions."""
    import re

    text = report.read_text()
    visible = re.sub(r'src="data:[^"]*"', "", text)
    visible = re.sub(r"<[^>]+>", " ", visible)
    hits = [visible[max(0, m.start() - 60) : m.end() + 20] for m in re.finditer(r"\b(nan|NaN)\b", visible)]
    assert hits == [], hits[:5]
    summary = text[text.index('id="summary"') :]
    assert summary.index("cannot support conclusions") < summary.index("A MuJoCo hexapod walks")
