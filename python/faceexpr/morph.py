"""Beier-Neely feature-line morph on (cylindrical) images: ``field``, ``warp``, ``warp_by_lines``,
``blend``.

The exact definition is ``docs/spec/morph-2d.md`` (Beier & Neely, SIGGRAPH 1992, section 3, with a
periodic x axis, a metric pixel scale and line attributes). Coordinates are pixels ``(x, y)``:
x is the column, y the row, pixel centres at integers. Lines are ``(N, 2, 2)`` arrays
``[[Px, Py], [Qx, Qy]]``. The work runs in Rust with the GIL released; results are bit-identical
for any thread count (``RAYON_NUM_THREADS``).

dtype table of :func:`warp` (the output dtype for each input dtype):

===========================  ===========  ====================================================
input                        output       how
===========================  ===========  ====================================================
uint8                        uint8        interpolated in float32, rounded half up, saturated
float32                      float32      bilinear; NaN (void) propagates
float16, float64             same dtype   computed in float32, cast back (float64 loses digits)
bool, other integer dtypes   TypeError    cast explicitly to uint8 or float32 first
===========================  ===========  ====================================================
"""

from __future__ import annotations

import math
from typing import Any, overload

import numpy as np
import numpy.typing as npt

from . import _core
from . import _validate as check
from ._deprecated import forwarder

__all__ = ["field", "warp", "warp_by_lines", "blend", "interpolate_lines"]


