"""Automatic landmarks: a scan or head mesh in, the 42 feature points out (:func:`detect_landmarks`).

The procedure (issue 15):

1. **Find the face.** The head is rendered by the project's own renderer from up to 8 directions
   round its vertical axis (found from the geometry: the median centre of the horizontal sections,
   so a head off the scanner axis or a face across the seam makes no difference), on a 4x coarser
   copy of the scan, the direction where the head stands out most first; MediaPipe's BlazeFace
   detector scores each view and the search stops at a clear face (:data:`DETECT_SCORE`).
2. **Frontal view, refined.** MediaPipe FaceMesh (468 points) runs on a 192 x 192 render (drawn at
   2x and averaged) centred on the previous pass's points and framed 1.5 x their extent, as
   MediaPipe's tracker re-crops; the camera stays horizontal, turns to face the face (from
   FaceMesh's own depths for a big turn, from the surface points of mirror pairs for the last
   degrees) and rolls with the eye line. Passes stop when the view no longer moves. These passes
   and the frontal one render a 2x coarser copy of the scan (with the full texture): at 1.2 mm
   per model pixel it looks the same. Untextured scans render grey with a head light.
3. **Back onto the surface exactly.** Each 2-D point becomes a camera ray; a triangle buffer of
   the *full-resolution* mesh, rendered for the triangles round the points only, names the
   triangles near each point's pixel and an exact ray-triangle intersection (with the triangles
   sharing a vertex with them, for slivers between pixel centres) gives the 3-D surface point;
   its scan ``(col, row)`` comes from :meth:`faceexpr.Scan.locate`. A ray that passed an edge
   (under the chin) and hit something well behind FaceMesh's own 3-D estimate of the point takes
   the surface sample nearest that estimate (flagged); one that hits nothing stays missing.
4. **The scheme.** MediaPipe vertices for the points that have one (:mod:`faceexpr.facemesh`); the
   nose tip as the surface point most prominent along the view near MediaPipe's vertex 4; the
   earlobes by :func:`faceexpr.facemesh.earlobe_from_range` (MediaPipe has no ear points), on the
   samples about the head's own vertical axis, looking past the void an off-axis scanner leaves
   behind the ear's rim; the stomion from the mean
   of the inner-lip midpoints 13 and 14; the menton on the chin's lower contour (the profile's
   tangent at 135 degrees below the pogonion, :func:`.rules._menton`). Then a **fitted offset** per
   point (see :func:`detect_landmarks`'s ``rule``; fitted on ICT tuning identities only) and the
   nearest surface sample to the moved point.
5. **Quality control.** The FaceMesh presence score of the frontal pass is ``meta["face_score"]``;
   below :data:`NO_FACE_SCORE` there is no face and a :class:`ValueError` says so with the score;
   below :data:`WARN_FACE_SCORE`, with a face turned more than :data:`MAX_TURN_DEG` from the final
   view or from the scanner's ray through it (a head turned in place: :func:`.qc.scanner_turn_deg`),
   or with a reference point missing, a :class:`DetectionWarning`. :func:`qc_picture` draws
   the codes on the frontal render and on the unrolled texture.

The runtime is LiteRT (``ai-edge-litert``, the extra ``faceexpr[landmarks]``); the model files come
from :func:`faceexpr.datasets.mediapipe_model` (local data folder first, else a checked download).

The package's modules: :mod:`.api` (the entry point), :mod:`.aim` (face search and the aiming
passes), :mod:`.views` (cameras, renders, rays), :mod:`.facemesh_runtime` (the MediaPipe models
through LiteRT), :mod:`.surface_hits` (exact back-projection), :mod:`.rules` (nose tip, earlobes,
fitted offsets), :mod:`.assemble` (the 42 points with their sources), :mod:`.qc` (levels, warning,
QC picture).
"""

from .aim import DETECT_SCORE
from .api import detect_landmarks

# private names the benchmarks and tests reach through the package
from .facemesh_runtime import _facemesh as _facemesh
from .facemesh_runtime import _model as _model
from .qc import MAX_TURN_DEG, NO_FACE_SCORE, WARN_FACE_SCORE, DetectionWarning, qc_picture

__all__ = [
    "DETECT_SCORE",
    "DetectionWarning",
    "MAX_TURN_DEG",
    "NO_FACE_SCORE",
    "WARN_FACE_SCORE",
    "detect_landmarks",
    "qc_picture",
]
