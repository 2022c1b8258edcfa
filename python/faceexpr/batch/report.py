"""The HTML report of a study build: figure 3, per-subject curves, the statistics, the QC table.

One self-contained file (the figures are PNG embedded as base64; no script, no external file),
written atomically. The figures need matplotlib (a dependency of faceexpr); without it the report says
so and keeps the tables.
"""

from __future__ import annotations

import base64
import html
import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._atomic import write_atomic
from ..landmarks import SCHEME
from .qc import QC_COLUMNS

if TYPE_CHECKING:
    from ..template import ExpressionTemplate

__all__ = ["write_report", "report_html"]

_STYLE = """
body { font-family: sans-serif; margin: 2em; max-width: 80em; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #eee; } td.t { text-align: left; }
tr.failed td { background: #fde2e2; }
img { max-width: 100%; }
"""


def _png(fig: Any) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _figures(tpl: ExpressionTemplate) -> list[tuple[str, str]]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    from ..figure3 import plot_template, point_order

    figs = [
        ("Figure 3: change of (a, b, c) per feature point", _png(plot_template(tpl))),
        ("Figure 3 in millimetres (outward, up, forward)", _png(plot_template(tpl, units="mm"))),
    ]
    if tpl.mm is not None:
        order, _ = point_order()
        mag = np.linalg.norm(tpl.mm.subject_deltas, axis=-1)[:, order]  # (S, 42)
        fig, ax = plt.subplots(figsize=(11, 4), layout="constrained")
        x = np.arange(mag.shape[1])
        for s, row in zip(tpl.subjects, mag):
            ax.plot(x, row, marker=".", lw=1, label=str(s))
        ax.plot(
            x, np.linalg.norm(tpl.mm.delta, axis=-1)[order], color="k", lw=2.5, label="standard"
        )
        ax.set_xticks(x, [SCHEME.codes[i] for i in order], rotation=90, fontsize=7)
        ax.set_ylabel("displacement (mm)")
        ax.set_title(f"{tpl.expression}: per-subject displacement of each point")
        if len(tpl.subjects) <= 20:
            ax.legend(fontsize=7, ncols=4)
        figs.append(("Per-subject curves", _png(fig)))
    return figs


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.3f}"
    return html.escape(str(v))


def _qc_table(qc: Sequence[dict[str, Any]]) -> str:
    head = "".join(f"<th>{c}</th>" for c in QC_COLUMNS)
    body = []
    for r in qc:
        cls = ' class="failed"' if r.get("status") != "ok" else ""
        tds = "".join(
            f'<td class="t">{_cell(r.get(c))}</td>'
            if c in ("path", "reason", "warnings", "missing_codes")
            else f"<td>{_cell(r.get(c))}</td>"
            for c in QC_COLUMNS
        )
        body.append(f"<tr{cls}>{tds}</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _stats_table(tpl: ExpressionTemplate) -> str:
    if tpl.mm is None:
        return "<p>The template has no millimetre statistics.</p>"
    m = tpl.mm
    axes = m.axes
    head = (
        "<tr><th>code</th>"
        + "".join(f"<th>delta {a}</th>" for a in axes)
        + "".join(f"<th>SD within {a}</th>" for a in axes)
        + "".join(f"<th>SD between {a}</th>" for a in axes)
        + "".join(f"<th>ICC {a}</th>" for a in axes)
        + "<th>consistency</th></tr>"
    )
    rows = []
    cons = tpl.consistency if tpl.consistency is not None else np.full(len(SCHEME), np.nan)
    for i, code in enumerate(SCHEME.codes):
        vals = [*m.delta[i], *m.sd_within[i], *m.sd_between[i], *m.reliability[i], cons[i]]
        rows.append(
            f'<tr><td class="t">{code}</td>'
            + "".join(f"<td>{_cell(float(v))}</td>" for v in vals)
            + "</tr>"
        )
    return f"<table>{head}{''.join(rows)}</table>"


def report_html(tpl: ExpressionTemplate, qc: Sequence[dict[str, Any]], *, title: str = "") -> str:
    """The report as HTML text (see :func:`write_report`)."""
    ok = sum(r.get("status") == "ok" for r in qc)
    failed = len(qc) - ok
    secs = [float(r["seconds"]) for r in qc if r.get("seconds") is not None]
    title = title or f"faceexpr study: {tpl.expression}"
    parts = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>",
        f"<p>{len(qc)} scans in the table: {ok} used, {failed} left out. {len(tpl.subjects)} "
        f"subjects; frame {html.escape(tpl.frame)}, reference {html.escape(tpl.reference)}, "
        f"centre {html.escape(tpl.center)}. Mean time per scan {np.mean(secs) if secs else float('nan'):.2f} s "
        f"(read and landmarks, in the worker). Head size {_cell(tpl.head_size_mm)} mm.</p>",
    ]
    figs = _figures(tpl)
    if not figs:
        parts.append("<p>No figures: matplotlib is not installed (pip install matplotlib).</p>")
    for caption, src in figs:
        parts.append(
            f"<h2>{html.escape(caption)}</h2><img alt='{html.escape(caption)}' src='{src}'>"
        )
    parts.append("<h2>Statistics (mm along left, up, forward)</h2>")
    parts.append(
        "<p>delta: the standard displacement; SD within: trial to trial; SD between: between "
        "subjects (variance component); ICC(1,1); consistency: 1 when every subject moves the "
        "point the same way (see faceexpr.template).</p>"
    )
    parts.append(_stats_table(tpl))
    parts.append("<h2>Quality control (one row per scan)</h2>")
    parts.append(_qc_table(qc))
    parts.append("</body></html>\n")
    return "\n".join(parts)


def write_report(
    path: str | os.PathLike[str],
    template: ExpressionTemplate,
    qc: Sequence[dict[str, Any]],
    *,
    title: str = "",
) -> Path:
    """Write the HTML report of a study build atomically.

    Parameters
    ----------
    path : path
        The ``.html`` file.
    template : ExpressionTemplate
        The template built from the study (figure 3, per-subject curves, statistics).
    qc : sequence of dict
        The QC rows (:attr:`faceexpr.batch.StudyBuild.qc`).
    title : str, optional
    """
    return write_atomic(Path(path), report_html(template, qc, title=title).encode("utf-8"))
