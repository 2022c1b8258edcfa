"""faceexpr.batch: a study from a table of scan files, QC rows, failures reported and skipped."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import faceexpr as fx
import numpy as np
import pytest
from batch_data import write_study
from faceexpr.batch import build_study, frame_residuals, read_table
from faceexpr.landmarks import RIGID_CODES, SCHEME
from faceexpr.template import build_template


@pytest.fixture(scope="module")
def study_files(tmp_path_factory: pytest.TempPathFactory):
    return write_study(tmp_path_factory.mktemp("study"))


def _append_rows(
    table: Path, rows: list[dict[str, str]], dest: Path, *, absolute: bool = False
) -> Path:
    with open(table, newline="", encoding="utf-8") as f:
        old = list(csv.DictReader(f))
    if absolute:  # the old rows' paths made absolute, so the new table can live anywhere
        for r in old:
            r.update(
                path=str(table.parent / r["path"]), landmarks=str(table.parent / r["landmarks"])
            )
    with open(dest, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(old[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(old + rows)
    return dest


def _row(subject: str, trial: str, path: Path, landmarks: Path | str = "") -> dict[str, str]:
    return {
        "subject": subject,
        "trial": trial,
        "expression": "neutral",
        "path": str(path),
        "landmarks": str(landmarks),
    }


def test_points_and_template_equal_the_in_memory_study(study_files) -> None:
    table, points = study_files
    built = build_study(table, engine="serial", progress=False)
    assert built.failures == []
    assert len(built.study) == len(points)
    ref = fx.Study()  # the same points added by hand
    for (s, t, e), p in points.items():
        ref.add(s, t, e, p)
        np.testing.assert_array_equal(built.study.points(s, t, e), p)
    a, b = build_template(built.study, "smile"), build_template(ref, "smile")
    np.testing.assert_array_equal(a.delta, b.delta)
    # the QC rows: one per table row, in table order, landmarks from the files
    assert [q["row"] for q in built.qc] == list(range(len(points)))
    assert {q["landmarks_source"] for q in built.qc} == {"file"}
    assert all(q["missing_points"] == 0 and q["seconds"] >= 0 for q in built.qc)
    assert built.study.qc is built.qc


def test_study_from_files_classmethod_and_local_pool_agree(study_files) -> None:
    table, points = study_files
    st = fx.Study.from_files(table, workers=2, progress=False)
    serial = build_study(table, engine="serial", progress=False)
    for key in points:
        np.testing.assert_array_equal(st.points(*key), serial.study.points(*key))
    assert st.qc is not None
    strip = [{k: v for k, v in q.items() if k != "seconds"} for q in st.qc]
    assert strip == [{k: v for k, v in q.items() if k != "seconds"} for q in serial.qc]


def test_corrupt_missing_and_bad_landmarks_are_reported_and_skipped(
    study_files, tmp_path: Path
) -> None:
    table, points = study_files
    folder = table.parent
    (tmp_path / "corrupt.echo").write_bytes(b"Cyberware Echo? no: just bytes\n" * 40)
    good = folder / "s0_t0_neutral.echo"
    truncated = tmp_path / "truncated.echo"
    truncated.write_bytes(good.read_bytes()[:5000])  # a real header, the samples cut off
    (tmp_path / "bad.json").write_text("{not json", encoding="utf-8")
    extra = [
        _row("9", "0", tmp_path / "corrupt.echo"),
        _row("9", "1", truncated),
        _row("9", "2", tmp_path / "nowhere.echo"),
        _row("9", "3", good, tmp_path / "bad.json"),
    ]
    t2 = _append_rows(table, extra, tmp_path / "study.csv")
    for r in extra:  # absolute paths in the new table, relative ones kept for the old rows
        assert Path(r["path"]).is_absolute()
    shutil.copy(table, tmp_path / "unused.csv")
    built = build_study(t2, base=folder, engine="serial", progress=False)
    assert len(built.study) == len(points)  # the good scans are all there
    reasons = {q["trial"]: q["reason"] for q in built.failures}
    assert set(reasons) == {"0", "1", "2", "3"}
    assert reasons["0"].startswith("corrupt: ") and "corrupt.echo" in reasons["0"]
    assert reasons["1"].startswith("corrupt: ")
    assert reasons["2"].startswith("missing: ") and "nowhere.echo" in reasons["2"]
    assert reasons["3"].startswith("landmarks: ")
    assert "9" not in built.study.subjects


def test_a_faceless_scan_is_reported_and_skipped(study_files, tmp_path: Path) -> None:
    pytest.importorskip("ai_edge_litert", reason="faceexpr[landmarks] not installed")
    table, points = study_files
    g = fx.CylGrid.full_circle(256, 256, 1.0)
    fx.write_scan(fx.Scan(np.full(g.shape, 90.0, np.float32), g), tmp_path / "sphere.echo")
    t2 = _append_rows(
        table,
        [_row("0", "7", tmp_path / "sphere.echo")],
        tmp_path / "study.csv",
    )
    built = build_study(t2, base=table.parent, engine="serial", progress=False)
    (bad,) = built.failures
    assert bad["reason"].startswith("no face: ") and "score" in bad["reason"]
    assert len(built.study) == len(points)


def test_table_errors_name_the_problem(tmp_path: Path) -> None:
    p = tmp_path / "t.csv"
    p.write_text("subject,trial,path\n1,1,a.echo\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"missing column\(s\) \['expression'\]"):
        read_table(p)
    p.write_text("subject,trial,expression,path\n1,1,neutral,a\n1,1,neutral,b\n", encoding="utf-8")
    with pytest.raises(ValueError, match="rows 1 and 2"):
        read_table(p)
    p.write_text("subject,trial,expression,path\n1,,neutral,a\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"row 1: empty \['trial'\]"):
        read_table(p)
    with pytest.raises(FileNotFoundError):
        read_table(tmp_path / "none.csv")
    with pytest.raises(TypeError, match="CSV path or a pandas DataFrame"):
        read_table(42)
    with pytest.raises(ValueError, match="rule must be"):
        build_study(p, rule="sometimes", progress=False)


def test_dataframe_table_and_parquet_tables(study_files, tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    pq = pytest.importorskip("pyarrow.parquet")
    table, points = study_files
    df = pd.read_csv(table)  # trial and subject become integers: still the same identifiers
    built = build_study(df, base=table.parent, engine="serial", progress=False)
    assert len(built.study) == len(points) and not built.failures
    pts, qc = built.save_tables(tmp_path / "points.parquet", tmp_path / "qc.parquet")
    back = pq.read_table(pts).to_pandas()
    assert len(back) == len(points) * len(SCHEME)
    np.testing.assert_array_equal(
        back[(back.subject == "1") & (back.trial == "0") & (back.expression == "smile")][
            ["x", "y", "z"]
        ].to_numpy(),
        points[("1", "0", "smile")],
    )
    assert list(pq.read_table(qc).to_pandas()["status"]) == ["ok"] * len(points)
    _, qcsv = built.save_tables(tmp_path / "points.csv", tmp_path / "qc.csv")
    with open(qcsv, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[0]["frame_residual_mm"]) == built.qc[0]["frame_residual_mm"]  # repr: all bits


def _rigid_motion(p: np.ndarray, deg: float, t: np.ndarray) -> np.ndarray:
    a = np.radians(deg)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return p @ R.T + t


def test_frame_residual_is_zero_for_rigid_copies_and_flags_a_moved_point() -> None:
    head = fx.templates.reference_head().xyz
    ridx = SCHEME.indices(RIGID_CODES)
    pts = {
        ("a", str(t), "neutral"): _rigid_motion(head, 7.0 * t, np.array([t, 2.0, -t]))
        for t in range(4)
    }
    res = frame_residuals(pts)
    assert max(res.values()) < 1e-9
    moved = pts[("a", "2", "neutral")].copy()
    moved[ridx[0]] += [0.0, 6.0, 0.0]  # one earlobe attachment 6 mm off
    pts[("a", "2", "neutral")] = moved
    res = frame_residuals(pts)
    assert max(res, key=lambda k: res[k]) == ("a", "2", "neutral")
    # the subject's mean takes 1/4 of the 6 mm (4 scans), so the point is 4.5 mm from it; the
    # rigid fit spreads part of that over the other points: the RMS is below 4.5 / sqrt(K)
    assert 0.5 < res[("a", "2", "neutral")] < 4.5 / np.sqrt(len(ridx))
    few = head.copy()
    few[ridx[2:]] = np.nan  # two rigid points only: no fit
    assert frame_residuals({("b", "0", "neutral"): few})[("b", "0", "neutral")] is None


def test_cli_study_build_writes_template_tables_and_report(
    study_files, tmp_path: Path, capsys
) -> None:
    from faceexpr.cli import main

    table, points = study_files
    t2 = _append_rows(
        table,
        [_row("5", "0", tmp_path / "gone.echo")],
        tmp_path / "study.csv",
        absolute=True,
    )
    out = tmp_path / "smile.json"
    report = tmp_path / "report.html"
    args = [
        "study",
        "build",
        str(t2),
        "--expression",
        "smile",
        "-o",
        str(out),
        "--report",
        str(report),
    ]
    assert main([*args, "--qc", str(tmp_path / "qc.csv"), "--serial", "-q"]) == 0
    err = capsys.readouterr().err
    assert "skipped row" in err and "gone.echo" in err
    tpl = fx.ExpressionTemplate.load(out)
    ref = fx.Study()
    for key, p in points.items():
        ref.add(*key, p)
    np.testing.assert_array_equal(tpl.delta, build_template(ref, "smile").delta)
    text = report.read_text(encoding="utf-8")
    assert text.count("src='data:image/png;base64,") == 3  # figure 3 (abc, mm), per-subject curves
    assert "gone.echo" in text and 'class="failed"' in text and "ICC" in text
    with open(tmp_path / "qc.csv", newline="", encoding="utf-8") as f:
        assert len(list(csv.DictReader(f))) == len(points) + 1
