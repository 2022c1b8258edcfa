"""Public datasets: the Fran scan, the ICT Face Model, and a procedural head that needs no data.

Where files are found (first hit wins; see :func:`data_path`):

1. ``$FACEEXPR_DATA_DIR`` (same layout as the project's ``shared/data``: ``fran/fran_cut`` ...);
2. a sibling ``../shared/data`` of the current working directory, or of the package's source tree;
3. the user cache ``$FACEEXPR_CACHE_DIR`` or ``pooch.os_cache("faceexpr")``, filled on first use by
   downloading from the file's public origin and checking its sha256 (files with a known origin only).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import urllib.parse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .exchange.meshes import read_obj_arrays, read_obj_vertices
from .facs import AU_TO_ICT
from .scan import Mesh, Scan

__all__ = [
    "data_path",
    "fran",
    "mediapipe_model",
    "ict_facekit",
    "FaceModel",
    "AU_TO_ICT",
    "synthetic_head",
    "REGISTRY",
    "ICT_ORIGIN",
    "ICT_FILES",
]

_MP_ASSETS = "https://storage.googleapis.com/mediapipe-assets/"
_VTK_DATA = "https://github.com/pyvista/vtk-data/raw/fac96981e106e10fb39c3d97e72e88e3a2c5e2e6/"

#: Downloadable files: path relative to the data folder -> (origin URL, sha256).
REGISTRY: dict[str, tuple[str, str]] = {
    "fran/fran_cut": (
        _VTK_DATA + "fran_cut",
        "4147c1ffc18990360df0e4626132febb48437aaf67c6a52fccc5ec6037199aa4",
    ),
    "fran/fran_cut.ppm": (
        _VTK_DATA + "fran_cut.ppm",
        "c93926e632a7f731abe6f927f1e5575688527fe22e561057d86b5dd1a0d8d827",
    ),
    # MediaPipe's face models (Apache-2.0), the files inside the mediapipe 0.10.14 wheel; upstream
    # serves them from its assets bucket under the same names
    "mediapipe-models/face_detection_short_range.tflite": (
        _MP_ASSETS + "face_detection_short_range.tflite",
        "bbff11cebd1eb27a1e004cae0b0e63ec8c551cbf34a4451148b4908b8db3eca8",
    ),
    "mediapipe-models/face_landmark.tflite": (
        _MP_ASSETS + "face_landmark.tflite",
        "1055cb9d4a9ca8b8c688902a3a5194311138ba256bcc94e336d8373a5f30c814",
    ),
    "mediapipe-models/face_landmark_with_attention.tflite": (
        _MP_ASSETS + "face_landmark_with_attention.tflite",
        "e06a804e0144f9929eda782122916b35d60c697c3c9344013ca2bbe76a6ce2b4",
    ),
}

#: :func:`mediapipe_model` names -> data files.
MEDIAPIPE_MODELS: dict[str, str] = {
    "detector": "mediapipe-models/face_detection_short_range.tflite",
    "facemesh": "mediapipe-models/face_landmark.tflite",
    "facemesh_attention": "mediapipe-models/face_landmark_with_attention.tflite",
}

#: The ICT Face Model's public origin (commit-pinned) and the sha256 of the files
#: :func:`ict_facekit` fetches from it: the neutral mesh, the part/expression index and the four
#: shapes of the smile (AU6 + AU12), the same originals the project's shared data folder holds,
#: and the model's licence.
ICT_ORIGIN = "https://github.com/ICT-VGL/ICT-FaceKit/raw/da5f95a607f5e6b37755b38d3385d7f2853732e5/FaceXModel/"
ICT_FILES: dict[str, str] = {
    "generic_neutral_mesh.obj": "eedbc2576d8e5ea57f55255b8f98263213a1efb5431d8bfceed1d7aef10271f9",
    "vertex_indices.json": "4f9b35306299980dd46bee4a6b79bb95dfae1953693b74b35a64f7febfd081a5",
    "cheekSquint_L.obj": "572fe87f2e0cdd0a7ff868b9173d0ff08ee2bc73bf94c17b603f6e5d5b8fbe26",
    "cheekSquint_R.obj": "a9afa0aac432159e89eb54dbbb3139864b8cc1c4208c3c0e9c420d0d8050b99a",
    "mouthSmile_L.obj": "91794e73cef330f1c7d1f4541723544708536b39d5dd6ed35fd8f83f676b7af4",
    "mouthSmile_R.obj": "3fb3de3da9f8358edbb933a65ce6e44c25a2501f30dcb240daea725b68adac84",
    "LICENSE": "b20a78d8fc51657e14f3e00c8abb538d786ad00aa63210328c22565e583167e1",  # MIT, kept beside
}

_PACKAGE_ROOT = (
    Path(__file__).resolve().parents[2]
)  # the source tree: <repo>/python/faceexpr/datasets.py


def _local_dirs() -> list[Path]:
    """Candidate data folders, in search order (env, then sibling shared/data of cwd and source tree)."""
    out: list[Path] = []
    env = os.environ.get("FACEEXPR_DATA_DIR")
    if env:
        out.append(Path(env))
    for base in (Path.cwd(), _PACKAGE_ROOT):
        cand = base.parent / "shared" / "data"
        if cand not in out:
            out.append(cand)
    return out


def cache_dir() -> Path:
    """The download cache: ``$FACEEXPR_CACHE_DIR`` or ``pooch.os_cache("faceexpr")``."""
    env = os.environ.get("FACEEXPR_CACHE_DIR")
    if env:
        return Path(env)
    import pooch

    return Path(pooch.os_cache("faceexpr"))


def _file_url_downloader(url: str, output_file: Any, pooch_obj: Any) -> None:
    """A pooch downloader for ``file://`` URLs (local mirrors; the tests use it instead of the network)."""
    src = Path(urllib.parse.unquote(urllib.parse.urlparse(url).path))
    if hasattr(output_file, "write"):
        output_file.write(src.read_bytes())
    else:
        shutil.copyfile(src, output_file)


