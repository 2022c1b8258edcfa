"""Capping the ICT skin's openings, so that a simulated scanner sees a closed face.

The ICT Face Model skin (:func:`faceexpr.datasets.ict_facekit`) has holes at the eyes and the
mouth and a cut at the neck. :func:`hole_loops` finds the boundary loops of any triangle mesh;
:class:`CappedSkin` closes every loop but the neck with a flat fan, the stand-ins for the
eyeballs and teeth that a scanner would see (used by :mod:`faceexpr.simulate`).
"""

from __future__ import annotations

import numpy as np

from .scan import Mesh

__all__ = ["CappedSkin", "hole_loops"]


def hole_loops(triangles: np.ndarray) -> list[np.ndarray]:
    """Boundary loops of a triangle mesh, each an ordered (n,) int64 array of vertex indices, longest first."""
    t = np.asarray(triangles, dtype=np.int64)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    _, inv, cnt = np.unique(np.sort(e, axis=1), axis=0, return_inverse=True, return_counts=True)
    nxt: dict[int, int] = {int(a): int(b) for a, b in e[cnt[inv.ravel()] == 1]}
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, cur = [start], nxt[start]
        seen.add(start)
        while cur != start and cur not in seen and cur in nxt:
            loop.append(cur)
            seen.add(cur)
            cur = nxt[cur]
        loops.append(np.array(loop, dtype=np.int64))
    return sorted(loops, key=len, reverse=True)


class CappedSkin:
    """The ICT skin with its eye and mouth openings capped by flat fans (stand-ins for eyeballs and teeth).

    The skin mesh has holes where the eyes and the mouth are; a scanner sees a surface there (the
    eyeball, the teeth), and without one a marker at an eye corner would fall on a void. Every
    boundary loop but the lowest (the cut at the neck) gets a fan to its centroid.
    """

    def __init__(self, triangles: np.ndarray, vertices: np.ndarray) -> None:
        loops = hole_loops(triangles)
        neck = int(np.argmin([vertices[loop, 1].mean() for loop in loops]))
        self.loops = [loop for k, loop in enumerate(loops) if k != neck]
        fans = [np.asarray(triangles, dtype=np.int64)]
        for k, loop in enumerate(self.loops):
            c = len(vertices) + k
            fans.append(np.stack([loop, np.roll(loop, -1), np.full(len(loop), c)], axis=1))
        self.triangles = np.concatenate(fans).astype(np.int32)

    def mesh(self, vertices: np.ndarray) -> Mesh:
        """The capped skin at ``vertices`` ``(V, 3)`` (mm): each cap's centre is its loop's centroid."""
        centres = [vertices[loop].mean(axis=0) for loop in self.loops]
        v = np.concatenate([vertices, np.array(centres).reshape(-1, 3)]).astype(np.float32)
        return Mesh(v, self.triangles)
