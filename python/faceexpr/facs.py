"""FACS action units and the expression recipes, mapped to the ICT Face Model's shapes.

All the AU tables in one place: :data:`AU_TO_ICT` (AU -> ICT shapes, used by
:meth:`faceexpr.datasets.FaceModel.au_weights`), :data:`AU_EXTRA` (stand-ins for AUs the ICT basis
has no shape for), :data:`FACS_LETTER` (intensity letters) and :data:`EXPRESSIONS` (the recipes
the simulated study and the shipped templates are built from). :func:`parse_au` reads a code.
"""

from __future__ import annotations

__all__ = ["AU_EXTRA", "AU_TO_ICT", "EXPRESSIONS", "FACS_LETTER", "SINGLE_AUS", "parse_au"]

#: FACS AU -> ICT shapes, as (left-side shapes, right-side shapes, weight). Unpaired shapes are in both halves.
AU_TO_ICT: dict[str, tuple[tuple[str, ...], tuple[str, ...], float]] = {
    "AU1": (("browInnerUp_L",), ("browInnerUp_R",), 1.0),
    "AU2": (("browOuterUp_L",), ("browOuterUp_R",), 1.0),
    "AU4": (("browDown_L",), ("browDown_R",), 1.0),
    "AU5": (("eyeWide_L",), ("eyeWide_R",), 1.0),
    "AU6": (("cheekSquint_L",), ("cheekSquint_R",), 1.0),
    "AU7": (("eyeSquint_L",), ("eyeSquint_R",), 1.0),
    "AU9": (("noseSneer_L",), ("noseSneer_R",), 1.0),
    "AU10": (("mouthShrugUpper",), ("mouthShrugUpper",), 1.0),
    "AU12": (("mouthSmile_L",), ("mouthSmile_R",), 1.0),
    "AU15": (("mouthFrown_L",), ("mouthFrown_R",), 1.0),
    "AU16": (("mouthLowerDown_L",), ("mouthLowerDown_R",), 1.0),
    "AU17": (("mouthShrugLower",), ("mouthShrugLower",), 1.0),
    "AU20": (("mouthStretch_L",), ("mouthStretch_R",), 1.0),
    "AU24": (("mouthPress_L",), ("mouthPress_R",), 1.0),
    "AU26": (("jawOpen",), ("jawOpen",), 0.5),  # partial jaw drop
    "AU27": (("jawOpen",), ("jawOpen",), 1.0),  # full mouth stretch
}

#: FACS intensity letters A (trace) .. E (maximum) as fractions of the maximum.
FACS_LETTER = {"A": 0.2, "B": 0.4, "C": 0.6, "D": 0.8, "E": 1.0}

#: Stand-ins for AUs the ICT (ARKit) basis has no shape for. Empty since issue 14: the lip tightener
#: AU23 used to be stood in for by mouthPress_L+R, which is the lip *pressor* AU24 (a different
#: action), so AU23 is dropped; anger uses the EMFACS anger variant 4+5+7+24 instead of 4+5+7+23
#: (Friesen & Ekman 1983 list both). Kept (empty) for callers that read it.
AU_EXTRA: dict[str, tuple[tuple[str, ...], tuple[str, ...], float]] = {}

#: The single AUs that are expressions of their own (each has a built-in template).
SINGLE_AUS: tuple[str, ...] = (
    "AU1",
    "AU2",
    "AU4",
    "AU5",
    "AU6",
    "AU7",
    "AU9",
    "AU12",
    "AU15",
    "AU16",
    "AU20",
    "AU24",
    "AU26",
)

#: Expression recipes, FACS AU codes (letters are intensities). Single AUs are expressions too.
#: The order is the built-in templates' order: the smile, the six basic expressions, the AUs.
EXPRESSIONS: dict[str, tuple[str, ...]] = {
    "smile": ("AU6", "AU12"),
    "happiness": ("AU6", "AU12"),
    "sadness": ("AU1", "AU4", "AU15"),
    "surprise": ("AU1", "AU2", "AU5B", "AU26"),
    "fear": ("AU1", "AU2", "AU4", "AU5", "AU7", "AU20", "AU26"),
    "anger": ("AU4", "AU5", "AU7", "AU24"),  # EMFACS variant; AU23 has no ICT shape
    "disgust": ("AU9", "AU15", "AU16"),
    **{au: (au,) for au in SINGLE_AUS},
}


def parse_au(code: str) -> tuple[str, float]:
    """``"AU5B"`` -> (``"AU5"``, 0.4); ``"AU12"`` -> (``"AU12"``, 1.0)."""
    c = code.strip().upper()
    letter = c[-1] if c[-1] in FACS_LETTER and not c[-1].isdigit() else ""
    base = c[:-1] if letter else c
    if not base.startswith("AU") or not base[2:].isdigit():
        raise ValueError(f"not a FACS action unit code: {code!r} (write e.g. 'AU12' or 'AU5B')")
    return base, FACS_LETTER[letter] if letter else 1.0
