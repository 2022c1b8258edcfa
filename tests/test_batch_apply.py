"""faceexpr.batch.apply_batch: outputs, the manifest, resuming after a kill, and the engines agree."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import faceexpr as fx
import numpy as np
import pytest
from batch_data import write_heads
from faceexpr.batch import apply_batch, sha256_file
from faceexpr.batch.manifest import dumps
from faceexpr.synthesis import apply_expression

TEMPLATES = ["smile", "sadness"]
KS = [0.5, 1.0]


@pytest.fixture(scope="module")
def heads(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[str, str]]:
    return write_heads(tmp_path_factory.mktemp("heads"), 4)


@pytest.fixture(scope="module")
def serial_run(heads, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("serial")
    return out, apply_batch(heads, TEMPLATES, KS, out, engine="serial", progress=False)


def test_outputs_are_the_single_scan_synthesis(heads, serial_run) -> None:
    out, m = serial_run
    assert len(m["outputs"]) == len(heads) * len(TEMPLATES) * len(KS) and m["failed"] == {}
    scan_path, lm_path = heads[1]
    ref = apply_expression(
        fx.read_scan(scan_path), fx.Landmarks.load(lm_path), fx.templates.load("sadness"), 0.5
    )
    got = fx.read_scan(out / "head1" / "sadness_0.5.echo")
    # Echo keeps radii to 2**RSHIFT um: compare with the reference written and read the same way
    fx.write_scan(ref, out / "ref.echo")
    again = fx.read_scan(out / "ref.echo")
    np.testing.assert_array_equal(got.range, again.range)
    np.testing.assert_array_equal(got.texture, again.texture)
    entry = m["outputs"]["head1/sadness_0.5.echo"]
    assert entry["files"]["head1/sadness_0.5.echo"] == sha256_file(
        out / "head1" / "sadness_0.5.echo"
    )
    assert set(entry["files"]) == {"head1/sadness_0.5.echo", "head1/sadness_0.5.echo.color"}
    assert m["inputs"]["head1"]["sha256"] == sha256_file(scan_path)
    # the manifest file is the returned one, canonical bytes, and holds no timing
    assert (out / "manifest.json").read_bytes() == dumps(m)
    assert "seconds" not in (out / "manifest.json").read_text()


def test_local_pool_equals_serial_bit_for_bit(heads, serial_run, tmp_path: Path) -> None:
    out, m = serial_run
    local = apply_batch(heads, TEMPLATES, KS, tmp_path, workers=2, progress=False)
    assert dumps(local) == dumps(m)
    for rel in m["outputs"]:
        assert (tmp_path / rel).read_bytes() == (out / rel).read_bytes()


def test_resume_skips_done_work_and_redoes_a_damaged_output(
    heads, serial_run, tmp_path: Path
) -> None:
    _, m = serial_run
    apply_batch(heads, TEMPLATES, KS, tmp_path, engine="serial", progress=False)
    log = tmp_path / "batch-log.jsonl"
    n_log = len(log.read_text().splitlines())
    again = apply_batch(heads, TEMPLATES, KS, tmp_path, engine="serial", progress=False)
    assert len(log.read_text().splitlines()) == n_log  # nothing redone
    damaged = tmp_path / "head2" / "smile_1.0.echo"
    data = bytearray(damaged.read_bytes())
    data[-1] ^= 0xFF
    damaged.write_bytes(bytes(data))
    fixed = apply_batch(heads, TEMPLATES, KS, tmp_path, engine="serial", progress=False)
    lines = [json.loads(x) for x in log.read_text().splitlines()[n_log:]]
    assert [x["scan"] for x in lines] == ["head2"]  # only the damaged scan's task ran
    assert dumps(fixed) == dumps(again) == dumps(m)
    # other parameters into the same folder: refused, not mixed
    with pytest.raises(ValueError, match="other parameters"):
        apply_batch(heads, TEMPLATES, [0.25], tmp_path, engine="serial", progress=False)


_KILLABLE = """
import sys
from faceexpr.batch import apply_batch
heads = [tuple(a.split(",")) for a in sys.argv[2:]]
apply_batch(
    heads, {templates!r}, {ks!r}, sys.argv[1], engine="serial", checkpoint_seconds=0, progress=False
)
"""


def test_a_batch_killed_half_way_resumes_to_the_same_manifest(
    heads, serial_run, tmp_path: Path
) -> None:
    _, m = serial_run
    out = tmp_path / "killed"
    code = _KILLABLE.format(templates=TEMPLATES, ks=KS)
    args = [sys.executable, "-c", code, str(out), *(f"{s},{l}" for s, l in heads)]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    manifest = out / "manifest.json"
    deadline = time.monotonic() + 120
    done = 0
    while time.monotonic() < deadline and proc.poll() is None:
        if manifest.exists():
            done = len(json.loads(manifest.read_text())["inputs"])
            if done >= 1:
                break
        time.sleep(0.02)
    assert proc.poll() is None, f"the batch ended before it could be killed: {proc.stderr.read()!r}"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    part = json.loads(manifest.read_text())
    assert 1 <= len(part["inputs"]) < len(heads), "killed half way"
    log = out / "batch-log.jsonl"
    n_before = len(log.read_text().splitlines()) if log.exists() else 0
    resumed = apply_batch(heads, TEMPLATES, KS, out, engine="serial", progress=False)
    assert manifest.read_bytes() == dumps(m)
    assert dumps(resumed) == dumps(m)
    ran = {json.loads(x)["scan"] for x in log.read_text().splitlines()[n_before:]}
    assert ran.isdisjoint(part["inputs"])  # the scans done before the kill were not redone
    assert ran | set(part["inputs"]) == {Path(s).stem for s, _ in heads}


def test_failed_inputs_are_recorded_and_the_rest_done(heads, tmp_path: Path) -> None:
    corrupt = tmp_path / "corrupt.echo"
    corrupt.write_bytes(b"\x00garbage" * 100)
    scans = [heads[0], str(tmp_path / "absent.echo"), (str(corrupt), heads[0][1])]
    m = apply_batch(scans, ["smile"], [1.0], tmp_path / "out", engine="serial", progress=False)
    assert list(m["outputs"]) == ["head0/smile_1.0.echo"]
    assert m["failed"]["absent"].startswith("missing: ")
    assert "corrupt" in m["failed"]["corrupt"]


def test_argument_errors(heads, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="occur more than once"):
        apply_batch([heads[0], heads[0]], ["smile"], [1.0], tmp_path, progress=False)
    with pytest.raises(ValueError, match="no built-in template"):
        apply_batch(heads, ["nope"], [1.0], tmp_path, progress=False)
    with pytest.raises(ValueError, match="finite"):
        apply_batch(heads, ["smile"], [float("nan")], tmp_path, progress=False)
    with pytest.raises(ValueError, match="suffix"):
        apply_batch(heads, ["smile"], [1.0], tmp_path, suffix=".ply", progress=False)
    with pytest.raises(ValueError, match="passes"):
        apply_batch(heads, ["smile"], [1.0], tmp_path, passes=0, progress=False)
    with pytest.raises(TypeError, match="engine"):
        apply_batch(heads, ["smile"], [1.0], tmp_path, engine=3.5, progress=False)
    with pytest.raises(ValueError, match="sides"):
        apply_batch(heads, ["smile"], [1.0], tmp_path, sides="left", progress=False)


def test_sides_is_recorded_and_a_resume_with_another_is_refused(
    heads, serial_run, tmp_path: Path
) -> None:
    """The default (both sides for the surface method) is in the manifest; resuming that
    folder with the template's side alone would mix two kinds of output, so it is refused."""
    out, m = serial_run
    assert m["parameters"]["sides"] == "both"
    with pytest.raises(ValueError, match="other parameters"):
        apply_batch(heads, TEMPLATES, KS, out, engine="serial", sides="template", progress=False)
    one = tmp_path / "one"
    got = apply_batch(
        heads[:1], ["smile"], [1.0], one, engine="serial", sides="template", progress=False
    )
    assert got["parameters"]["sides"] == "template"
    scan_path, lm_path = heads[0]
    ref = apply_expression(
        fx.read_scan(scan_path), fx.Landmarks.load(lm_path), fx.templates.load("smile"),
        1.0, sides="template",
    )  # fmt: skip
    fx.write_scan(ref, tmp_path / "ref.echo")
    np.testing.assert_array_equal(
        fx.read_scan(one / "head0" / "smile_1.0.echo").range,
        fx.read_scan(tmp_path / "ref.echo").range,
    )


