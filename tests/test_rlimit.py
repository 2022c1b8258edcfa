"""No reader allocates past what it is allowed: hostile files are read in a subprocess whose
address space is capped with ``RLIMIT_AS`` (so the buffers of Pillow and trimesh count too), with
the budget raised to its cap (``max_samples=2**28``) so that the decoder really tries. Each read
must end in a typed error (FormatError / ValueError / OSError / MemoryError) or a result, and the
process must survive: an abort ("memory allocation failed"), a segfault or an uncaught exception
fails the test."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import faceexpr as fx
import numpy as np
import pytest
from test_limits import _png_claiming, _sgi_shared_line_bomb

HEADROOM = 256 << 20  # bytes of address space the child may add after its imports

CHILD = textwrap.dedent(
    """
    import resource, sys
    import numpy as np, PIL.Image, trimesh, faceexpr as fx
    # start rayon's pool and touch each reader once, so threads and lazy imports are in place
    fx.morph.field((8, 8), np.array([[[1.0, 1.0], [5.0, 2.0]]]), np.array([[[1.0, 1.0], [5.0, 2.0]]]))
    vm = int(next(l for l in open("/proc/self/status") if l.startswith("VmSize")).split()[1]) * 1024
    resource.setrlimit(resource.RLIMIT_AS, (vm + int(sys.argv[1]), vm + int(sys.argv[1])))
    for arg in sys.argv[2:]:
        reader, path, limit = arg.split("|")
        limit = int(limit) if limit else None
        try:
            getattr(fx, reader)(path, max_samples=limit)
            print(path, "read")
        except (ValueError, OSError, MemoryError) as e:  # FormatError is a ValueError
            print(path, type(e).__name__, str(e)[:200].replace("\\n", " "))
    print("survived")
    """
)


def _exr_claiming(tmp: Path, width: int, height: int) -> bytes:
    """A small faceexpr EXR (ZIP, 16 lines a chunk) whose data window and chunk count then say
    width x height, every entry of its offset table pointing at the one real chunk."""
    g = fx.CylGrid(4, 16, 0.01, 1.0)
    p = fx.write_scan(fx.Scan(np.full(g.shape, 90.0, np.float32), g), tmp / "small.exr")
    b = bytearray(p.read_bytes())
    table = next(i for i in range(len(b) - 8) if struct.unpack_from("<Q", b, i)[0] == i + 8)
    at = b.index(b"dataWindow\0box2i\0") + 21
    b[at : at + 16] = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    n = -(-height // 16)
    at = b.index(b"chunkCount\0int\0") + 19
    b[at : at + 4] = struct.pack("<i", n)
    chunk = bytes(b[table + 8 :])
    return bytes(b[:table]) + struct.pack("<Q", table + 8 * n) * n + chunk


def _ply_claiming(n: int) -> bytes:
    head = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex %d\n"
        b"property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    return head % n + b"\0" * 120


def _echo_claiming(tmp: Path, nlt: int, nlg: int) -> bytes:
    """A small Echo file whose header then says nlt x nlg samples (the data stay short)."""
    g = fx.CylGrid(4, 16, 0.01, 1.0)
    b = fx.write_scan(fx.Scan(np.full(g.shape, 90.0, np.float32), g), tmp / "small.echo")
    text = b.read_bytes()
    for key, v in ((b"NLT", nlt), (b"NLG", nlg), (b"LTMAX", nlt - 1), (b"LGMAX", nlg - 1)):
        start = text.index(b"\n" + key + b"=") + len(key) + 2
        text = text[:start] + b"%d" % v + text[text.index(b"\n", start) :]
    return text


@pytest.mark.slow
def test_hostile_files_under_an_address_space_limit_give_typed_errors(tmp_path):
    files = {
        "sgi_bomb.sgi": ("read_texture", _sgi_shared_line_bomb(16384, 16384, 3)),  # 805 MB
        "png_bomb.png": ("read_texture", _png_claiming(12000, 12000)),  # 432 MB in Pillow
        "exr_bomb.exr": ("read_scan", _exr_claiming(tmp_path, 16384, 16384)),  # 1 GiB float32
        "ply_bomb.ply": ("read_mesh", _ply_claiming(80_000_000)),  # 960 MB in trimesh
        "echo_bomb.echo": ("read_scan", _echo_claiming(tmp_path, 16384, 16384)),
    }
    args = []
    for name, (reader, data) in files.items():
        (tmp_path / name).write_bytes(data)
        for limit in ("", str(2**28)):
            args.append(f"{reader}|{tmp_path / name}|{limit}")
    # the extension's allocator (mimalloc) reserves address space 1 GiB at a time; a reserve made
    # before the limit is set would hold a bomb's buffers, and the limit would test nothing
    env = {**os.environ, "MIMALLOC_ARENA_RESERVE": "4MiB"}
    r = subprocess.run(
        [sys.executable, "-c", CHILD, str(HEADROOM), *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    out = r.stdout.splitlines()
    assert r.returncode == 0 and out[-1:] == ["survived"], (
        r.returncode,
        r.stdout,
        r.stderr[-2000:],
    )
    results = {
        Path(line.split()[0]).name + ("", "+")[i % 2]: line for i, line in enumerate(out[:-1])
    }
    print("\n".join(results.values()))
    for name in files:
        # the default budget refuses every one from the header
        assert "FormatError" in results[name], results[name]
        # the raised budget: the header is within it, so the decoder must fail in a typed way
        assert " read" not in results[name + "+"], results[name + "+"]
