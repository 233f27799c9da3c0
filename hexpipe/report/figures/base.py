"""The figure registry: :func:`figure` registers a drawing function as one figure of a report section,
:func:`figure_variants` as a family (one per analysis stage); :data:`REGISTRY` is the one list the
figures stage, the report and the tests read. Also the house style (colours, matplotlib settings) and
the checks a figure can name (``check=``) for results that cannot support it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from hexpipe import results as L  # noqa: E402

if TYPE_CHECKING:
    from hexpipe.report.reader import Results

#: Report sections, in the order the report shows them.
SECTIONS = {
    "design": "Design and alias structure",
    "experiment": "Designed experiment results",
    "learning": "Learning curves and test paths",
    "analysis": "Regression analysis",
    "validation": "Predictions and validation",
    "robust": "Robust statistics (beyond the thesis)",
    "cost": "Sensor cost (beyond the thesis)",
    "budget": "How the answer moves with training",
    "deployment": "Path following",
    "cpg": "Central pattern generator and environment",
}

BLUE, RED, GREEN, ORANGE, GREY = "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#7f7f7f"

plt.rcParams.update(
    {
        "figure.dpi": 100,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "axes.spines.top": False,
        "axes.spines.right": False,
        "svg.fonttype": "none",  # text stays text: smaller SVGs, searchable
        "legend.fontsize": 8,
        "axes.titlesize": 11,
    }
)


# ----------------------------------------------------------------------------------------------------
# Figure plumbing
# ----------------------------------------------------------------------------------------------------


@dataclass
class Drawn:
    """One drawn figure: the matplotlib figure, its title and a caption for a reader."""

    fig: Any
    title: str
    caption: str


@dataclass(frozen=True)
class Figure:
    """A registered figure: manifest id, report section, thesis reference, the function that draws it and
    the arguments it is drawn with, the results files it needs (paths in :mod:`hexpipe.results`) and an
    optional further check that returns why the results cannot support it (or None)."""

    id: str
    section: str
    thesis: str
    draw: Callable[..., Drawn]
    args: tuple = ()
    needs: tuple[str, ...] = ()
    check: Callable[["Results"], str | None] | None = None


@dataclass(frozen=True)
class Variants:
    """Figures made per row of the results (one residual plot per analysis stage): ``expand(res)`` yields
    ``(id, thesis, args, reason)`` with ``reason`` None when the figure can be drawn."""

    section: str
    draw: Callable[..., Drawn]
    needs: tuple[str, ...]
    expand: Callable[["Results"], list[tuple[str, str, tuple, str | None]]]


#: Every figure of the study, in registration order; :func:`figure` adds to it, :func:`plan` reads it.
REGISTRY: list[Figure | Variants] = []


def figure(
    id: str,
    section: str,
    thesis: str,
    *,
    args: tuple = (),
    needs: tuple[str, ...] = (),
    check: Callable[["Results"], str | None] | None = None,
):
    """Register the decorated ``fig_*`` function as figure ``id`` of report ``section``. Stacked decorators
    register one figure each (drawn with different ``args``), in the order they are written."""
    if section not in SECTIONS:
        raise ValueError(f"figure {id}: unknown section {section!r} (one of {sorted(SECTIONS)})")

    def register(fn: Callable[..., Drawn]) -> Callable[..., Drawn]:
        if any(f.id == id for f in REGISTRY if isinstance(f, Figure)):
            raise ValueError(f"figure {id} is registered twice")
        entry = Figure(id, section, thesis, fn, tuple(args), tuple(needs), check)
        # stacked decorators apply bottom-up: put this one before the function's entries made already
        first = next((i for i, f in enumerate(REGISTRY) if f.draw is fn), len(REGISTRY))
        REGISTRY.insert(first, entry)
        return fn

    return register


def figure_variants(section: str, *, needs: tuple[str, ...], expand):
    """Register the decorated function as a family of figures, one per item ``expand(res)`` yields."""

    def register(fn):
        REGISTRY.append(Variants(section, fn, tuple(needs), expand))
        return fn

    return register


def needs_successes(res: "Results") -> str | None:
    return None if res.successes() is not None else "no test-path successes in cells.parquet"


def needs_transformation(res: "Results") -> str | None:
    has = (res.root / L.analysis_table("scale_search")).is_file()
    return None if has and len(res.analysis("scale_search")) else "no transformation (transform: none)"


def needs_follow(scenario: str):
    def check(res: "Results") -> str | None:
        ok = (res.table(L.FOLLOW_PATHS)["scenario"] == scenario).any()
        return None if ok else "no follow/follow.parquet for this scenario"

    return check
