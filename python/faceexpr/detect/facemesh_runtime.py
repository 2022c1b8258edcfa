"""The MediaPipe models through LiteRT: BlazeFace (face search) and FaceMesh (468 points)."""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np


def _interpreter_class() -> Any:
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError as e:  # ModuleNotFoundError is a subclass: keep its type for the caller
        raise type(e)(
            "automatic landmarks need the LiteRT runtime: pip install 'faceexpr[landmarks]' "
            "(it brings ai-edge-litert)"
        ) from e
    return Interpreter


@functools.lru_cache(maxsize=4)
def _model(name: str, threads: int) -> Any:
    from ..datasets import mediapipe_model

    it = _interpreter_class()(model_path=str(mediapipe_model(name)), num_threads=threads)
    it.allocate_tensors()
    return it


def _run(name: str, x: np.ndarray, threads: int) -> list[np.ndarray]:
    it = _model(name, threads)
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    return [it.get_tensor(d["index"]) for d in it.get_output_details()]


@functools.lru_cache(maxsize=1)
def _anchors() -> np.ndarray:
    """BlazeFace short-range SSD anchors (896, 2): centres in [0, 1] (MediaPipe's anchor options:
    strides 8, 16, 16, 16 on 128 px; 2 anchors per cell at stride 8, 6 at stride 16; fixed size)."""
    out = []
    for stride, per_cell in ((8, 2), (16, 6)):
        n = 128 // stride
        y, x = np.mgrid[0:n, 0:n]
        c = np.stack([(x + 0.5) / n, (y + 0.5) / n], axis=-1).reshape(-1, 1, 2)
        out.append(np.repeat(c, per_cell, axis=1).reshape(-1, 2))
    return np.concatenate(out)


def _blazeface(img: np.ndarray, threads: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Best face of a 128 x 128 RGB image: (score, box (cx, cy, w, h), keypoints (6, 2)) in pixels."""
    x = (img.astype(np.float32) / 127.5 - 1.0)[None]
    outs = _run("detector", x, threads)
    reg = next(o for o in outs if o.shape[-1] == 16)[0]
    cls = next(o for o in outs if o.shape[-1] == 1)[0, :, 0]
    score = 1.0 / (1.0 + np.exp(-np.clip(cls.astype(np.float64), -100, 100)))
    k = int(np.argmax(score))
    a = _anchors()[k] * 128.0
    r = reg[k]
    box = np.array([a[0] + r[0], a[1] + r[1], r[2], r[3]], dtype=np.float64)
    kp = a + r[4:16].reshape(6, 2)
    return float(score[k]), box, kp.astype(np.float64)


def _facemesh(img: np.ndarray, threads: int) -> tuple[np.ndarray, float]:
    """468 points (x, y in crop pixels, z) and the face presence score of a 192 x 192 RGB crop."""
    x = (img.astype(np.float32) / 255.0)[None]
    outs = _run("facemesh", x, threads)
    pts = next(o for o in outs if o.size == 1404).reshape(468, 3).astype(np.float64)
    flag = float(next(o for o in outs if o.size == 1).ravel()[0])
    return pts, 1.0 / (1.0 + math.exp(-max(-100.0, min(100.0, flag))))
