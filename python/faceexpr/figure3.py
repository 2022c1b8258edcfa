"""The paper's figure 3 for a template, made readable.

Tatsuno et al. plot the change of a, b and c per feature point, one thin line per subject and the
standard value thick. Read that way the 42 points of faceexpr are hard to follow, and ``a`` and
``b`` are hard to compare (the 20-degree angle between A and B makes them trade off, head-frame.md
section 4). :func:`plot_template` therefore:

* plots the paper's parameters by default, or with ``units="mm"`` the **displacement in mm**
  along the anatomical axes, one unit on every panel and directions that read the same on every
  head (the lateral panel shows "outward": the right side's sign flipped, so a symmetric
  expression draws a pair as equal values instead of a zigzag);
* groups the points by face region (eyes and brows, nose, cheek muscles, mouth and chin), with
  light bands, the region's name on top and the point codes below; right and left points of a pair
  sit side by side;
* draws the subjects thin and pale, the standard value thick with its 95 % interval as a band,
  hollow markers where that interval includes 0, and a zero line.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .landmarks import SCHEME

if TYPE_CHECKING:
    from .template import ExpressionTemplate

__all__ = ["plot_template", "point_order"]

# Face regions in display order; each lists codes (R before L of a pair)
_REGIONS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("ears, eyes, brows", ("obi", "en", "ex", "pi", "sci")),
    ("nose", ("n", "prn", "sn", "al")),
    ("cheek muscles", ("ZM1", "ZM2", "ZM3", "LAO1", "LAO2", "MOD", "BUC1", "BUC2")),
    ("mouth, chin", ("ch", "OOs", "OOi", "sto", "pg", "me")),
)


def _stem(code: str) -> str:
    return code.rsplit("_", 1)[0] if code.endswith(("_R", "_L", "_m")) else code


def point_order() -> tuple[np.ndarray, list[tuple[str, int, int]]]:
    """Scheme indices in display order, and the regions as (name, first, last) positions.

    Returns
    -------
    order : ndarray (42,) int64
        Every scheme index once.
    regions : list of (str, int, int)
        Positions (0-based, inclusive) of each region in ``order``.
    """
    order: list[int] = []
    regions = []
    for name, stems in _REGIONS:
        start = len(order)
        for stem in stems:
            mine = [i for i, c in enumerate(SCHEME.codes) if _stem(c) == stem]
            side_key = {"R": 0, "mid": 1, "L": 2}
            order += sorted(mine, key=lambda i: side_key.get(SCHEME.sides[i], 1))
        regions.append((name, start, len(order) - 1))
    rest = [i for i in range(len(SCHEME)) if i not in order]
    if rest:  # a code outside the table (a future scheme): show it at the end
        regions.append(("other", len(order), len(order) + len(rest) - 1))
        order += rest
    return np.array(order, dtype=np.int64), regions


def plot_template(
    tpl: ExpressionTemplate,
    *,
    units: str = "abc",
    ax: Any = None,
    title: str | None = None,
    subjects: bool = True,
) -> Any:
    """The paper's figure 3: change per feature point, one thin line per subject, the standard thick.

    Parameters
    ----------
    tpl : ExpressionTemplate
    units : {"abc", "mm"}
        ``"abc"`` (default): the paper's parameters; ``"mm"``: displacement along (outward, up,
        forward) (the template's ``mm`` statistics, or, without them, its change mapped on the
        reference head).
    ax : sequence of 3 matplotlib Axes, optional
        Where to draw (default a new figure of 3 stacked panels).
    title : str, optional
    subjects : bool
        Draw the subjects' thin lines.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        Unknown ``units``, or ``ax`` not holding 3 axes.
    ImportError
        Without matplotlib (a dependency of faceexpr: ``pip install matplotlib``).
    """
    if units not in ("mm", "abc"):
        raise ValueError(f"units must be 'mm' or 'abc', got {units!r}")
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "ExpressionTemplate.plot needs matplotlib (a dependency of faceexpr): pip install matplotlib"
        ) from e
    if units == "mm":
        if tpl.mm is not None:
            delta, ci, subj = tpl.mm.delta, tpl.mm.ci95, tpl.mm.subject_deltas
        else:  # an old template: its change on the reference head, no subjects or interval
            delta = tpl.anatomical_delta()
            ci = np.full(delta.shape + (2,), np.nan)
            subj = np.zeros((0,) + delta.shape)
        # lateral as "outward" (the right side's sign flipped): a symmetric expression then draws
        # a pair as two equal values instead of a zigzag; midline points stay "toward the left"
        flip = np.where(np.array(SCHEME.sides) == "R", -1.0, 1.0)
        delta = delta.copy()
        delta[:, 0] *= flip
        ci = ci.copy()
        ci[:, 0] *= flip[:, None]
        ci[:, 0] = np.sort(ci[:, 0], axis=-1)
        subj = subj.copy()
        subj[:, :, 0] *= flip
        labels = ["outward (mm)", "up (mm)", "forward (mm)"]
    else:
        delta, ci, subj = tpl.delta, tpl.ci95, tpl.subject_deltas
        labels = [f"change of {a}" for a in "abc"]
    if ax is None:
        fig, axes = plt.subplots(3, 1, figsize=(12, 8), sharex=True)
    else:
        axes = np.asarray(ax).ravel()
        if axes.size != 3:
            raise ValueError(f"ax must hold 3 axes, got {axes.size}")
        fig = axes[0].figure
    order, regions = point_order()
    x = np.arange(len(order))
    for k, axk in enumerate(axes):
        for r, (_, lo, hi) in enumerate(regions):
            if r % 2 == 0:
                axk.axvspan(lo - 0.5, hi + 0.5, color="0.93", lw=0, zorder=0)
        if subjects:
            for s in range(subj.shape[0]):
                axk.plot(x, subj[s, order, k], lw=0.6, color="0.6", alpha=0.7, zorder=1)
        axk.fill_between(
            x, ci[order, k, 0], ci[order, k, 1], color="C0", alpha=0.25, lw=0, zorder=2
        )
        axk.plot(x, delta[order, k], lw=2.2, color="C0", marker="o", ms=3.5, zorder=3)
        # points whose interval includes 0: hollow (not shown to move)
        ns = ~((ci[order, k, 0] > 0) | (ci[order, k, 1] < 0)) & np.isfinite(ci[order, k, 0])
        axk.plot(
            x[ns], delta[order, k][ns], ls="", marker="o", ms=5, mfc="white", mec="C0", zorder=4
        )
        axk.axhline(0.0, color="k", lw=0.6, zorder=1)
        axk.set_ylabel(labels[k])
        axk.grid(axis="y", color="0.85", lw=0.5)
        axk.set_xlim(-0.7, len(order) - 0.3)
    for name, lo, hi in regions:
        axes[0].text(
            (lo + hi) / 2,
            0.97,
            name,
            transform=axes[0].get_xaxis_transform(),
            ha="center",
            va="top",
            fontsize=8,
            color="0.35",
        )
    axes[-1].set_xticks(x)
    axes[-1].set_xticklabels([SCHEME.codes[i] for i in order], rotation=90, fontsize=8)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Line2D(
            [],
            [],
            color="C0",
            lw=2.2,
            marker="o",
            ms=3.5,
            label=f"{tpl.center} of {len(tpl.subjects)} subjects",
        ),
        Patch(color="C0", alpha=0.25, label="95 % interval"),
        Line2D([], [], ls="", marker="o", mfc="white", mec="C0", label="interval includes 0"),
    ]
    if subjects and subj.shape[0]:
        handles.insert(1, Line2D([], [], color="0.6", lw=0.6, label="one subject"))
    axes[0].legend(
        handles=handles,
        loc="upper left",
        fontsize=8,
        ncol=len(handles),
        bbox_to_anchor=(0.0, 1.16),
        frameon=False,
    )
    what = (
        "displacement along the head's anatomical axes"
        if units == "mm"
        else ("change of the head-frame parameters")
    )
    fig.suptitle(title or f"{tpl.expression}: {what} ({tpl.frame} frame)", y=0.995)
    fig.tight_layout()
    return fig
