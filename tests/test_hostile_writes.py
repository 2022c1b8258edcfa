"""Writers under hostile conditions: a process killed at every step of an atomic write, and
public functions that must not modify their inputs."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import faceexpr as fx
import numpy as np
import pytest

# The child writes scan B over scan A (an Echo file and its .color: two files, the backup path
# of write_many_atomic) and SIGKILLs itself just before the k-th file-system call the atomic
# writer makes, and for odd k just after it.
CHILD = textwrap.dedent(
    """
    import os, signal, sys
    import numpy as np
    import faceexpr as fx
    from faceexpr import _atomic

    target, k = sys.argv[1], int(sys.argv[2])
    g = fx.CylGrid.full_circle(64, 48, 1.0)
    r = np.full(g.shape, 80.0, np.float32)
    tex = np.full(g.shape + (3,), 200, np.uint8)
    calls = [0]
    real = {n: getattr(os, n) for n in ("replace", "link", "unlink", "fsync")}

    def wrap(name):
        def f(*a, **kw):
            calls[0] += 1
            if calls[0] == k // 2 + 1 and k % 2 == 0:
                os.kill(os.getpid(), signal.SIGKILL)
            out = real[name](*a, **kw)
            if calls[0] == k // 2 + 1 and k % 2 == 1:
                os.kill(os.getpid(), signal.SIGKILL)
            return out
        return f

    class Os:
        def __getattr__(self, n):
            return wrap(n) if n in real else getattr(os, n)

    _atomic.os = Os()
    fx.write_scan(fx.Scan(r + 5.0, g, 255 - tex), target)
    print("calls", calls[0])
    """
)


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.mark.slow
def test_a_kill_at_any_step_leaves_each_file_old_or_new_never_missing_or_partial(tmp_path):
    g = fx.CylGrid.full_circle(64, 48, 1.0)
    r = np.full(g.shape, 80.0, np.float32)
    tex = np.full(g.shape + (3,), 200, np.uint8)
    # the two complete versions of both files
    ref = tmp_path / "ref"
    ref.mkdir()
    fx.write_scan(fx.Scan(r + 5.0, g, 255 - tex), ref / "new.echo")
    # the Echo header carries the write time, so the new .echo is recognised by content below
    new_color = _digest(ref / "new.echo.color")
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    # how many calls one write makes (a run with no kill)
    work = tmp_path / "w0"
    work.mkdir()
    fx.write_scan(fx.Scan(r, g, tex), work / "head.echo")
    out = subprocess.run(
        [sys.executable, str(script), str(work / "head.echo"), "10000"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    n_calls = int(out.stdout.split()[-1])
    assert n_calls >= 6  # fsync x2, link x2 (backups), replace x2, unlink of the backups
    killed = 0
    for k in range(2 * n_calls):
        work = tmp_path / f"k{k}"
        work.mkdir()
        target = work / "head.echo"
        fx.write_scan(fx.Scan(r, g, tex), target)
        old = {_digest(target), _digest(work / "head.echo.color")}
        res = subprocess.run(
            [sys.executable, str(script), str(target), str(k)], capture_output=True
        )
        killed += res.returncode == -9
        for name in ("head.echo", "head.echo.color"):
            assert (work / name).is_file(), f"k={k}: {name} is missing after the kill"
        color = _digest(work / "head.echo.color")
        assert color in old or color == new_color, f"k={k}: .color is neither old nor new"
        # the .echo is the old file or a complete new one (all samples 85 mm)
        s = fx.read_scan(target)
        if _digest(target) not in old:
            assert np.all(s.range == 85.0), f"k={k}: .echo is neither old nor new"
        assert s.texture is not None
    assert killed == 2 * n_calls  # every run was really killed mid-write


def _frozen(*arrays):
    """Read-only copies: a function writing into its input then raises instead of passing."""
    out = []
    for a in arrays:
        a = np.array(a)
        a.flags.writeable = False
        out.append(a)
    return out


def _same(a, b) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_public_functions_do_not_modify_their_inputs(tmp_path):
    rng = np.random.default_rng(3)
    g = fx.CylGrid.full_circle(48, 32, 2.0)
    r = (90 + rng.normal(0, 3, g.shape)).astype(np.float32)
    r[3, 4] = np.nan
    tex = rng.integers(0, 256, g.shape + (3,), dtype=np.uint8)
    r0, t0 = r.copy(), tex.copy()
    fr, ft = _frozen(r, tex)
    scan = fx.Scan(fr, g, ft, {"k": "v"})
    scan.points()
    scan.normals()
    mesh = scan.to_mesh()
    pts = _frozen(rng.normal(0, 50, (20, 3)))[0]
    p0 = pts.copy()
    scan.locate(pts)
    cols, rows = _frozen(rng.uniform(0, 47, 30), rng.uniform(0, 31, 30))
    c0, w0 = cols.copy(), rows.copy()
    scan.sample(cols, rows)
    scan.sample_texture(cols, rows)
    fx.write_scan(scan, tmp_path / "s.exr")
    fx.write_scan(scan, tmp_path / "s.echo")
    fx.write_scan(scan, tmp_path / "s.png")
    fx.write_texture(ft, tmp_path / "t.sgi")
    fx.write_mesh(mesh, tmp_path / "m.ply")
    lines = _frozen(
        np.array([[[10.0, 10.0], [20.0, 12.0]]]), np.array([[[11.0, 10.0], [21.0, 14.0]]])
    )
    l0 = [x.copy() for x in lines]
    field = fx.morph.field(g.shape, lines[0], lines[1])
    fx.morph.warp(fr, field)
    assert _same(fr, r0) and _same(ft, t0) and _same(pts, p0)
    assert _same(cols, c0) and _same(rows, w0)
    assert all(_same(a, b) for a, b in zip(lines, l0))
    assert scan.meta == {"k": "v"}


def test_scan_checks_assignment_like_construction():
    g = fx.CylGrid.full_circle(8, 4, 1.0)
    s = fx.Scan(np.zeros(g.shape, np.float32), g)
    with pytest.raises(ValueError, match=r"Scan.range has shape \(4, 9\)"):
        s.range = np.zeros((4, 9), np.float32)
    with pytest.raises(TypeError, match="Scan.range must be a float array"):
        s.range = np.zeros(g.shape, np.int32)
    with pytest.raises(TypeError, match="Scan.texture must be uint8"):
        s.texture = np.zeros(g.shape + (3,), np.float32)
    with pytest.raises(ValueError, match="Scan.texture has shape"):
        s.texture = np.zeros((4, 8, 4), np.uint8)
    with pytest.raises(TypeError, match="Scan.meta must be a dict"):
        s.meta = [("a", 1)]
    with pytest.raises(TypeError, match="Scan.grid must be a CylGrid"):
        s.grid = (8, 4, 1.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="make a new Scan"):
        s.grid = fx.CylGrid.full_circle(9, 4, 1.0)
    with pytest.raises(AttributeError, match="no attribute 'rnage'"):
        s.rnage = 1
    # a good assignment is normalised as in the constructor: float64 -> float32, C order
    s.range = np.ones(g.shape, np.float64)
    assert s.range.dtype == np.float32 and s.range.flags.c_contiguous
    s.texture = np.zeros(g.shape + (3,), np.uint8)
    s.texture = None
    s.grid = fx.CylGrid(8, 4, 0.5, 2.0)  # same shape: allowed
    assert s.grid.dy == 2.0
    # copies, pickles and dataclasses.replace still work
    import dataclasses
    import pickle

    assert pickle.loads(pickle.dumps(s)).grid == s.grid
    assert dataclasses.replace(s, meta={"a": 1}).meta == {"a": 1}
    assert s.copy().range.dtype == np.float32
    assert os.environ is not None
