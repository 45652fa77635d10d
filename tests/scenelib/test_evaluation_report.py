"""Report tables (pooled where the paper pools) and the plain-loop evaluate / report commands."""

import math

import numpy as np
import pytest

from scenelib.evaluation.tables import summarize, to_csv, to_html, to_markdown, to_text

from ._evaluation_scenes import box_object, box_room, frame_of


def _r(image, method, family, metric, value, num, den, run="r1"):
    return {"run_id": run, "image_id": image, "method": method, "family": family, "metric": metric,
            "value": value, "num": num, "den": den}


ROWS = [
    # layout error: image a 1/2 wrong, image b 0/8 -> pooled 10 %, mean of images 25 %
    _r("a", "box_layout", "layout_label", "err_overall", 0.5, 1, 2),
    _r("b", "box_layout", "layout_label", "err_overall", 0.0, 0, 8),
    # segmentation: per-image 0.2 (over 100 px) and 1.0 (over 1 px) -> mean 0.6, not pooled 0.208
    _r("a", "gt_render", "segmentation", "mean_cov_weighted", 0.2, 20, 100),
    _r("b", "gt_render", "segmentation", "mean_cov_weighted", 1.0, 1, 1),
    _r("a", "gt_render", "layout_label", "err_overall", 0.0, 0, 2),
    _r("a", "sensor", "freespace", "precision", 1.0, 10, 10),
    _r("b", "sensor", "freespace", "precision", 0.5, 5, 10),
    _r("a", "sensor", "freespace", "recall", math.nan, 0, 0),
]


def _table(tables, family):
    (t,) = [t for t in tables if t.spec.family == family]
    return t


def test_report_pools_where_the_paper_pools():
    tables = summarize(ROWS)
    lay = _table(tables, "layout_label")
    assert lay.columns == ["box_layout", "gt_render"]        # known methods in the paper's order
    (metric, label, vals) = lay.rows[0]
    assert vals[0] == pytest.approx(10.0)                     # pooled Σnum/Σden in percent, not 25
    assert lay.n_images == [2, 1]
    seg = _table(tables, "segmentation")
    assert seg.rows[0][2] == [pytest.approx(0.6)]             # RMRC: mean of per-image values
    fs = _table(tables, "freespace")
    assert fs.rows[0][2] == [pytest.approx(0.75)]
    assert [m for m, _, _ in fs.rows] == ["precision"]        # an all-empty recall row is left out
    assert {t.spec.family for t in tables} == {"layout_label", "segmentation", "freespace"}


def test_report_formats():
    tables = summarize(ROWS)
    text = to_text(tables)
    assert "Layout error" in text and "10.0" in text and "0.600" in text
    md = to_markdown(tables)
    assert "| Overall | 10.0 | 0.0 |" in md
    csv = to_csv(tables)
    assert "layout_label,err_overall,Overall,box_layout,10.0,2" in csv
    page = to_html(tables, title="t")
    assert page.startswith("<!doctype html>") and "<td>MeanCovW</td>" in page


def test_report_columns_per_run_when_several():
    rows = ROWS[:2] + [dict(r, run_id="r2", num=0) for r in ROWS[:2]]
    lay = _table(summarize(rows), "layout_label")
    assert lay.columns == ["box_layout [r1]", "box_layout [r2]"]
    assert lay.rows[0][2] == [pytest.approx(10.0), pytest.approx(0.0)]


@pytest.fixture
def workspace(tmp_path):
    from storage import Workspace

    ws = Workspace(str(tmp_path / "ws"))
    ds = ws.dataset("tiny", create=True)
    for i, dx in enumerate((0.0, 0.4)):
        s = box_room()
        s.objects = [box_object([-0.6 + dx, 0.6, 1.5], [0.0 + dx, 1.2, 2.1], id=0),
                     box_object([0.5, 0.0, 2.0], [1.0, 1.2, 2.6], id=1)]
        f = frame_of(s, image_id=f"img{i}")
        ds.write_image(f"img{i}", f, split="test", gt=s)
    return ws


