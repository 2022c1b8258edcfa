"""faceexpr: measure facial expressions on cylindrical 3-D head scans and put them on other scans.

Implements (and extends) Tatsuno, Yokoya & Takemura (NAIST, 1995), "Analysis of Face Range Image
and Its Application to Facial Expression Animation".

The public API, by pipeline stage (the map of the code is ``docs/architecture.md``, the contracts
are in ``docs/spec/``):

1. **Scan files**: :func:`read_scan`, :func:`write_scan` (Cyberware Echo with its SGI colour file,
   OpenEXR, range PNG; atomic writes), :func:`read_texture`, :func:`write_texture`,
   :func:`detect_format`, :func:`cartesian_points`; :class:`FormatError` for broken files.
2. **The scan model**: :class:`CylGrid`, :class:`Scan` (range in mm with NaN voids, uint8
   texture, points, normals, sampling), :class:`Mesh`.
3. **Geometry**: ``Scan.to_mesh``, :func:`scan_from_mesh` (any head mesh to a scan),
   :func:`read_mesh` / :func:`write_mesh` (PLY, OBJ, GLB).
4. **Data sets**: :mod:`faceexpr.datasets` (Fran, the ICT Face Model, a built-in synthetic head).
5. **Landmarks**: :data:`SCHEME` (the 42 points), :class:`Landmarks`, :func:`lookup`;
   :mod:`faceexpr.facemesh` (MediaPipe FaceMesh to the scheme, earlobe and nose-tip rules) and
   :func:`detect_landmarks` (the 42 points found automatically, :mod:`faceexpr.detect`).
6. **Head frame**: :class:`HeadFrame` (the paper's A, B, C and the parameters (a, b, c)).
7. **Studies and templates**: :class:`Study`, :func:`build_template`,
   :class:`ExpressionTemplate`; :mod:`faceexpr.simulate` (a simulated cohort);
   :mod:`faceexpr.templates` (the built-in smile, six basic expressions and single AUs).
8. **The feature-line morph**: :mod:`faceexpr.morph` (``field``, ``warp``, ``morph``, ``blend``).
9. **Synthesis**: :func:`apply_expression`, :func:`animate` (:mod:`faceexpr.synthesis`: the 3-D
   feature-line method by default, the paper's 2-D one as ``method="paper"``).
10. **Render and export**: :mod:`faceexpr.render` (:func:`render_orbit`, :func:`render_sequence`,
    :func:`side_by_side`), :mod:`faceexpr.exchange` (:func:`write_glb` with morph targets,
    :func:`write_mesh_sequence`, :func:`write_png`, :func:`write_gif`, :func:`write_mp4`).

:func:`show_config` prints this build's configuration (version, CPU, the SIMD path of each native
kernel, threads, optional dependencies; :mod:`faceexpr.config`; ``FACEEXPR_SIMD`` forces a path).

The ``faceexpr`` command (:mod:`faceexpr.cli`) runs these from a shell.
"""

# --- datasets, landmarks, head frame, studies ---
# --- morph ---
# --- synthesis ---
# --- render / export ---
from . import (
    batch,  # studies and batches at scale: tables of scan files, apply_batch, Dask
    datasets,
    exchange,
    export,
    facemesh,  # MediaPipe FaceMesh -> 42-point scheme, earlobe/nose-tip rules
    morph,
    render,
    simulate,
    synthesis,
    templates,
)
from ._core import FormatError, __version__
from ._deprecated import forwarder
from .batch import apply_batch
from .config import show_config
from .detect import detect_landmarks

# --- files (exchange/: scans, meshes, glTF, media) ---
from .exchange import (
    cartesian_points,
    detect_format,
    read_mesh,
    read_scan,
    read_texture,
    write_gif,
    write_glb,
    write_mesh,
    write_mesh_sequence,
    write_mp4,
    write_png,
    write_scan,
    write_texture,
)
from .frame import HeadFrame
from .landmarks import SCHEME, Landmarks, lookup
from .mesh_to_scan import scan_from_mesh
from .render import render_orbit, render_sequence, side_by_side
from .scan import CylGrid, Mesh, Scan
from .study import Study
from .synthesis import animate, apply_expression
from .template import ExpressionTemplate, build_template

__all__ = [
    "__version__",
    "FormatError",
    "show_config",
    # scan model
    "CylGrid",
    "Scan",
    "Mesh",
    # files
    "exchange",
    "read_scan",
    "write_scan",
    "read_texture",
    "write_texture",
    "cartesian_points",
    "detect_format",
    # geometry
    "scan_from_mesh",
    "read_mesh",
    "write_mesh",
    # datasets, landmarks, head frame, studies
    "batch",
    "apply_batch",
    "datasets",
    "SCHEME",
    "Landmarks",
    "lookup",
    "HeadFrame",
    "Study",
    "ExpressionTemplate",
    "build_template",
    "facemesh",
    "detect_landmarks",
    # morph
    "morph",
    "simulate",
    "templates",
    # synthesis
    "synthesis",
    "apply_expression",
    "animate",
    # render / export
    "export",
    "render",
    "write_glb",
    "write_mesh_sequence",
    "write_png",
    "write_gif",
    "write_mp4",
    "render_orbit",
    "render_sequence",
    "side_by_side",
]

# Renamed names, kept for one release (each access warns).
_renamed = forwarder(
    __name__,
    {
        "save_gif": "faceexpr.exchange.media:write_gif",
        "save_mp4": "faceexpr.exchange.media:write_mp4",
    },
)


def __getattr__(name: str) -> object:
    # faceexpr.mediapipe was renamed faceexpr.facemesh: the old name imports the deprecated alias
    # module (which warns) only when asked for
    if name == "mediapipe":
        import importlib

        return importlib.import_module(".mediapipe", __name__)
    return _renamed(name)
