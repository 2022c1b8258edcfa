"""Expression variants of many neutral scans: every scan x template x intensity, resumable.

:func:`apply_batch` runs one task per neutral scan (:mod:`faceexpr.batch.engines`): the task
reads the scan and its landmarks (a file, or :func:`faceexpr.detect_landmarks`), makes every
template x intensity with :func:`faceexpr.apply_expression`, writes each result atomically with
:func:`faceexpr.write_scan` and returns the sha256 of the files it wrote. The parent records them
in ``manifest.json`` (:mod:`faceexpr.batch.manifest`) as each scan finishes. Run again on the
same folder, a scan whose input is unchanged and whose outputs are all on disk with the sha256 of
the manifest is skipped; everything else is (re)made, so a killed batch resumes where it stopped
and ends with the manifest an uninterrupted run writes.

Output layout: ``out_dir/<scan id>/<template>_<intensity><suffix>`` (the scan id is the file
name without its extension, unless the table gives an ``id`` column; the intensity written with
``repr``, e.g. ``smile_0.5.echo``), the templates used as ``out_dir/templates/<name>.json``,
and ``out_dir/batch-log.jsonl`` with the timings (not part of the manifest).
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import _validate as check
from .._atomic import write_atomic
from .engines import engine_name, run_tasks
from .manifest import empty_manifest, load_manifest, save_manifest, sha256_file
from .study_files import detect_options

__all__ = ["apply_batch", "synthesize_scan", "MANIFEST_NAME"]

MANIFEST_NAME = "manifest.json"
LOG_NAME = "batch-log.jsonl"
_SUFFIXES = (".echo", ".png", ".exr")


def _scan_list(scans: Any) -> list[dict[str, Any]]:
    """``[{"id", "path", "landmarks"}]`` from paths, (path, landmarks) pairs or a table."""
    if isinstance(scans, (str, os.PathLike)) or hasattr(scans, "columns"):
        from .table import _cell, _records

        cols, recs, folder = _records(scans)
        if "path" not in cols:
            raise ValueError(f"scan table: no 'path' column (it has {cols})")
        out: list[dict[str, Any]] = []
        for r in recs:
            p, lm = _cell(r.get("path")), _cell(r.get("landmarks"))
            if not p:
                raise ValueError("scan table: a row with an empty path")
            sid = _cell(r.get("id")) or Path(p).stem
            out.append(
                {"id": sid, "path": str(folder / p), "landmarks": str(folder / lm) if lm else None}
            )
    elif isinstance(scans, Sequence):
        out = []
        for s in scans:
            p, lm = (s, None) if isinstance(s, (str, os.PathLike)) else tuple(s)
            out.append(
                {"id": Path(p).stem, "path": str(p), "landmarks": None if lm is None else str(lm)}
            )
    else:
        raise TypeError(
            f"scans must be a table (CSV path, DataFrame) or a list of paths, got {type(scans).__name__}"
        )
    if not out:
        raise ValueError("scans: no scan given")
    counts = Counter(str(s["id"]) for s in out)
    dupes = sorted(i for i, c in counts.items() if c > 1)
    if dupes:
        raise ValueError(
            f"scans: the scan id(s) {dupes} occur more than once (give an 'id' column)"
        )
    for s in out:
        if not s["id"] or s["id"] in (".", "..") or "/" in s["id"] or os.sep in s["id"]:
            raise ValueError(f"scans: {s['id']!r} cannot be a folder name")
    return out


def _templates(templates: Any) -> dict[str, Any]:
    """``{name: ExpressionTemplate}`` from names, files, templates or a mapping."""
    from ..template import ExpressionTemplate

    def load(t: Any) -> ExpressionTemplate:
        if isinstance(t, ExpressionTemplate):
            return t
        if isinstance(t, (str, os.PathLike)):
            from .. import templates as builtin

            s = str(t)
            if s.lower().endswith(".json") or Path(s).is_file():
                return ExpressionTemplate.load(s)
            return builtin.load(s)
        raise TypeError(
            f"a template must be a name, a JSON path or an ExpressionTemplate, got {type(t).__name__}"
        )

    if isinstance(templates, (str, os.PathLike, ExpressionTemplate)):
        templates = [templates]
    if isinstance(templates, Mapping):
        out = {str(k): load(v) for k, v in templates.items()}
    else:
        out = {}
        for t in templates:
            tpl = load(t)
            if tpl.expression in out:
                raise ValueError(
                    f"templates: two templates named {tpl.expression!r} (pass a mapping)"
                )
            out[tpl.expression] = tpl
    if not out:
        raise ValueError("templates: none given")
    for name in out:
        if not name or "/" in name or name.startswith("."):
            raise ValueError(f"templates: {name!r} cannot be part of a file name")
    return out


def _intensities(values: Any) -> list[float]:
    vals = [values] if isinstance(values, (int, float)) else list(values)
    out = []
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
            raise TypeError(f"intensities must be numbers, got {v!r}")
        if not math.isfinite(float(v)):
            raise ValueError(f"intensities must be finite, got {v!r}")
        out.append(float(v))
    if not out:
        raise ValueError("intensities: none given")
    if len(set(out)) != len(out):
        raise ValueError(f"intensities: repeated values in {out}")
    return out


def output_name(scan_id: str, template: str, intensity: float, suffix: str) -> str:
    """The output's path relative to the output folder."""
    return f"{scan_id}/{template}_{intensity!r}{suffix}"