def _download(relpath: str, url: str, sha: str | None, target: Path) -> Path:
    """``url`` into ``target`` through pooch (kept when present and its sha256 matches), with a
    progress bar; ``sha=None`` checks nothing (files whose hash is not known here)."""
    import pooch

    downloader = _file_url_downloader if url.startswith("file://") else None
    try:
        got = pooch.retrieve(
            url,
            known_hash=None if sha is None else f"sha256:{sha}",
            fname=target.name,
            path=target.parent,
            downloader=downloader,
            progressbar=downloader is None,
        )
    except ValueError as e:
        raise ValueError(
            f"{relpath}: checksum check failed for the file from {url} (expected sha256 {sha}); "
            f"the download was discarded. Details: {e}"
        ) from None
    return Path(got)


def data_path(relpath: str, *, download: bool = True) -> Path:
    """Locate a data file (``"fran/fran_cut"``), downloading it to the cache if need be.

    Parameters
    ----------
    relpath : str
        Path inside the data folder layout.
    download : bool
        Allow a download from the origin in :data:`REGISTRY` when no local copy exists.

    Raises
    ------
    FileNotFoundError
        Not found locally and not downloadable (naming the places searched).
    ValueError
        The downloaded file's sha256 does not match the registry.
    """
    tried = []
    for d in _local_dirs():
        p = d / relpath
        if p.is_file():
            return p
        tried.append(str(p))
    cache = cache_dir()
    if relpath in REGISTRY:
        url, sha = REGISTRY[relpath]
        target = cache / relpath
        if target.is_file() or download:
            return _download(relpath, url, sha, target)
        tried.append(str(target))
    raise FileNotFoundError(
        f"data file {relpath!r} not found; searched {tried}"
        + (
            ""
            if relpath in REGISTRY
            else " (it has no public origin to download from: set FACEEXPR_DATA_DIR)"
        )
    )


def fran() -> Scan:
    """The real Fran Cyberware scan (512 x 512, neutral) with its colour texture.

    From the VTK data repository (BSD-3-clause style licence; credit Kitware / Cyberware, Inc.).
    """
    from .exchange import scans as _scans  # lazy: keeps `import faceexpr.datasets` light

    scan = _scans.read_scan(data_path("fran/fran_cut"), texture=data_path("fran/fran_cut.ppm"))
    scan.meta.setdefault("source", "Fran, Cyberware scan from VTK data (fran_cut + fran_cut.ppm)")
    return scan


def mediapipe_model(name: str) -> Path:
    """Path of a MediaPipe face model file (TensorFlow Lite), fetched and checked like :func:`fran`.

    Parameters
    ----------
    name : {"detector", "facemesh", "facemesh_attention"}
        BlazeFace short range (128 x 128 input), FaceMesh (468 points, 192 x 192), FaceMesh with
        attention (478 points).

    Raises
    ------
    ValueError
        An unknown name.
    FileNotFoundError
        Not found locally and the download failed.
    """
    if name not in MEDIAPIPE_MODELS:
        raise ValueError(f"name must be one of {sorted(MEDIAPIPE_MODELS)}, got {name!r}")
    return data_path(MEDIAPIPE_MODELS[name])


