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

# Both children: the atomic writer's os module replaced by one that SIGKILLs the process just
# before its k-th file-system call (even k) or just after it (odd k), counting the calls.
KILL_AT_CALL_K = textwrap.dedent(
    """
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
    """
)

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
    {kill_at_call_k}
    fx.write_scan(fx.Scan(r + 5.0, g, 255 - tex), target)
    print("calls", calls[0])
    """
).replace("{kill_at_call_k}\n", KILL_AT_CALL_K)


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


# Every other writer, killed before and after each file-system call of its atomic write. WRITERS
# is run by the test (the old and new reference files) and by the child (the killed write).
WRITERS = textwrap.dedent(
    """
    import numpy as np
    import faceexpr as fx
    from faceexpr.templates import load, names, reference_head

    def write(case, version, folder):
        g = fx.CylGrid.full_circle(32, 24, 1.0)
        r = np.full(g.shape, 80.0 + 5.0 * version, np.float32)
        tex = np.full(g.shape + (3,), 100 + 50 * version, np.uint8)
        scan = fx.Scan(r, g, tex)
        if case in ("s.exr", "s.png", "s.echo"):
            return fx.write_scan(scan, folder / case)
        if case in ("t.png", "t.sgi", "t.ppm"):
            return fx.write_texture(tex, folder / case)
        if case in ("m.ply", "m.obj"):
            return fx.write_mesh(scan.to_mesh(), folder / case)
        if case == "m.glb":
            return fx.exchange.write_glb(folder / case, scan.to_mesh())
        if case == "a.gif":
            return fx.exchange.write_gif([tex, 255 - tex], folder / case)
        if case == "lm.json":
            lm = reference_head()
            lm.xyz[0, 0] += version
            return lm.save(folder / case)
        if case == "tpl.json":
            t = load(names()[0])
            t.delta[0, 0] += version
            return t.save(folder / case)
        raise KeyError(case)
    """
)
CHILD_ANY = WRITERS + textwrap.dedent(
    """
    import os, signal, sys
    from pathlib import Path
    from faceexpr import _atomic

    case, folder, k = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
    {kill_at_call_k}
    write(case, 1, folder)
    print("calls", calls[0])
    """
).replace("{kill_at_call_k}\n", KILL_AT_CALL_K)
CASES = ["s.exr", "s.png", "t.png", "t.sgi", "t.ppm", "m.ply", "m.obj"]
CASES += ["m.glb", "a.gif", "lm.json", "tpl.json"]


def _files(folder: Path) -> dict[str, str]:
    """Digest of every non-temporary file in ``folder``."""
    return {p.name: _digest(p) for p in folder.iterdir() if not p.name.startswith(".")}


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_every_writer_killed_at_any_step_leaves_old_or_new_files(tmp_path, case):
    namespace: dict = {}
    exec(WRITERS, namespace)
    refs = {}
    for version in (0, 1):
        d = tmp_path / f"ref{version}"
        d.mkdir()
        namespace["write"](case, version, d)
        refs[version] = _files(d)
    assert refs[0] != refs[1], "the two versions must differ to tell them apart"
    script = tmp_path / "child.py"
    script.write_text(CHILD_ANY)
    k, killed = 0, 0
    while True:
        work = tmp_path / f"k{k}"
        work.mkdir()
        namespace["write"](case, 0, work)
        res = subprocess.run(
            [sys.executable, str(script), case, str(work), str(k)], capture_output=True, text=True
        )
        got = _files(work)
        assert got.keys() == refs[0].keys(), f"k={k}: files {sorted(got)}"
        for name, digest in got.items():
            assert digest in (refs[0][name], refs[1][name]), f"k={k}: {name} is neither old nor new"
        if res.returncode != -9:  # ran to the end: every call has been tried
            assert res.returncode == 0, res.stderr[-2000:]
            assert got == refs[1]
            break
        killed += 1
        k += 1
    assert killed >= 2  # at least killed before and after the final replace


def _state(*objs) -> str:
    """A digest of every array (and plain value) held by the objects: inputs before and after."""
    h = hashlib.sha256()

    def feed(v):
        if isinstance(v, np.ndarray):
            h.update(str((v.dtype, v.shape)).encode() + np.ascontiguousarray(v).tobytes())
        elif isinstance(v, dict):
            for k in sorted(v, key=str):
                h.update(str(k).encode())
                feed(v[k])
        elif isinstance(v, (list, tuple)):
            for x in v:
                feed(x)
        elif hasattr(v, "__dict__") or hasattr(v, "__dataclass_fields__"):
            fields = getattr(v, "__dataclass_fields__", None) or vars(v)
            for k in sorted(fields):
                h.update(k.encode())
                feed(getattr(v, k))
        else:
            h.update(repr(v).encode())

    for o in objs:
        feed(o)
    return h.hexdigest()


@pytest.mark.slow
def test_synthesis_landmarks_and_geometry_calls_do_not_modify_their_inputs(tmp_path):
    from faceexpr import templates

    scan, lm = fx.datasets.synthetic_head(seed=0)
    tpl = templates.load(templates.names()[0])
    mesh = scan.to_mesh()
    before = _state(scan, lm, tpl, mesh)
    calls = {
        "apply_expression paper": lambda: fx.apply_expression(scan, lm, tpl, 0.5, method="paper"),
        "animate (surface method)": lambda: list(fx.animate(scan, lm, tpl, frames=2)),
        "lookup": lambda: fx.lookup(scan, lm),
        "Landmarks.project": lambda: lm.project(scan.grid),
        "Landmarks.to_json": lambda: fx.Landmarks.from_json(lm.to_json()),
        "Landmarks.save": lambda: lm.save(tmp_path / "lm.json"),
        "ExpressionTemplate.save": lambda: tpl.save(tmp_path / "t.json"),
        "HeadFrame.from_landmarks_array": lambda: fx.HeadFrame.from_landmarks_array(lm.points()),
        "scan_from_mesh": lambda: fx.scan_from_mesh(mesh, scan.grid),
        "render_mesh": lambda: fx.render.render_mesh(mesh, size=(48, 48)),
        "write_glb": lambda: fx.exchange.write_glb(tmp_path / "m.glb", mesh),
        "write_mesh obj": lambda: fx.write_mesh(mesh, tmp_path / "m.obj"),
    }
    changed = []
    for name, call in calls.items():
        call()
        now = _state(scan, lm, tpl, mesh)
        if now != before:
            changed.append(name)
            before = now
    assert not changed, f"these calls modified their inputs: {changed}"