def _files_of(rel: str, suffix: str, out_dir: Path) -> list[str]:
    # an Echo scan with a texture is two files: the range and its .color companion
    files = [rel]
    if suffix == ".echo" and (out_dir / (rel + ".color")).exists():
        files.append(rel + ".color")
    if suffix == ".png" and (out_dir / rel).with_suffix(".texture.png").exists():
        files.append(str(Path(rel).with_suffix(".texture.png")))
    return files


def synthesize_scan(task: dict[str, Any]) -> dict[str, Any]:
    """One neutral scan: every template x intensity written; the task every engine runs.

    Returns ``{"ok": True, "input_sha256", "landmarks_sha256", "outputs": {rel: {"scan",
    "template", "intensity", "files": {rel: sha256}}}, "seconds"}`` or ``{"ok": False,
    "reason", "seconds"}`` (a missing, corrupt or faceless scan, bad landmarks, or a synthesis
    that refused the scan).
    """
    from ..exchange import read_scan, write_scan
    from ..landmarks import Landmarks
    from ..synthesis import apply_expression
    from ..template import ExpressionTemplate
    from .study_files import _landmarks_of

    t0 = time.perf_counter()
    if _still_done(task):  # resuming: this scan was finished and nothing has changed since
        return {"ok": True, "skipped": True, "seconds": time.perf_counter() - t0}
    res: dict[str, Any] = {"ok": False, "skipped": False}
    path = Path(task["path"])
    try:
        if not path.is_file():
            raise FileNotFoundError(f"missing: no file {path}")
        res["input_sha256"] = sha256_file(path)
        scan = read_scan(path)
        got = _landmarks_of(scan, {"landmarks": task["landmarks"], "detect": task["detect"]})
        if isinstance(got, dict):
            raise ValueError(got["reason"])
        lm: Landmarks = got[0]
        if task["landmarks"] is not None:
            res["landmarks_sha256"] = sha256_file(task["landmarks"])
        out_dir = Path(task["out_dir"])
        outputs = {}
        for name, tpath in task["templates"]:
            tpl = ExpressionTemplate.load(tpath)
            for k in task["intensities"]:
                rel = output_name(task["id"], name, k, task["suffix"])
                made = apply_expression(
                    scan, lm, tpl, k, method=task["method"], sides=task["sides"]
                )
                (out_dir / rel).parent.mkdir(parents=True, exist_ok=True)
                write_scan(made, out_dir / rel)
                files = _files_of(rel, task["suffix"], out_dir)
                outputs[rel] = {
                    "scan": task["id"],
                    "template": name,
                    "intensity": k,
                    "files": {f: sha256_file(out_dir / f) for f in files},
                }
        res.update(ok=True, outputs=outputs)
    except (OSError, ValueError) as e:
        msg = str(e)
        if isinstance(e, ValueError) and msg.split(":")[0] not in ("no face", "landmarks"):
            msg = f"corrupt or unusable: {msg}"
        res.update(ok=False, reason=msg)
    res["seconds"] = time.perf_counter() - t0
    return res


def _versions() -> dict[str, str]:
    from .. import __version__

    return {"faceexpr": __version__, "numpy": np.__version__, "python": platform.python_version()}