def _lines(name: str, lines: Any) -> np.ndarray:
    try:
        arr = np.asarray(lines, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise TypeError(
            f"{name}: expected a float array of shape (N, 2, 2), got {type(lines).__name__}"
        ) from e
    if arr.ndim != 3 or arr.shape[1:] != (2, 2):
        raise ValueError(
            f"{name}: expected shape (N, 2, 2) = [[Px, Py], [Qx, Qy]] per line, got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite coordinates")
    return np.ascontiguousarray(arr)


def _shape(shape: Any) -> tuple[int, int]:
    if isinstance(shape, (str, bytes)) or not hasattr(shape, "__iter__"):
        raise TypeError(f"shape: expected a tuple (H, W) or (H, W, C), got {shape!r}")
    # each dimension an int (not a float that int() would truncate, not True, not "5")
    dims = tuple(check.integer(f"shape[{i}]", d) for i, d in enumerate(shape))
    if len(dims) not in (2, 3):
        raise ValueError(f"shape: expected (H, W) or (H, W, C), got {dims}")
    h, w = dims[0], dims[1]
    if h <= 0 or w <= 0:
        raise ValueError(f"shape: must be non-empty, got {dims}")
    return h, w


def _param(name: str, value: Any) -> float:
    # a real number, finite (NaN would silently give a NaN field); not a bool or a string that
    # float() would accept. Also used by faceexpr.synthesis.
    return check.real(name, value)


def field(
    shape: tuple[int, ...],
    dst_lines: npt.ArrayLike,
    src_lines: npt.ArrayLike,
    *,
    a: float = 1.0,
    b: float = 2.0,
    p: float = 0.5,
    wrap_x: bool = False,
    pixel_scale: tuple[float, float] = (1.0, 1.0),
    attributes: npt.ArrayLike | None = None,
    tolerance: float | None = None,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The Beier-Neely field: the source ``(x, y)`` sampled for every destination pixel.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)`` (or ``(H, W, C)``; C is ignored) of the destination image.
    dst_lines, src_lines : array_like, shape (N, 2, 2)
        Line segments ``[[Px, Py], [Qx, Qy]]`` in pixel coordinates; pair ``i`` maps the
        destination segment ``dst_lines[i]`` to the source segment ``src_lines[i]``.
    a : float, optional
        Distance offset, ``a > 0`` (pixels, or the pixel-scale unit).
    b : float, optional
        Distance falloff exponent, ``0.5 <= b <= 2``.
    p : float, optional
        Line-length exponent, ``0 <= p <= 1``.
    wrap_x : bool, optional
        x is periodic with period W (cylindrical scans); each line acts through its copy
        shifted by ``k W`` (k in -1, 0, 1) whose destination midpoint is nearest in x (a pixel
        exactly W/2 from the midpoint keeps k = 0).
    pixel_scale : (float, float), optional
        Metric size ``(sx, sy)`` of one pixel; distances and weights are computed in it.
    attributes : array_like, shape (N, 2, K), optional
        Scalar values at each destination line's endpoints ``P`` and ``Q``.
    tolerance : float, optional
        Adaptive mode (pixels, > 0): evaluate on a coarse grid (8 px), interpolate, and recompute
        exactly the 16-pixel row blocks where a check of the tile against exact values at its
        centre and edge midpoints says the interpolation could be off by more than this; not
        combinable with ``attributes``.
        ``None`` (default) computes every pixel exactly. Measured
        (``benchmarks/morph/RESULTS_adaptive.md``): within tolerance on every test input; at
        0.25 px 1.2x faster than the exact field on the benchmark's 1024 x 1024 random lines
        (a = 1 px: the field creases along every line, so half the image needs the exact kernel)
        and 1.8x on the smooth synthesis field; at 1 px 1.5-2.9x.

    Returns
    -------
    field : ndarray, float32, shape (H, W, 2)
        Source ``(x, y)`` per destination pixel (x may lie outside ``[0, W)`` with ``wrap_x``).
    values : ndarray, float32, shape (H, W, K)
        Only with ``attributes``: the weighted attribute field.

    Examples
    --------
    >>> import numpy as np, faceexpr
    >>> lines = np.array([[[10.0, 10.0], [30.0, 10.0]]])
    >>> f = faceexpr.morph.field((32, 48), lines, lines + [2.0, 0.0])
    >>> f.shape, f.dtype, bool(np.allclose(f[5, 7], [9.0, 5.0], atol=1e-3))
    ((32, 48, 2), dtype('float32'), True)
    """
    h, w = _shape(shape)
    dst = _lines("dst_lines", dst_lines)
    src = _lines("src_lines", src_lines)
    if dst.shape[0] != src.shape[0]:
        raise ValueError(f"src_lines: has {src.shape[0]} lines but dst_lines has {dst.shape[0]}")
    if (
        isinstance(pixel_scale, (str, bytes))
        or len(np.shape(pixel_scale)) != 1
        or len(pixel_scale) != 2
    ):
        raise TypeError(f"pixel_scale: expected two numbers (sx, sy), got {pixel_scale!r}")
    sx, sy = (
        check.real(f"pixel_scale[{i}]", v, min=0.0, min_open=True)
        for i, v in enumerate(pixel_scale)
    )
    attr = None
    if attributes is not None:
        attr = np.ascontiguousarray(np.asarray(attributes, dtype=np.float32))
        if (
            attr.ndim != 3
            or attr.shape[0] != dst.shape[0]
            or attr.shape[1] != 2
            or attr.shape[2] < 1
        ):
            raise ValueError(
                f"attributes: expected shape (N, 2, K) with N = {dst.shape[0]}, K >= 1, got {attr.shape}"
            )
    kw: dict[str, Any] = dict(
        a=_param("a", a),
        b=_param("b", b),
        p=_param("p", p),
        wrap_x=check.boolean("wrap_x", wrap_x),
        sx=sx,
        sy=sy,
    )
    if tolerance is not None:
        tol = _param("tolerance", tolerance)
        if not (math.isfinite(tol) and tol > 0):
            raise ValueError(f"tolerance: must be finite and > 0 pixels, got {tolerance!r}")
        if attr is not None:
            raise ValueError(
                "tolerance: the adaptive mode does not compute attributes; pass tolerance=None"
            )
        # Native (faceexpr::morph::field_adaptive, see its module docs): the exact field on a
        # coarse grid, bilinear interpolation, a check of every tile against a quarter of the
        # tolerance and an exact recomputation of the marked row blocks. It checks its arguments
        # as the exact field does (morph::validate). The guarantee is the check, not a proof.
        adaptive, _spacing, _refined, _marked = _core.morph_field_adaptive(
            h, w, dst, src, **kw, tolerance=tol
        )
        return adaptive
    f, values = _core.morph_field(h, w, dst, src, **kw, attributes=attr)
    if attr is None:
        return f
    assert values is not None
    return f, values


_FLOAT_VIA_F32 = (np.dtype(np.float16), np.dtype(np.float64))


def _warp_input(image: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, bool]:
    """(original array, C-order (H, W, C) array in the core dtype, was 2-D) of one image."""
    img = np.asarray(image)
    if img.ndim not in (2, 3):
        raise ValueError(f"image: expected shape (H, W) or (H, W, C), got {img.shape}")
    if img.size == 0:
        raise ValueError(f"image: must be non-empty, got shape {img.shape}")
    dt = img.dtype
    if dt == np.uint8:
        core_dt: type = np.uint8
    elif dt == np.float32 or dt in _FLOAT_VIA_F32:
        core_dt = np.float32
    else:
        raise TypeError(
            f"image: dtype {dt} is not supported; use uint8 or float32 (or float16/float64)"
        )
    img3: np.ndarray = np.ascontiguousarray(
        img.reshape(img.shape[0], img.shape[1], -1), dtype=core_dt
    )
    return img, img3, img.ndim == 2


def _warp_output(img: np.ndarray, out: np.ndarray, flat: bool) -> np.ndarray:
    if flat:
        out = out[:, :, 0]
    return out.astype(img.dtype, copy=False)


@overload
def warp(
    image: list[npt.ArrayLike] | tuple[npt.ArrayLike, ...],
    field: npt.ArrayLike,
    *,
    wrap_x: bool = False,
) -> list[np.ndarray]: ...
@overload
def warp(image: npt.ArrayLike, field: npt.ArrayLike, *, wrap_x: bool = False) -> np.ndarray: ...


def warp(
    image: npt.ArrayLike | list[npt.ArrayLike] | tuple[npt.ArrayLike, ...],
    field: npt.ArrayLike,
    *,
    wrap_x: bool = False,
) -> np.ndarray | list[np.ndarray]:
    """Sample ``image`` bilinearly at the source coordinates of ``field``.

    Parameters
    ----------
    image : array_like, shape (H, W) or (H, W, C), or a list / tuple of them
        uint8 or float32 (float16 / float64 are computed in float32 and cast back; see the
        dtype table in the module docstring). NaN marks a void: a sample with a NaN among its
        four neighbours is NaN. Several images are warped with the same field; a uint8 image
        and a float image of the same (H, W) (e.g. a scan's texture and range) share the
        bilinear taps of each pixel, computed once (faster than two calls, same values).
    field : array_like, float32, shape (H', W', 2)
        Source ``(x, y)`` per output pixel, e.g. from :func:`field`.
    wrap_x : bool, optional
        x wraps modulo W (cylindrical); otherwise it is clamped to the edge. y is clamped.

    Returns
    -------
    ndarray, shape (H', W') or (H', W', C), the dtype of ``image`` (see the table);
    for a list / tuple of images, a list of such arrays in the same order.

    Examples
    --------
    >>> import numpy as np, faceexpr
    >>> f = faceexpr.morph.field((4, 5), [[[1.0, 1.0], [3.0, 1.0]]], [[[1.5, 1.0], [3.5, 1.0]]])
    >>> rgb, rng = np.zeros((4, 5, 3), np.uint8), np.ones((4, 5), np.float32)
    >>> [a.shape for a in faceexpr.morph.warp([rgb, rng], f)]
    [(4, 5, 3), (4, 5)]
    """
    many = isinstance(image, (list, tuple))
    seq: list[Any] = list(image) if isinstance(image, (list, tuple)) else [image]
    inputs = [_warp_input(im) for im in seq]
    if many and not inputs:
        raise ValueError("image: expected at least one image, got an empty sequence")
    fld = np.asarray(field)
    if fld.ndim != 3 or fld.shape[2] != 2 or fld.shape[0] == 0 or fld.shape[1] == 0:
        raise ValueError(f"field: expected a non-empty shape (H, W, 2), got {fld.shape}")
    if not np.issubdtype(fld.dtype, np.floating):
        raise TypeError(f"field: expected a float array, got dtype {fld.dtype}")
    fld = np.ascontiguousarray(fld, dtype=np.float32)
    wrap = check.boolean("wrap_x", wrap_x)
    outs: list[np.ndarray | None] = [None] * len(inputs)
    # Pair each uint8 image with a float image of the same size: shared taps.
    u8 = [i for i, (_, a3, _) in enumerate(inputs) if a3.dtype == np.uint8]
    f32 = [i for i, (_, a3, _) in enumerate(inputs) if a3.dtype == np.float32]
    for i in u8:
        j = next((j for j in f32 if inputs[j][1].shape[:2] == inputs[i][1].shape[:2]), None)
        if j is None:
            continue
        f32.remove(j)
        o8, o32 = _core.morph_warp_u8_f32(inputs[i][1], inputs[j][1], fld, wrap)
        outs[i], outs[j] = o8, o32
    for i, (_, img3, _) in enumerate(inputs):
        if outs[i] is None:
            run = _core.morph_warp_u8 if img3.dtype == np.uint8 else _core.morph_warp_f32
            outs[i] = run(img3, fld, wrap)
    result = [
        _warp_output(img, o, flat) for (img, _, flat), o in zip(inputs, outs) if o is not None
    ]
    return result if many else result[0]


@overload
def warp_by_lines(
    image: list[npt.ArrayLike] | tuple[npt.ArrayLike, ...],
    src_lines: npt.ArrayLike,
    dst_lines: npt.ArrayLike,
    *,
    a: float = 1.0,
    b: float = 2.0,
    p: float = 0.5,
    wrap_x: bool = False,
    pixel_scale: tuple[float, float] = (1.0, 1.0),
) -> list[np.ndarray]: ...
@overload
def warp_by_lines(
    image: npt.ArrayLike,
    src_lines: npt.ArrayLike,
    dst_lines: npt.ArrayLike,
    *,
    a: float = 1.0,
    b: float = 2.0,
    p: float = 0.5,
    wrap_x: bool = False,
    pixel_scale: tuple[float, float] = (1.0, 1.0),
) -> np.ndarray: ...


def warp_by_lines(
    image: npt.ArrayLike | list[npt.ArrayLike] | tuple[npt.ArrayLike, ...],
    src_lines: npt.ArrayLike,
    dst_lines: npt.ArrayLike,
    *,
    a: float = 1.0,
    b: float = 2.0,
    p: float = 0.5,
    wrap_x: bool = False,
    pixel_scale: tuple[float, float] = (1.0, 1.0),
) -> np.ndarray | list[np.ndarray]:
    """Move the features of ``image`` from ``src_lines`` to ``dst_lines``: ``warp(image, field(...))``.

    Parameters are those of :func:`field` and :func:`warp`; the output has the shape and dtype
    of ``image``. ``image`` may be a list / tuple of images of one (H, W) (e.g. a scan's
    texture and range): the field is computed once and the images share it (and the
    bilinear taps, see :func:`warp`); a list of outputs is returned.
    """
    many = isinstance(image, (list, tuple))
    seq: list[Any] = list(image) if isinstance(image, (list, tuple)) else [image]
    imgs = [np.asarray(im) for im in seq]
    if not imgs:
        raise ValueError("image: expected at least one image, got an empty sequence")
    for img in imgs:
        if img.ndim not in (2, 3):
            raise ValueError(f"image: expected shape (H, W) or (H, W, C), got {img.shape}")
        if img.shape[:2] != imgs[0].shape[:2]:
            raise ValueError(
                f"image: all images must have one (H, W), got {img.shape[:2]} and {imgs[0].shape[:2]}"
            )
    f = field(
        imgs[0].shape, dst_lines, src_lines, a=a, b=b, p=p, wrap_x=wrap_x, pixel_scale=pixel_scale
    )
    assert isinstance(f, np.ndarray)
    return warp(imgs if many else imgs[0], f, wrap_x=wrap_x)


def interpolate_lines(lines0: npt.ArrayLike, lines1: npt.ArrayLike, t: float) -> np.ndarray:
    """Intermediate lines ``(1 - t) L0 + t L1`` (each endpoint), float64 ``(N, 2, 2)``."""
    l0 = _lines("lines0", lines0)
    l1 = _lines("lines1", lines1)
    if l0.shape != l1.shape:
        raise ValueError(f"lines1: shape {l1.shape} does not match lines0 {l0.shape}")
    t = _param("t", t)
    return (1.0 - t) * l0 + t * l1


def blend(
    image0: npt.ArrayLike,
    image1: npt.ArrayLike,
    lines0: npt.ArrayLike,
    lines1: npt.ArrayLike,
    t: float,
    *,
    a: float = 1.0,
    b: float = 2.0,
    p: float = 0.5,
    wrap_x: bool = False,
    pixel_scale: tuple[float, float] = (1.0, 1.0),
) -> np.ndarray:
    """The two-image morph at time ``t`` in [0, 1] (Beier & Neely's metamorphosis).

    Both images are warped to the intermediate lines ``L_t = (1 - t) L0 + t L1``
    (image 0 with ``src = L0``, image 1 with ``src = L1``) and cross-dissolved
    ``(1 - t) I0' + t I1'``. The images must have the same shape and dtype; the result has
    them too (uint8 rounded).
    """
    i0 = np.asarray(image0)
    i1 = np.asarray(image1)
    if i0.shape != i1.shape:
        raise ValueError(f"image1: shape {i1.shape} does not match image0 {i0.shape}")
    if i0.dtype != i1.dtype:
        raise TypeError(f"image1: dtype {i1.dtype} does not match image0 {i0.dtype}")
    t = _param("t", t)
    if not 0.0 <= t <= 1.0:
        raise ValueError(f"t: must be in [0, 1], got {t}")
    lt = interpolate_lines(lines0, lines1, t)
    kw: dict[str, Any] = dict(a=a, b=b, p=p, wrap_x=wrap_x, pixel_scale=pixel_scale)
    w0 = warp_by_lines(i0, lines0, lt, **kw).astype(np.float32)
    w1 = warp_by_lines(i1, lines1, lt, **kw).astype(np.float32)
    out = (1.0 - t) * w0 + t * w1
    if i0.dtype == np.uint8:
        return np.clip(np.floor(out + 0.5), 0, 255).astype(np.uint8)
    return out.astype(i0.dtype, copy=False)


# Renamed names, kept for one release (each access warns).
__getattr__ = forwarder(__name__, {"morph": "faceexpr.morph:warp_by_lines"})
