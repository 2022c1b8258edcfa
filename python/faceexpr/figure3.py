"""The paper's figure 3 for a template: the change of a, b and c (or of the displacement in mm)
per feature point, one thin line per subject and the standard value thick."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .landmarks import SCHEME

if TYPE_CHECKING:
    from .template import ExpressionTemplate

__all__ = ["plot_template"]


def plot_template(tpl: ExpressionTemplate, *, ax: Any = None, title: str | None = None) -> Any:
    """The paper's figure 3: change of a, b and c per feature point; one thin line per subject,
    the standard value thick. Needs matplotlib (``pip install faceexpr[plot]``).

    Returns the matplotlib Figure.
    """
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "ExpressionTemplate.plot needs matplotlib: pip install 'faceexpr[plot]'"
        ) from e
    if ax is None:
        fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    else:
        axes = np.asarray(ax).ravel()
        if axes.size != 3:
            raise ValueError(f"ax must hold 3 axes (a, b, c), got {axes.size}")
        fig = axes[0].figure
    x = np.arange(1, len(SCHEME) + 1)
    for k, (axk, lab) in enumerate(zip(axes, "abc")):
        for s in range(tpl.subject_deltas.shape[0]):
            axk.plot(x, tpl.subject_deltas[s, :, k], lw=0.7, color="0.55")
        axk.fill_between(x, tpl.ci95[:, k, 0], tpl.ci95[:, k, 1], color="C0", alpha=0.15, lw=0)
        axk.plot(
            x,
            tpl.delta[:, k],
            lw=2.2,
            color="C0",
            label=f"{tpl.center} ({len(tpl.subjects)} subjects)",
        )
        axk.axhline(0.0, color="k", lw=0.5)
        axk.set_ylabel(f"change of {lab}")
    axes[-1].set_xticks(x)
    axes[-1].set_xticklabels(SCHEME.codes, rotation=90, fontsize=7)
    axes[-1].set_xlabel("feature point")
    axes[0].legend(loc="upper right", fontsize=8)
    fig.suptitle(
        title or f"{tpl.expression}: change of the head-frame parameters ({tpl.frame} frame)"
    )
    fig.tight_layout()
    return fig