def _recorded(
    manifest: dict[str, Any], scan: dict[str, Any], rels: list[str]
) -> dict[str, Any] | None:
    """What the manifest says of a finished scan, or None when it is not recorded as finished.

    Only dictionary look-ups: hashing the files is left to the task (:func:`_still_done`), so it
    is spread over the workers instead of done one file at a time here.
    """
    rec = manifest["inputs"].get(scan["id"])
    if rec is None or rec.get("path") != scan["path"] or rec.get("landmarks") != scan["landmarks"]:
        return None
    outs = {rel: manifest["outputs"].get(rel) for rel in rels}
    if any(v is None for v in outs.values()):
        return None
    return {"input": rec, "outputs": outs}


def _still_done(task: dict[str, Any]) -> bool:
    """The scan's input and landmarks are the recorded ones and every output file is on disk
    with its recorded sha256."""
    rec = task["recorded"]
    if rec is None:
        return False
    out_dir = Path(task["out_dir"])
    want = [(Path(task["path"]), rec["input"]["sha256"])]
    if task["landmarks"] is not None:
        want.append((Path(task["landmarks"]), rec["input"].get("landmarks_sha256")))
    for entry in rec["outputs"].values():
        want.extend((out_dir / f, sha) for f, sha in entry["files"].items())
    return all(p.is_file() and sha256_file(p) == sha for p, sha in want)


def apply_batch(
    scans: Any,
    templates: Any,
    intensities: Any,
    out_dir: str | os.PathLike[str],
    *,
    method: str = "surface",
    sides: str | None = None,
    suffix: str = ".echo",
    engine: Any = None,
    workers: int | None = None,
    passes: int = 4,
    rule: bool | str = "auto",
    resume: bool = True,
    checkpoint_seconds: float = 2.0,
    progress: bool = True,
) -> dict[str, Any]:
    """Put every template at every intensity on every neutral scan; resumable, with a manifest.

    Parameters
    ----------
    scans : table or sequence
        A CSV path or DataFrame with a ``path`` column (optional ``landmarks``, ``id``), or a list
        of scan paths, or of ``(scan path, landmarks path)`` pairs. Scans without a landmarks
        file get :func:`faceexpr.detect_landmarks` (options ``passes``, ``rule``).
    templates : name, path, ExpressionTemplate, a sequence of them, or {name: template}
        Built-in names (:func:`faceexpr.templates.names`), template JSON files or objects.
    intensities : float or sequence of float
        Each one a separate output (finite, distinct).
    out_dir : path
        The output folder (made if needed); it holds ``manifest.json``.
    method : {"surface", "paper"}
        The synthesis method of :func:`faceexpr.apply_expression` (its defaults otherwise).
    sides : {"both", "template", "rigid"}, optional
        How the targets reach each head's points (:func:`faceexpr.apply_expression`); None:
        the method's default. Recorded in the manifest, so a batch resumed with another value
        (or made before the option existed) is refused rather than mixed.
    suffix : {".echo", ".png", ".exr"}
        Output format, by :func:`faceexpr.write_scan`'s extensions. Echo (the default) and
        PNG files are the same bytes on every run; the EXR writer today orders its header
        attributes differently from process to process, so EXR outputs resume correctly but
        their sha256 differ between runs.
    engine, workers
        Where the tasks run (:mod:`faceexpr.batch.engines`): a local process pool of ``workers``
        (default the cores), ``"serial"``, or Dask (a Client or a scheduler address).
    resume : bool
        Skip the scans already done (input sha256 and every output's sha256 as in the
        manifest). False starts a new manifest (existing outputs are overwritten).
    checkpoint_seconds : float
        The manifest is rewritten after a finished scan when this long has passed since the
        last write (0: after every scan); always at the end. A kill loses at most this much
        work, made again on resume.
    progress : bool
        A tqdm progress bar on stderr.

    Returns
    -------
    dict
        The manifest as written (see :mod:`faceexpr.batch.manifest`); failed scans are under
        ``"failed"`` with their reason, and left out of ``"outputs"``.

    Raises
    ------
    ValueError
        Bad arguments; an existing manifest in ``out_dir`` made with other parameters or
        versions (resume into a new folder, or ``resume=False``).
    TypeError
        Arguments of the wrong type.
    """
    rows = _scan_list(scans)
    detect_options(passes, rule)
    tpls = _templates(templates)
    ks = _intensities(intensities)
    if method not in ("surface", "paper"):
        raise ValueError(f"method must be 'surface' or 'paper', got {method!r}")
    from ..synthesis.api import DEFAULTS
    from ..synthesis.targets import SIDES

    sides = DEFAULTS[method]["sides"] if sides is None else check.choice("sides", sides, SIDES)
    if suffix not in _SUFFIXES:
        raise ValueError(f"suffix must be one of {_SUFFIXES}, got {suffix!r}")
    engine_name(engine)
    out = Path(out_dir)
    (out / "templates").mkdir(parents=True, exist_ok=True)
    tpl_files = []
    for name, tpl in tpls.items():
        p = out / "templates" / f"{name}.json"
        write_atomic(
            p, (json.dumps(tpl.to_json(), sort_keys=True, allow_nan=False) + "\n").encode()
        )
        tpl_files.append((name, str(p)))
    detect = detect_options(passes, rule)
    params = {
        "method": method,
        "sides": sides,
        "suffix": suffix,
        "intensities": ks,
        "templates": {n: sha256_file(p) for n, p in tpl_files},
        "detect": detect,
    }
    manifest = _start_manifest(out / MANIFEST_NAME, params, resume)
    expected = {
        s["id"]: [output_name(s["id"], n, k, suffix) for n in tpls for k in ks] for s in rows
    }
    tasks = [
        {
            **s,
            "recorded": _recorded(manifest, s, expected[s["id"]]),
            "detect": detect,
            "templates": tpl_files,
            "intensities": ks,
            "method": method,
            "sides": sides,
            "suffix": suffix,
            "out_dir": str(out),
        }
        for s in rows
    ]
    save_manifest(manifest, out / MANIFEST_NAME)
    checkpoint = _Checkpoint(out / MANIFEST_NAME, checkpoint_seconds)
    from tqdm import tqdm

    name = engine_name(engine)
    with tqdm(total=len(rows), desc="apply-batch", unit="scan", disable=not progress) as bar:
        for i, res in run_tasks(synthesize_scan, tasks, engine=engine, workers=workers):
            bar.update(1)
            if res.get("skipped"):
                continue
            _record(manifest, rows[i], expected[rows[i]["id"]], res)
            checkpoint.maybe_save(manifest)
            _log(out / LOG_NAME, rows[i]["id"], res, name)
    checkpoint.save(manifest)
    return manifest


