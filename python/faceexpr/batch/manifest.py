"""The batch manifest: what went in, with which settings and versions, and the sha256 of every output.

``manifest.json`` in the output folder, rewritten atomically as scans finish (see
``checkpoint_seconds`` of :func:`faceexpr.batch.apply_batch`), so a killed batch leaves a
manifest of the work done. Its content depends only on the inputs, the
parameters and the versions: no timestamps, no host names, no timings (those go to
``batch-log.jsonl`` beside it), keys sorted, outputs keyed by their path relative to the output
folder. A batch run to the end, at once or resumed after a crash, on any engine, therefore
leaves the same bytes. Layout (format version 1)::

    {
        "format": "faceexpr.batch-manifest",
        "version": 1,
        "parameters": {...},  # what apply_batch was asked to do
        "versions": {"faceexpr": ..., "numpy": ...},
        "inputs": {
            "<scan id>": {"path": ..., "sha256": ..., "landmarks": ..., "landmarks_sha256": ...}
        },
        "outputs": {
            "<relative path>": {
                "scan": ...,
                "template": ...,
                "intensity": ...,
                "sha256": ...,
                "bytes": ...,
                "files": {"<rel>": "<sha256>"},
            }
        },
        "failed": {"<scan id>": "<reason>"},
    }
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from .._atomic import write_atomic

__all__ = ["FORMAT", "VERSION", "sha256_file", "load_manifest", "save_manifest", "empty_manifest"]

FORMAT = "faceexpr.batch-manifest"
VERSION = 1


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def empty_manifest(parameters: dict[str, Any], versions: dict[str, str]) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "version": VERSION,
        "parameters": parameters,
        "versions": versions,
        "inputs": {},
        "outputs": {},
        "failed": {},
    }


def load_manifest(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The manifest at ``path``, or None when there is none.

    Raises
    ------
    ValueError
        The file is not a faceexpr batch manifest of a known version (the message says which).
    """
    p = Path(path)
    if not p.exists():
        return None
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{p}: not a JSON manifest ({e})") from e
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise ValueError(f"{p}: not a faceexpr batch manifest (format {FORMAT!r})")
    if obj.get("version") != VERSION:
        raise ValueError(
            f"{p}: manifest version {obj.get('version')!r}, this faceexpr reads {VERSION}"
        )
    for key in ("parameters", "versions", "inputs", "outputs", "failed"):
        if not isinstance(obj.get(key), dict):
            raise ValueError(f"{p}: manifest key {key!r} missing or not an object")
    return obj


def dumps(manifest: dict[str, Any]) -> bytes:
    """The manifest's canonical bytes (sorted keys, 1-space indent, final newline)."""
    return (json.dumps(manifest, sort_keys=True, indent=1, allow_nan=False) + "\n").encode("utf-8")


def save_manifest(manifest: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write the manifest atomically (its old content or the new one, never half)."""
    return write_atomic(Path(path), dumps(manifest))