# --- ICT Face Model ------------------------------------------------------------------------------

#: ICT skin vertices (face + head and neck) are 0 .. SKIN_VERTICES - 1 of the full model.
SKIN_VERTICES = 11248


@dataclasses.dataclass
class FaceModel:
    """A linear head model (the ICT Face Model skin): neutral + identity and expression deltas, in mm.

    Attributes
    ----------
    neutral : ndarray (V, 3) float32, mm (ICT axes: y up, z forward, +x toward the subject's left)
    triangles : ndarray (T, 3) int32 (quads split in two)
    expression_names : list of str; expression_deltas : ndarray (E, V, 3) float32 mm
    identity_names : list of str; identity_deltas : ndarray (I, V, 3) float32 mm (I may be 0)
    source : str
    """

    neutral: np.ndarray
    triangles: np.ndarray
    expression_names: list[str]
    expression_deltas: np.ndarray
    identity_names: list[str]
    identity_deltas: np.ndarray
    source: str = ""

    def _weights(self, w: Any, names: Sequence[str], what: str) -> np.ndarray:
        if w is None:
            return np.zeros(len(names))
        if isinstance(w, Mapping):
            out = np.zeros(len(names))
            unknown = [k for k in w if k not in names]
            if unknown:
                raise ValueError(
                    f"unknown {what} name(s) {unknown} (the model has {len(names)}: {list(names)[:6]} ...)"
                )
            for k, v in w.items():
                out[list(names).index(k)] = float(v)
            return out
        a = np.asarray(w, dtype=np.float64).ravel()
        if a.size > len(names):
            raise ValueError(f"{what} weights: got {a.size}, the model has {len(names)}")
        out = np.zeros(len(names))
        out[: a.size] = a
        if not np.all(np.isfinite(out)):
            raise ValueError(f"{what} weights must be finite")
        return out

    def vertices(self, identity_weights: Any = None, expression_weights: Any = None) -> np.ndarray:
        """(V, 3) float64 mm: ``neutral + sum w_j identity_j + sum e_k expression_k``.

        Weights: a sequence (the first n modes; the rest 0) or a ``{name: weight}`` mapping.
        """
        wi = self._weights(identity_weights, self.identity_names, "identity")
        we = self._weights(expression_weights, self.expression_names, "expression")
        v = self.neutral.astype(np.float64)
        if wi.any():
            v = v + np.tensordot(wi, self.identity_deltas, axes=1)
        if we.any():
            v = v + np.tensordot(we, self.expression_deltas, axes=1)
        return v

    def subject(self, identity_weights: Any = None, expression_weights: Any = None) -> Mesh:
        """A subject as a triangulated :class:`faceexpr.Mesh` (mm)."""
        return Mesh(
            self.vertices(identity_weights, expression_weights).astype(np.float32), self.triangles
        )

    def au_weights(
        self, aus: Mapping[str, float] | Sequence[str], *, side: str | None = None
    ) -> dict[str, float]:
        """ICT expression weights for FACS AUs, e.g. ``{"AU6": 1, "AU12": 0.55}`` (or a list: intensity 1).

        ``side`` ``"L"`` or ``"R"`` keeps one half (unpaired shapes such as jawOpen at half weight).
        """
        if not isinstance(aus, Mapping):
            aus = {a: 1.0 for a in aus}
        if side not in (None, "L", "R"):
            raise ValueError(f"side must be None, 'L' or 'R', got {side!r}")
        out: dict[str, float] = {}
        for au, k in aus.items():
            key = au.upper().rstrip("ABCDE") if au.upper().startswith("AU") else f"AU{au}"
            if key not in AU_TO_ICT:
                raise ValueError(f"no ICT mapping for {au!r} (known: {', '.join(AU_TO_ICT)})")
            left, right, w = AU_TO_ICT[key]
            halves = {"L": left, "R": right}
            for name in set(left) | set(right):
                if name not in self.expression_names:
                    raise ValueError(f"{au}: the model has no expression shape {name!r}")
                share = (
                    1.0
                    if side is None
                    else (0.5 if name in left and name in right else float(name in halves[side]))
                )
                out[name] = out.get(name, 0.0) + float(k) * w * share
        return out


def _triangulate(quads: np.ndarray, nv: int) -> np.ndarray:
    keep = (quads[:, :3] < nv).all(axis=1) & ((quads[:, 3] < 0) | (quads[:, 3] < nv))
    q = quads[keep]
    tri = [q[:, [0, 1, 2]]]
    isquad = q[:, 3] >= 0
    tri.append(q[isquad][:, [0, 2, 3]])
    return np.concatenate(tri).astype(np.int32)