class _Checkpoint:
    """Rewrites the manifest at most every ``seconds`` (and at least 10 x the time one write
    took, so a manifest of a million outputs does not eat the batch); 0 = after every scan.
    Scans finished after the last write are made again on resume, to the same bytes."""

    def __init__(self, path: Path, seconds: float) -> None:
        self.path, self.seconds = path, seconds
        self.last, self.cost = time.monotonic(), 0.0

    def maybe_save(self, manifest: dict[str, Any]) -> None:
        if time.monotonic() - self.last >= max(self.seconds, 10.0 * self.cost):
            self.save(manifest)

    def save(self, manifest: dict[str, Any]) -> None:
        t0 = time.monotonic()
        save_manifest(manifest, self.path)
        self.last = time.monotonic()
        self.cost = self.last - t0 if self.seconds > 0 else 0.0


def _start_manifest(path: Path, params: dict[str, Any], resume: bool) -> dict[str, Any]:
    old = load_manifest(path) if resume else None
    fresh = empty_manifest(params, _versions())
    if old is None:
        return fresh
    for key in ("parameters", "versions"):
        if old[key] != fresh[key]:
            raise ValueError(
                f"{path}: the batch there was made with other {key} ({old[key]} vs now "
                f"{fresh[key]}); use another output folder or resume=False"
            )
    return old


def _record(
    manifest: dict[str, Any], scan: dict[str, Any], rels: list[str], res: dict[str, Any]
) -> None:
    sid = scan["id"]
    for rel in rels:  # the scan's outputs (the parameters, hence the names, are those recorded)
        manifest["outputs"].pop(rel, None)
    if not res["ok"]:
        manifest["inputs"].pop(sid, None)
        manifest["failed"][sid] = res["reason"]
        return
    manifest["failed"].pop(sid, None)
    rec = {"path": scan["path"], "sha256": res["input_sha256"]}
    if scan["landmarks"] is not None:
        rec.update(landmarks=scan["landmarks"], landmarks_sha256=res["landmarks_sha256"])
    manifest["inputs"][sid] = rec
    manifest["outputs"].update(res["outputs"])


def _log(path: Path, sid: str, res: dict[str, Any], engine: str) -> None:
    # the timings live outside the manifest, so the manifest stays the same from run to run
    line = json.dumps({"scan": sid, "ok": res["ok"], "seconds": res["seconds"], "engine": engine})
    with open(path, "a", encoding="utf-8") as f:
        f.write(line + "\n")