def test_dask_local_cluster_equals_the_local_run(heads, serial_run, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    out, m = serial_run
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            env={"RAYON_NUM_THREADS": "1"},
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        d = apply_batch(heads, TEMPLATES, KS, tmp_path, engine=client, progress=False)
        address = cluster.scheduler_address
        # a scheduler address works too (a client of its own, closed after the batch)
        again = apply_batch(heads, TEMPLATES, KS, tmp_path, engine=address, progress=False)
    assert dumps(d) == dumps(m) == dumps(again)
    for rel, entry in m["outputs"].items():
        for f in entry["files"]:
            assert (tmp_path / f).read_bytes() == (out / f).read_bytes(), rel


def test_cli_apply_batch_from_a_table(heads, serial_run, tmp_path: Path, capsys) -> None:
    from faceexpr.cli import main

    table = tmp_path / "scans.csv"
    rows = "".join(f"{s},{l}\n" for s, l in heads)
    table.write_text("path,landmarks\n" + rows, encoding="utf-8")
    out = tmp_path / "out"
    argv = [
        "apply-batch",
        str(table),
        "-o",
        str(out),
        "--intensity",
        *map(str, KS),
        "--serial",
        "-q",
    ]
    argv += [a for t in TEMPLATES for a in ("--template", t)]
    assert main(argv) == 0
    assert "wrote 16 scans" in capsys.readouterr().out
    assert (out / "manifest.json").read_bytes() == dumps(serial_run[1])