def ict_facekit(path: str | os.PathLike[str] | None = None, *, download: bool = True) -> FaceModel:
    """Load the ICT Face Model skin (vertices 0..11247), converted from cm to mm.

    Parameters
    ----------
    path : str or Path, optional
        The upstream ``FaceXModel/`` folder (``generic_neutral_mesh.obj``, ``<expression>.obj``,
        optional ``identity###.obj``, ``vertex_indices.json``), the derived ``ict_skin_shapes.npz``,
        or a folder holding it. Default: ``ict-facekit/`` in the data folders of :func:`data_path`.
    download : bool
        With no ``path`` and no local copy, fetch from the public origin (:data:`ICT_ORIGIN`) into
        ``<cache_dir()>/ict-facekit/``, each file checked against its sha256 in :data:`ICT_FILES`
        and kept for the next call. Only the files in :data:`ICT_FILES` are fetched: the neutral,
        the index and the smile's four shapes (about 13 MB), so the fetched model has those four
        expressions and no identity modes (the derived ``.npz`` with all 53 expressions and 100
        identities is not at the origin: for those, clone github.com/ICT-VGL/ICT-FaceKit and pass
        its ``FaceXModel/`` folder).

    Raises
    ------
    FileNotFoundError
        ``path`` is neither model form, or there is no local copy and ``download`` is False.

    Examples
    --------
    >>> from faceexpr import datasets
    >>> model = datasets.ict_facekit()  # doctest: +SKIP
    >>> model.subject(expression_weights=model.au_weights({"AU12": 0.5}))  # doctest: +SKIP
    Mesh(11248 vertices, 22288 triangles, bare)
    ValueError
        A fetched file's sha256 does not match (the file is discarded).
    """
    if path is None:
        try:
            p = data_path("ict-facekit/ict_skin_shapes.npz", download=False)
        except FileNotFoundError:
            try:
                p = data_path("ict-facekit/generic_neutral_mesh.obj", download=False).parent
            except FileNotFoundError:
                if not download:
                    raise
                p = _fetch_ict()
    else:
        p = Path(path)
    if (
        p.is_dir()
        and (p / "ict_skin_shapes.npz").is_file()
        and not (p / "generic_neutral_mesh.obj").is_file()
    ):
        p = p / "ict_skin_shapes.npz"
    if p.is_file() and p.suffix == ".npz":
        return _ict_from_npz(p)
    if p.is_dir() and (p / "generic_neutral_mesh.obj").is_file():
        return _ict_from_obj_folder(p)
    raise FileNotFoundError(
        f"{p}: neither an ICT FaceXModel/ folder (generic_neutral_mesh.obj) nor ict_skin_shapes.npz"
    )


def _fetch_ict() -> Path:
    """The files of :data:`ICT_FILES` from :data:`ICT_ORIGIN` into the cache; returns the folder."""
    folder = cache_dir() / "ict-facekit"
    for name, sha in ICT_FILES.items():
        _download(f"ict-facekit/{name}", ICT_ORIGIN + name, sha, folder / name)
    return folder


def _ict_from_npz(p: Path) -> FaceModel:
    with np.load(p) as d:
        missing = [
            k
            for k in ("neutral", "faces", "expression_names", "expression_deltas")
            if k not in d.files
        ]
        if missing:
            raise ValueError(f"{p}: missing array(s) {missing}")
        units = str(d["units"]) if "units" in d.files else "cm"  # the README's npz is in cm
        if units not in ("cm", "mm"):
            raise ValueError(f"{p}: units {units!r}, expected 'cm' or 'mm'")
        scale = 10.0 if units == "cm" else 1.0
        neutral = d["neutral"].astype(np.float32) * scale
        ids = (
            d["identity_deltas"] * scale
            if "identity_deltas" in d.files
            else np.zeros((0,) + neutral.shape, np.float32)
        )
        return FaceModel(
            neutral=neutral,
            triangles=_triangulate(d["faces"].astype(np.int64), len(neutral)),
            expression_names=[str(s) for s in d["expression_names"]],
            expression_deltas=(d["expression_deltas"] * scale).astype(np.float32),
            identity_names=[str(s) for s in d["identity_names"]]
            if "identity_names" in d.files
            else [],
            identity_deltas=ids.astype(np.float32),
            source=str(p),
        )


