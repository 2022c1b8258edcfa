"""The 42-point landmark scheme (:data:`SCHEME`) and :class:`Landmarks`, the points of one scan.

The scheme is the package-data table ``faceexpr/data/landmarks42.csv`` (its columns and points are
documented in ``docs/spec/landmarks.md``). Codes (``obi_R``, ``en_R``, ``prn``, ``ZM1_R`` ...) are the stable
public names; the scheme order is the ``idx`` column (1..42).

Landmarks JSON schema (``Landmarks.save`` / ``Landmarks.load``)::

    {
      "format": "faceexpr.landmarks",
      "version": 1,
      "scheme": "faceexpr-42/1",               # Scheme.version the points were placed with
      "points": {                              # only the points that are present
        "<code>": {"image": [col, row],        # optional, fractional grid indices
                   "xyz": [x, y, z]},          # optional, millimetres
        ...
      },
      "meta": {...}                            # free-form (source scan, who placed them, ...)
    }

Image coordinates follow the grid convention of :mod:`faceexpr.scan`: column ``j`` is at angle
``theta0 + j * dtheta``, row ``i`` at height ``y0 + (H - 1 - i) * dy`` (row 0 on top).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
import os
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ._jsonfile import field_mapping, field_numbers, read_json, write_json
from .scan import CylGrid, Scan

__all__ = ["Scheme", "SCHEME", "Landmarks", "lookup", "project", "RIGID_CODES"]

SCHEME_VERSION = "faceexpr-42/1"


@dataclasses.dataclass(frozen=True)
class Scheme:
    """A landmark scheme: the rows of ``landmarks42.csv`` as parallel tuples in scheme order.

    Attributes
    ----------
    version : str
        Changes whenever points are added or their meaning changes; templates record it.
    codes, names, sides, types, muscles, aus : tuple of str
        Columns ``code``, ``name``, ``side`` (``R``/``L``/``mid``), ``type`` (``REF``/``anat``/``MARK``),
        ``muscle`` and ``AUs``.
    mirror : tuple of int
        0-based index of each point's mirror partner (itself for midline points).
    ict_vertex : ndarray, shape (42,), int64
        0-based vertex of the ICT skin mesh.
    mediapipe_index : ndarray, shape (42,), int64
        MediaPipe FaceMesh vertex hint, -1 where there is none.
    smile_disp_mm : ndarray, shape (42,), float64
        Displacement of the ICT vertex under AU6+AU12 at weight 1 (docs/spec/landmarks.md).
    reference_sets : dict
        ``{"R": ("obi_R", "en_R", "prn"), "L": ("obi_L", "en_L", "prn")}``: earlobe, inner eye, nose.
    """

    version: str
    codes: tuple[str, ...]
    names: tuple[str, ...]
    sides: tuple[str, ...]
    types: tuple[str, ...]
    muscles: tuple[str, ...]
    aus: tuple[str, ...]
    mirror: tuple[int, ...]
    ict_vertex: np.ndarray
    mediapipe_index: np.ndarray
    smile_disp_mm: np.ndarray
    reference_sets: Mapping[str, tuple[str, str, str]]

    def __repr__(self) -> str:
        # Short on purpose: the scheme is the default of many signatures, and the dataclass repr
        # (every code, name, muscle and AU) made each of them and help() unreadable.
        return f"Scheme({self.version!r}, {len(self.codes)} points)"

    def __len__(self) -> int:
        return len(self.codes)

    def index(self, code: str) -> int:
        """0-based scheme position of ``code``; ValueError naming it when unknown."""
        try:
            return self._index[code]
        except KeyError:
            raise ValueError(
                f"unknown landmark code {code!r} (scheme {self.version} has {', '.join(self.codes)})"
            ) from None

    def indices(self, codes: Iterable[str]) -> np.ndarray:
        """0-based positions of several codes (all unknown ones named in one error)."""
        codes = list(codes)
        bad = [c for c in codes if c not in self._index]
        if bad:
            raise ValueError(f"unknown landmark code(s) {bad} (scheme {self.version})")
        return np.array([self._index[c] for c in codes], dtype=np.int64)

    def side_mask(self, side: str) -> np.ndarray:
        """Boolean (42,) mask of the points whose ``side`` is ``side`` (``R``, ``L`` or ``mid``)."""
        if side not in ("R", "L", "mid"):
            raise ValueError(f"side must be 'R', 'L' or 'mid', got {side!r}")
        return np.array([s == side for s in self.sides])

    def reference(self, side: str = "R") -> tuple[str, str, str]:
        """The reference codes (earlobe, inner eye corner, nose tip) of the right or left set."""
        try:
            return self.reference_sets[side]
        except KeyError:
            raise ValueError(f"reference set must be 'R' or 'L', got {side!r}") from None

    @functools.cached_property
    def _index(self) -> dict[str, int]:
        # cached_property writes the instance __dict__ directly, which a frozen dataclass allows
        return {c: i for i, c in enumerate(self.codes)}


def _load_scheme() -> Scheme:
    text = resources.files("faceexpr").joinpath("data/landmarks42.csv").read_text(encoding="utf-8")
    rows = list(csv.DictReader(text.splitlines()))
    rows.sort(key=lambda r: int(r["idx"]))
    if [int(r["idx"]) for r in rows] != list(range(1, len(rows) + 1)):
        raise RuntimeError("landmarks42.csv: idx column is not 1..N")
    mirror = tuple(int(r["mirror"]) - 1 if r["mirror"].strip() else i for i, r in enumerate(rows))
    return Scheme(
        version=SCHEME_VERSION,
        codes=tuple(r["code"] for r in rows),
        names=tuple(r["name"] for r in rows),
        sides=tuple(r["side"] for r in rows),
        types=tuple(r["type"] for r in rows),
        muscles=tuple(r["muscle"] for r in rows),
        aus=tuple(r["AUs"] for r in rows),
        mirror=mirror,
        ict_vertex=np.array([int(r["ict_vertex"]) for r in rows], dtype=np.int64),
        mediapipe_index=np.array(
            [int(r["mediapipe_index"]) if r["mediapipe_index"].strip() else -1 for r in rows],
            dtype=np.int64,
        ),
        smile_disp_mm=np.array([float(r["smile_disp_mm"]) for r in rows]),
        reference_sets={"R": ("obi_R", "en_R", "prn"), "L": ("obi_L", "en_L", "prn")},
    )


SCHEME: Scheme = _load_scheme()

#: Points that an expression barely moves (the ``AUs`` column starts with "rigid"): the Kabsch frame's default.
RIGID_CODES: tuple[str, ...] = tuple(
    c for c, a in zip(SCHEME.codes, SCHEME.aus) if a.startswith("rigid")
)


def _numbers(key: str, values: Any) -> Any:
    """``values`` checked to be numbers: a NumPy array of an integer or float dtype, or a list /
    tuple of Python or NumPy numbers (what the API takes), else the JSON schema's ValueError
    naming ``key`` (booleans and strings are not numbers)."""
    if isinstance(values, np.ndarray):
        if values.dtype.kind not in "iuf":
            raise ValueError(f"key {key!r} must hold numbers, got an array of dtype {values.dtype}")
        return values
    if isinstance(values, tuple):
        values = list(values)
    if isinstance(values, list):
        values = [v.item() if isinstance(v, np.number) else v for v in values]
    return field_numbers(key, values)


def _check_finite(code: str, values: Any, width: int, what: str) -> np.ndarray:
    v = np.asarray(_numbers(f"points.{code}.{what}", values), dtype=np.float64)
    if v.shape != (width,):
        raise ValueError(f"landmark {code!r}: {what} must have {width} values, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(
            f"landmark {code!r}: {what} {v.tolist()} is not finite (leave the code out instead of NaN)"
        )
    return v


class Landmarks:
    """The landmarks of one scan, in scheme order, with per-point validity.

    Each point can have image coordinates (col, row) and/or xyz in mm; a missing value is NaN.
    Build with :meth:`from_image` or :meth:`from_points`; partial sets are fine.

    Parameters
    ----------
    image : ndarray, shape (42, 2), float64, optional
        (col, row) fractional grid indices, NaN rows where unknown.
    xyz : ndarray, shape (42, 3), float64, optional
        Millimetres, NaN rows where unknown.
    scheme : Scheme
    meta : dict, optional
    """

    def __init__(
        self,
        image: np.ndarray | None = None,
        xyz: np.ndarray | None = None,
        *,
        scheme: Scheme = SCHEME,
        meta: dict[str, Any] | None = None,
    ) -> None:
        n = len(scheme)
        self.scheme = scheme
        self.image = np.full((n, 2), np.nan) if image is None else np.array(image, dtype=np.float64)
        self.xyz = np.full((n, 3), np.nan) if xyz is None else np.array(xyz, dtype=np.float64)
        if self.image.shape != (n, 2):
            raise ValueError(f"image must have shape ({n}, 2), got {self.image.shape}")
        if self.xyz.shape != (n, 3):
            raise ValueError(f"xyz must have shape ({n}, 3), got {self.xyz.shape}")
        self.meta = dict(meta or {})

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_image(
        cls,
        points: Mapping[str, Any],
        *,
        scheme: Scheme = SCHEME,
        meta: dict[str, Any] | None = None,
    ) -> Landmarks:
        """From ``{code: (col, row)}`` image coordinates (a partial set is fine)."""
        lm = cls(scheme=scheme, meta=meta)
        for code, cr in points.items():
            lm.image[scheme.index(code)] = _check_finite(code, cr, 2, "(col, row)")
        return lm

    @classmethod
    def from_points(
        cls,
        points: Mapping[str, Any] | np.ndarray,
        *,
        scheme: Scheme = SCHEME,
        meta: dict[str, Any] | None = None,
    ) -> Landmarks:
        """From ``{code: (x, y, z)}`` in mm, or a full ``(42, 3)`` array in scheme order."""
        lm = cls(scheme=scheme, meta=meta)
        if isinstance(points, Mapping):
            for code, p in points.items():
                lm.xyz[scheme.index(code)] = _check_finite(code, p, 3, "(x, y, z)")
            return lm
        a = np.asarray(points, dtype=np.float64)
        if a.shape != (len(scheme), 3):
            raise ValueError(
                f"points must be a {{code: xyz}} mapping or shape ({len(scheme)}, 3), got {a.shape}"
            )
        bad = [scheme.codes[i] for i in np.flatnonzero(~np.isfinite(a).all(axis=1))]
        if bad:
            raise ValueError(
                f"points of {bad} are not finite (use a mapping to give a partial set)"
            )
        lm.xyz[:] = a
        return lm

    @classmethod
    def detect(cls, scan_or_mesh: Any, **kwargs: Any) -> Landmarks:
        """Find the 42 points automatically: :func:`faceexpr.detect.detect_landmarks`."""
        from .detect import detect_landmarks

        return detect_landmarks(scan_or_mesh, **kwargs)

    # -- queries ------------------------------------------------------------------------------
    @property
    def has_xyz(self) -> np.ndarray:
        """(42,) bool: the point has xyz."""
        return np.isfinite(self.xyz).all(axis=1)

    @property
    def has_image(self) -> np.ndarray:
        """(42,) bool: the point has image coordinates."""
        return np.isfinite(self.image).all(axis=1)

    @property
    def valid(self) -> np.ndarray:
        """(42,) bool: the point is present (xyz or image)."""
        return self.has_xyz | self.has_image

    @property
    def codes(self) -> tuple[str, ...]:
        """Codes of the points present, in scheme order."""
        return tuple(c for c, v in zip(self.scheme.codes, self.valid) if v)

    def points(self, codes: Iterable[str] | None = None) -> np.ndarray:
        """xyz (N, 3) float64 of ``codes`` (all 42 by default); ValueError naming any without xyz."""
        idx = np.arange(len(self.scheme)) if codes is None else self.scheme.indices(codes)
        has = self.has_xyz
        missing = [self.scheme.codes[i] for i in idx if not has[i]]
        if missing:
            raise ValueError(
                f"landmarks without xyz: {missing} (run lookup(scan, landmarks) or give them)"
            )
        return self.xyz[idx].copy()

    def __getitem__(self, code: str) -> np.ndarray:
        return self.xyz[self.scheme.index(code)].copy()

    def __len__(self) -> int:
        return int(self.valid.sum())

    def __repr__(self) -> str:
        return (
            f"Landmarks({int(self.valid.sum())}/{len(self.scheme)} points, {int(self.has_xyz.sum())} with xyz, "
            f"{int(self.has_image.sum())} with image coords, scheme {self.scheme.version})"
        )

    def copy(self) -> Landmarks:
        return Landmarks(
            self.image.copy(), self.xyz.copy(), scheme=self.scheme, meta=dict(self.meta)
        )

    # -- JSON ---------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The documented JSON object (see the module docstring)."""
        pts: dict[str, Any] = {}
        for i, code in enumerate(self.scheme.codes):
            entry: dict[str, Any] = {}
            if self.has_image[i]:
                entry["image"] = [float(v) for v in self.image[i]]
            if self.has_xyz[i]:
                entry["xyz"] = [float(v) for v in self.xyz[i]]
            if entry:
                pts[code] = entry
        return {
            "format": "faceexpr.landmarks",
            "version": 1,
            "scheme": self.scheme.version,
            "points": pts,
            "meta": self.meta,
        }

    @classmethod
    def from_json(cls, obj: Mapping[str, Any], *, scheme: Scheme = SCHEME) -> Landmarks:
        """Inverse of :meth:`to_json`; ValueError on a wrong format or scheme version."""
        if not isinstance(obj, Mapping) or obj.get("format") != "faceexpr.landmarks":
            raise ValueError(
                "not a faceexpr landmarks JSON (key 'format' must be 'faceexpr.landmarks')"
            )
        if obj.get("version", 1) != 1:
            raise ValueError(
                f"landmarks JSON key 'version' is {obj.get('version')!r}; this faceexpr reads 1"
            )
        if obj.get("scheme") != scheme.version:
            raise ValueError(
                f"landmarks were placed with scheme {obj.get('scheme')!r}, this is {scheme.version!r}"
            )
        points = obj.get("points")
        if not isinstance(points, Mapping):
            raise ValueError("landmarks JSON: key 'points' missing or not an object")
        meta = obj.get("meta")
        lm = cls(scheme=scheme, meta=dict(field_mapping("meta", meta) if meta is not None else {}))
        for code, entry in points.items():
            try:
                i = scheme.index(code)
            except ValueError as e:  # name the key, as every other refusal here does
                raise ValueError(f"landmarks JSON key 'points': {e}") from None
            if not isinstance(entry, Mapping) or not ({"image", "xyz"} & set(entry)):
                raise ValueError(f"landmarks JSON: point {code!r} needs 'image' and/or 'xyz'")
            if "image" in entry:
                lm.image[i] = _check_finite(code, entry["image"], 2, "image")
            if "xyz" in entry:
                lm.xyz[i] = _check_finite(code, entry["xyz"], 3, "xyz")
        return lm

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the JSON file atomically (temp file in the same folder, then ``os.replace``);
        returns the path written, like the ``write_*`` functions."""
        return write_json(path, self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, scheme: Scheme = SCHEME) -> Landmarks:
        """Read a file written by :meth:`save`."""
        return read_json(path, lambda obj: cls.from_json(obj, scheme=scheme))

    # -- geometry -----------------------------------------------------------------------------
    def project(self, grid: CylGrid) -> Landmarks:
        """A copy whose image coordinates are the projection of xyz onto ``grid`` (points with xyz only)."""
        out = self.copy()
        ok = self.has_xyz
        out.image[ok] = project(grid, self.xyz[ok])
        return out


def project(grid: CylGrid, xyz: np.ndarray) -> np.ndarray:
    """Fractional (col, row) of points on ``grid``.

    Parameters
    ----------
    grid : CylGrid
    xyz : ndarray, shape (..., 3)
        Millimetres (``x = r sin(theta)``, ``z = -r cos(theta)``).

    Returns
    -------
    ndarray, shape (..., 2), float64
        Columns are wrapped into ``[0, n_theta)`` on a periodic grid.
    """
    p = np.asarray(xyz, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise ValueError(f"xyz must have shape (..., 3), got {p.shape}")
    theta = np.arctan2(p[..., 0], -p[..., 2])
    col = (theta - grid.theta0) / grid.dtheta
    if grid.is_periodic:
        col = np.mod(col, grid.n_theta)
    else:  # bring the angle to the branch nearest the grid's window
        period = 2.0 * math.pi / grid.dtheta
        mid = 0.5 * (grid.n_theta - 1)
        col = col - np.round((col - mid) / period) * period
    row = (grid.n_height - 1) - (p[..., 1] - grid.y0) / grid.dy
    return np.stack([col, row], axis=-1)


def _bilinear(scan: Scan, cols: np.ndarray, rows: np.ndarray, codes: list[str]) -> np.ndarray:
    """Radius at fractional (col, row) via the native bilinear sampler; a void is an error naming the code."""
    r = scan.sample(cols, rows).astype(np.float64)
    bad = ~np.isfinite(r)
    if bad.any():
        names = [
            f"{codes[i]} at (col {cols[i]:.2f}, row {rows[i]:.2f})" for i in np.flatnonzero(bad)
        ]
        raise ValueError(f"landmark(s) on a void of the range image: {', '.join(names)}")
    return r


def lookup(scan: Scan, landmarks: Landmarks) -> Landmarks:
    """Fill xyz from the range image at each point's image coordinates.

    Bilinear interpolation of the radius, wrapping in theta on a periodic grid; height and angle are
    the exact grid values at the fractional (col, row). Points without image coordinates keep their
    xyz (or stay missing).

    Raises
    ------
    ValueError
        A point off the grid or on a void (naming its code).
    """
    g = scan.grid
    out = landmarks.copy()
    idx = np.flatnonzero(landmarks.has_image)
    if idx.size == 0:
        return out
    cols, rows = landmarks.image[idx, 0], landmarks.image[idx, 1]
    codes = [landmarks.scheme.codes[i] for i in idx]
    H, W = g.shape
    off = (rows < 0) | (rows > H - 1)
    if not g.is_periodic:
        off |= (cols < 0) | (cols > W - 1)
    if off.any():
        names = [f"{codes[i]} (col {cols[i]:.2f}, row {rows[i]:.2f})" for i in np.flatnonzero(off)]
        raise ValueError(f"landmark(s) outside the {H} x {W} grid: {', '.join(names)}")
    r = _bilinear(scan, cols, rows, codes)
    theta = g.theta(cols)
    out.xyz[idx] = np.stack([r * np.sin(theta), g.height(rows), -r * np.cos(theta)], axis=-1)
    return out
