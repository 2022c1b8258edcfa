"""Built-in expression templates, measured by the project's own pipeline on a simulated ICT cohort.

``load("smile")`` returns an :class:`faceexpr.ExpressionTemplate`; :func:`names` lists them: the
smile (AU6 + AU12), the six basic expressions (happiness, sadness, surprise, fear, anger, disgust;
AU combinations of ``docs/spec/validation.md``) and the single AUs they use (AU1, AU2, AU4, AU5, AU6,
AU7, AU9, AU12, AU15, AU16, AU20, AU24, AU26). AU23 (lip tightener) has no ICT shape and is not
built in (until issue 14 it was mouthPress_L+R, which is AU24); anger is the EMFACS variant
AU4 + AU5 + AU7 + AU24.

Each JSON file is a template in the format of :mod:`faceexpr.template` (numbers rounded to 6 decimals)
whose ``provenance`` records the command that made it (``scripts/make_templates.py``), the seed, the
cohort design, every simulation setting, the ICT Face Model commit and the calibration weight.
``reference_head.json`` holds the 42 landmarks of the mean ICT head (derived from the MIT-licensed
ICT Face Model, credit USC ICT), the head the templates are calibrated on: at intensity 1 the smile
moves its mouth corners by the published posed-smile 9.28 mm.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

from ..landmarks import Landmarks
from ..template import ExpressionTemplate

__all__ = ["load", "names", "reference_head"]


def _files() -> dict[str, str]:
    """{name: file name} of the shipped templates (every ``*.json`` but the reference head)."""
    root = resources.files(__name__)
    out = {}
    for f in root.iterdir():
        if f.name.endswith(".json") and f.name != "reference_head.json":
            out[f.name[: -len(".json")]] = f.name
    return out


def _order(name: str) -> tuple[int, int, str]:
    basic = ("smile", "happiness", "sadness", "surprise", "fear", "anger", "disgust")
    if name in basic:
        return (0, basic.index(name), name)
    return (1, int(name[2:]) if name[2:].isdigit() else 0, name)


def names() -> list[str]:
    """Names of the built-in templates: the smile, the six basic expressions, then the single AUs in order."""
    return sorted(_files(), key=_order)


def load(name: str) -> ExpressionTemplate:
    """A built-in template by name (``"smile"``, ``"anger"``, ``"AU12"``; case-insensitive).

    Returns
    -------
    ExpressionTemplate
        A fresh object (changing it does not change later loads).

    Raises
    ------
    TypeError
        ``name`` is not a str.
    ValueError
        Unknown name (the message lists the known ones).
    """
    if not isinstance(name, str):
        raise TypeError(f"template name must be a str, got {type(name).__name__}")
    files = _files()
    match = {k.lower(): k for k in files}.get(name.strip().lower())
    if match is None:
        raise ValueError(f"no built-in template {name!r}; known: {', '.join(names())}")
    text = resources.files(__name__).joinpath(files[match]).read_text(encoding="utf-8")
    try:
        return ExpressionTemplate.from_json(json.loads(text))
    except ValueError as e:
        raise ValueError(f"built-in template {match!r}: {e}") from None


def reference_head() -> Landmarks:
    """The 42 landmarks (mm, ICT axes) of the mean ICT head the built-in templates were calibrated on."""
    obj: Any = json.loads(
        resources.files(__name__).joinpath("reference_head.json").read_text(encoding="utf-8")
    )
    lm = Landmarks.from_json(obj)
    if not lm.has_xyz.all():
        raise ValueError("reference_head.json: not all 42 points have xyz")
    return lm


def _round(obj: Any, digits: int = 6) -> Any:
    """Round floats in a JSON-able object (keeps the shipped files small)."""
    if isinstance(obj, float):
        return round(obj, digits)
    if isinstance(obj, list):
        return [_round(v, digits) for v in obj]
    if isinstance(obj, dict):
        return {k: _round(v, digits) for k, v in obj.items()}
    return obj


def dumps(template: ExpressionTemplate) -> str:
    """Compact JSON text of a template as the built-ins are stored (6 decimals, no indentation)."""
    return json.dumps(_round(template.to_json()), separators=(",", ":"))