def _ict_from_obj_folder(folder: Path) -> FaceModel:
    v0, quads = read_obj_arrays(folder / "generic_neutral_mesh.obj")
    if len(v0) < SKIN_VERTICES:
        raise ValueError(
            f"{folder / 'generic_neutral_mesh.obj'}: {len(v0)} vertices, the ICT model has >= {SKIN_VERTICES}"
        )
    neutral = v0[:SKIN_VERTICES] * 10.0
    names: list[str] = []
    jpath = folder / "vertex_indices.json"
    if jpath.is_file():
        names = [
            str(n) for n in json.loads(jpath.read_text(encoding="utf-8")).get("expressions", [])
        ]
    names = [n for n in names if (folder / f"{n}.obj").is_file()] or sorted(
        q.stem
        for q in folder.glob("*.obj")
        if q.stem != "generic_neutral_mesh" and not q.stem.startswith("identity")
    )
    deltas = []
    for n in names:
        v = read_obj_vertices(folder / f"{n}.obj")
        if len(v) != len(v0):
            raise ValueError(
                f"{folder / (n + '.obj')}: {len(v)} vertices, the neutral has {len(v0)}"
            )
        deltas.append((v[:SKIN_VERTICES] * 10.0 - neutral).astype(np.float32))
    id_files = sorted(folder.glob("identity*.obj"))
    id_deltas = []
    for q in id_files:
        v = read_obj_vertices(q)
        id_deltas.append((v[:SKIN_VERTICES] * 10.0 - neutral).astype(np.float32))
    return FaceModel(
        neutral=neutral.astype(np.float32),
        triangles=_triangulate(quads, SKIN_VERTICES),
        expression_names=names,
        expression_deltas=np.stack(deltas)
        if deltas
        else np.zeros((0, SKIN_VERTICES, 3), np.float32),
        identity_names=[q.stem for q in id_files],
        identity_deltas=np.stack(id_deltas)
        if id_deltas
        else np.zeros((0, SKIN_VERTICES, 3), np.float32),
        source=str(folder),
    )


def synthetic_head(seed: int = 0, **kwargs: Any) -> tuple[Scan, Any]:
    """A procedural neutral head scan with texture and its exact 42 landmarks (no data needed).

    See :func:`faceexpr._synthhead.synthetic_head` for the parameters.
    """
    from ._synthhead import synthetic_head as _make

    return _make(seed, **kwargs)


# --- Fran's landmarks (MediaPipe + geometric rules) -----------------------------------------------


def fran_landmarks(scan: Scan | None = None) -> Any:
    """Fran's 42 landmarks: MediaPipe FaceMesh points through the scheme, earlobes by a geometric rule.

    From ``fran/fran_mediapipe468.csv`` (MediaPipe run on the upright texture; ``lg``, ``lt``
    fractional Echo grid indices, converted to the scan's ``col = lg``, ``row = NLT - 1 - lt``).
    The unrolled texture is a mirror view of the face, so MediaPipe's sides are swapped
    (:func:`faceexpr.facemesh.from_mediapipe` with ``mirrored=True``). The nose tip is the
    radius maximum near MediaPipe's vertex 4 (:func:`faceexpr.facemesh.nose_tip_from_range`);
    the earlobes come from :func:`faceexpr.facemesh.earlobe_from_range`; ZM1, ZM3 and BUC2 keep
    the MediaPipe hint (:data:`faceexpr.facemesh.APPROXIMATE`).

    Parameters
    ----------
    scan : Scan, optional
        Fran as returned by :func:`fran` (loaded when not given).

    Returns
    -------
    Landmarks
        All 42 points with image coordinates (col, row) and xyz (mm) looked up on the range image.

    Raises
    ------
    ValueError
        A point on a void of the range image (naming it).
    """
    from . import facemesh as mp
    from .landmarks import Landmarks, lookup

    if scan is None:
        scan = fran()
    lg_lt = mp.read_fran_csv(data_path("fran/fran_mediapipe468.csv"))
    H = scan.grid.n_height
    cr = np.stack([lg_lt[:, 0], (H - 1) - lg_lt[:, 1]], axis=-1)
    face = mp.from_mediapipe(cr, mirrored=True)
    face["prn"] = mp.nose_tip_from_range(scan, face["prn"])
    for side in ("R", "L"):
        face[f"obi_{side}"] = mp.earlobe_from_range(scan, face, side)
    lm = Landmarks.from_image(
        face,
        meta={
            "source": "fran_mediapipe468.csv (MediaPipe FaceMesh 0.10.14) via faceexpr.facemesh",
            "approximate": list(mp.APPROXIMATE),
        },
    )
    return lookup(scan, lm)