def test_evaluate_and_report_commands(workspace, tmp_path, capsys):
    from flows.cli import main

    url = workspace.url
    rc = main(["evaluate", "--plain", "--dataset", "tiny", "--split", "test", "--run-id", "t1", "--workspace", url])
    assert rc == 0
    rows = workspace.read_metrics(["t1"]).to_pylist()
    assert {r["method"] for r in rows} == {"sensor", "bbox", "box_layout", "gt_render"}
    assert {r["image_id"] for r in rows} == {"img0", "img1"}
    assert all(r["dataset"] == "tiny" and r["split"] == "test" and r["config_hash"] for r in rows)
    ok = [r["value"] for r in rows if r["family"] == "status"]
    assert ok == [1.0] * 8
    # re-running the same run id writes no duplicate rows (idempotent key)
    assert main(["evaluate", "--plain", "--dataset", "tiny", "--run-id", "t1", "--workspace", url, "--limit", "1"]) == 0
    assert workspace.read_metrics(["t1"]).num_rows == len(rows)
    out = tmp_path / "rep.html"
    capsys.readouterr()
    assert main(["report", "--run-id", "t1", "--out", str(out), "--workspace", url]) == 0
    text = capsys.readouterr().out
    assert "Occupancy" in text and "gt_render" in text and "Layout depth error" in text
    assert out.exists() and (tmp_path / "rep.csv").exists() and (tmp_path / "rep.md").exists()
    # the report's pooled occupancy equals Σnum/Σden over the stored rows
    occ = [r for r in rows if (r["method"], r["family"], r["metric"]) == ("bbox", "occupancy", "recall")]
    pooled = sum(r["num"] for r in occ) / sum(r["den"] for r in occ)
    assert f"{pooled:.3f}" in text


def test_commands_reject_bad_input(workspace, capsys):
    from flows.cli import main

    url = workspace.url
    assert main(["evaluate", "--plain", "--dataset", "nope", "--workspace", url]) == 2
    assert main(["evaluate", "--plain", "--dataset", "tiny", "--methods", "sensor,magic", "--workspace", url]) == 2
    assert main(["evaluate", "--plain", "--dataset", "tiny", "--split", "train", "--workspace", url]) == 2
    assert main(["report", "--run-id", "none", "--workspace", url]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "unknown method 'magic'" in err and "split 'train'" in err
    assert "Traceback" not in err


def test_plain_loop_rejects_what_it_cannot_do_and_a_bad_image_fails_alone(workspace, capsys):
    from flows.cli import main

    url = workspace.url
    capsys.readouterr()
    assert main(["evaluate", "--plain", "--dataset", "tiny", "--force", "layout", "--workspace", url]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["evaluate", "--plain", "--dataset", "tiny", "--methods", "ours_annotated", "--workspace", url]) == 2
    assert "--proposals annotated" in capsys.readouterr().err
    # an image whose ground truth is gone: it fails alone, recorded, the other is scored
    workspace.dataset("tiny").write_image("img2", workspace.dataset("tiny").read_frame("img0"), split="test")
    assert main(["evaluate", "--plain", "--dataset", "tiny", "--run-id", "t2", "--workspace", url]) == 0
    out = capsys.readouterr().out
    assert "img2: failed in evaluate:read: ValueError: image 'img2' has no 3D ground truth" in out
    errors = workspace.read_errors(["t2"]).to_pylist()
    assert [(e["image_id"], e["stage"]) for e in errors] == [("img2", "evaluate:read")]
    ok = {r["image_id"]: r["value"] for r in workspace.read_metrics(["t2"]).to_pylist()
          if r["family"] == "status" and r["method"] == "sensor"}
    assert ok == {"img0": 1.0, "img1": 1.0, "img2": 0.0}
