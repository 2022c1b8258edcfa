"""Pictures and videos: PNG, animated GIF (Pillow) and H.264 MP4 (imageio-ffmpeg).

Images are ``(height, width, 3)`` uint8, row 0 on top. Every writer is atomic (a temporary file
beside the target, then :func:`os.replace`) and returns the path written.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import _validate as check
from .._atomic import write_atomic, write_via_tempfile

__all__ = ["as_rgb_image", "png_bytes", "write_gif", "write_mp4", "write_png"]


def as_rgb_image(img: Any, name: str) -> np.ndarray:
    """``img`` as an ``(h, w, 3)`` uint8 array (grey ``(h, w)`` replicated); errors name ``name``."""
    a = np.asarray(img)
    if a.dtype != np.uint8:
        raise TypeError(f"{name} must be uint8, got dtype {a.dtype}")
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"{name} must have shape (h, w, 3), got {a.shape}")
    return a


def png_bytes(image: np.ndarray) -> bytes:
    """PNG encoding of an ``(h, w, 3)`` uint8 image."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(as_rgb_image(image, "image")).save(buf, format="PNG")
    return buf.getvalue()


def write_png(image: np.ndarray, path: str | os.PathLike[str]) -> Path:
    """Write an ``(h, w, 3)`` uint8 image as PNG (atomically). Returns the path."""
    return write_atomic(check.path("path", path), png_bytes(image))


def write_gif(
    frames: Sequence[np.ndarray], path: str | os.PathLike[str], *, fps: float = 15.0, loop: int = 0
) -> Path:
    """Write frames as an animated GIF with Pillow (atomically; ``loop=0`` repeats forever).

    ``frames`` are ``(h, w, 3)`` uint8 images of one size. Returns the path.
    """
    from PIL import Image

    imgs = [as_rgb_image(f, f"frames[{i}]") for i, f in enumerate(frames)]
    if not imgs:
        raise ValueError("frames must not be empty")
    if any(im.shape != imgs[0].shape for im in imgs):
        raise ValueError(f"frames must all have one shape, got {sorted({im.shape for im in imgs})}")
    fps = check.real("fps", fps, min=0.0, min_open=True)
    loop = check.integer("loop", loop, min=0, max=65535)  # the GIF loop count is 16-bit
    p = check.path("path", path)
    pils = [Image.fromarray(im) for im in imgs]
    duration = max(20, round(1000.0 / fps))

    def write(tmp: str) -> None:
        pils[0].save(
            tmp, format="GIF", save_all=True, append_images=pils[1:], duration=duration, loop=loop
        )

    return write_via_tempfile(p, write, ".gif")


def write_mp4(
    frames: Sequence[np.ndarray],
    path: str | os.PathLike[str],
    *,
    fps: float = 30.0,
    quality: int = 7,
) -> Path:
    """Write frames as an H.264 MP4 (atomically). Needs ``imageio-ffmpeg`` (``pip install imageio-ffmpeg``).

    Odd sizes are padded by one edge pixel (yuv420p needs even sides). Returns the path.

    Raises
    ------
    ImportError
        When imageio-ffmpeg is not installed.
    """
    try:
        import imageio_ffmpeg
    except ImportError as e:
        raise ImportError(
            "write_mp4 needs imageio-ffmpeg: pip install imageio-ffmpeg (or use write_gif)"
        ) from e
    imgs = [as_rgb_image(f, f"frames[{i}]") for i, f in enumerate(frames)]
    if not imgs:
        raise ValueError("frames must not be empty")
    if any(im.shape != imgs[0].shape for im in imgs):
        raise ValueError("frames must all have one shape")
    fps = check.real("fps", fps, min=0.0, min_open=True)
    quality = check.integer("quality", quality, min=0, max=10)  # imageio-ffmpeg's scale
    p = check.path("path", path)
    h, w = imgs[0].shape[:2]
    ph, pw = h + h % 2, w + w % 2

    def write(tmp: str) -> None:
        gen = imageio_ffmpeg.write_frames(
            tmp,
            (pw, ph),
            fps=fps,
            quality=quality,
            macro_block_size=1,
            pix_fmt_out="yuv420p",
            output_params=["-f", "mp4"],
        )
        gen.send(None)
        for im in imgs:
            gen.send(
                np.ascontiguousarray(np.pad(im, ((0, ph - h), (0, pw - w), (0, 0)), mode="edge"))
            )
        gen.close()

    return write_via_tempfile(p, write, ".mp4")
