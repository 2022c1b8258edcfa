"""ICT heads as a cylindrical scanner sees them, with their true 42 points (the model's own vertices).

Shared by ``fit_detect_rule.py`` (tuning identities, seeds 3000-3009) and ``bench_landmarks.py``
(held-out identities, seeds 1000-1004). Identities are drawn as in ``synthesis_fidelity.py``:
``np.random.default_rng([seed, 0])`` standard-normal identity weights; the templates' cohort is
seeds 0.., so neither set overlaps it. Poses: the head turned about the vertical through the
simulated scanner's axis, shifted off that axis, or turned 180 degrees so the face is across the
grid's seam (theta = 0).
"""

from __future__ import annotations

import math

import numpy as np
from faceexpr import simulate
from faceexpr.landmarks import SCHEME
from faceexpr.raster import scan_from_mesh

try:  # the capped ICT skin moved from simulate to its own module on main (faceexpr.ict_caps)
    from faceexpr.ict_caps import CappedSkin as _Capped
except ImportError:  # pragma: no cover - the older layout
    _Capped = simulate._CappedMesh

#: The tuning identities: the only ones any rule of faceexpr.detect is fitted on.
TUNING_SEEDS = tuple(range(3000, 3010))
#: The reported held-out identities.
HELD_OUT_SEEDS = tuple(range(1000, 1005))

#: name -> (yaw degrees about the vertical, shift of the head off the scanner axis in x mm)
POSES = {
    "frontal": (0.0, 0.0),
    "30 mm off axis": (0.0, 30.0),
    "turned +20 deg": (20.0, 0.0),
    "turned -20 deg": (-20.0, 0.0),
    "face across the seam": (180.0, 0.0),
}


def identity(model, seed: int) -> np.ndarray:
    """The neutral head (V, 3) mm of identity ``seed``."""
    rs = np.random.default_rng([seed, 0])
    return model.neutral.astype(np.float64) + np.tensordot(
        rs.standard_normal(len(model.identity_names)), model.identity_deltas, axes=1
    )


def smile_vertices(model, head: np.ndarray) -> np.ndarray:
    """The same head with the model's own smile (AU6 + AU12 at the simulator's weights)."""
    left, right = simulate.expression_weights(model, "smile")
    w = {k: left.get(k, 0.0) + right.get(k, 0.0) for k in set(left) | set(right)}
    names = model.expression_names
    return head + sum(v * model.expression_deltas[names.index(k)] for k, v in w.items())


def _placement(pose: str):
    """The pose's placement of a head in the world (turned about the scanner axis, shifted along
    x) and the scanner axis' point at y = 0 (subtract it for the scans' frame)."""
    yaw, shift = POSES[pose]
    ax = np.array(simulate.DEFAULT_AXIS, dtype=np.float64)
    a = math.radians(yaw)
    R = np.array(
        [[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]]
    )
    centre = np.array([ax[0], 0.0, ax[1]])

    def place(v: np.ndarray) -> np.ndarray:
        return (v - centre) @ R.T + centre + np.array([shift, 0.0, 0.0])

    return place, centre


def posed_scans(model, seed: int, pose: str, *, smile: bool = False):
    """(neutral scan, true 42 points in the scan's frame (42, 3) mm, smiling scan or None)."""
    head = identity(model, seed)
    place, centre = _placement(pose)
    capped = _Capped(model.triangles, head)
    g = simulate.default_grid()
    axis = (float(centre[0]), float(centre[2]))
    neutral = scan_from_mesh(capped.mesh(place(head)), g, axis=axis)
    truth = place(head)[SCHEME.ict_vertex] - centre
    expr = None
    if smile:
        expr = scan_from_mesh(capped.mesh(place(smile_vertices(model, head))), g, axis=axis)
    return neutral, truth, expr


def posed_smile_mesh(model, seed: int, pose: str):
    """The true smiling surface of :func:`posed_scans`' head, in its scans' frame (mm): the
    capped skin's mesh, for 3-D point-to-surface distances."""
    head = identity(model, seed)
    place, centre = _placement(pose)
    return _Capped(model.triangles, head).mesh(place(smile_vertices(model, head)) - centre)


def turned_in_place(model, seed: int, yaw: float):
    """(neutral scan, true 42 points (42, 3) mm): the head turned ``yaw`` degrees about the vertical
    through its own nasion (a neck twist in the scanner), so the scanner sees the face obliquely;
    unlike the poses above, whose turn about the scanner axis only moves the face round the grid."""
    head = identity(model, seed)
    ax = np.array(simulate.DEFAULT_AXIS, dtype=np.float64)
    centre = np.array([ax[0], 0.0, ax[1]])
    pivot = head[SCHEME.ict_vertex[SCHEME.index("n")]].copy()
    pivot[1] = 0.0
    a = math.radians(yaw)
    R = np.array(
        [[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]]
    )
    v = (head - pivot) @ R.T + pivot
    capped = _Capped(model.triangles, head)
    g = simulate.default_grid()
    scan = scan_from_mesh(capped.mesh(v), g, axis=(float(ax[0]), float(ax[1])))
    return scan, v[SCHEME.ict_vertex] - centre
