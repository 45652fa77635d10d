"""The dashboard's content from a hand-made metrics Parquet: the pooled figures in their cells,
the deltas and their colours, config differences, memory apart from seconds, trends pooled as
the paper pools, both layouts of the runs table, 100-column terminal tables, clear errors."""

from __future__ import annotations

import datetime as dt
import json
import math
import re

import numpy as np
import pyarrow as pa
import pytest

from scenelib.evaluation.tables import summarize
from service.dashboard import build_dashboard, compare_tables, report_tables
from service.dashboard.catalog import higher_is_better, method_note
from service.dashboard.data import config_diff, load_runs, run_pools
from service.dashboard.text import fit_table
from service.errors import UserError
from service.report import build_report
from storage import Workspace

from .htmltables import row, table_by_header, tables_of

T0 = dt.datetime(2026, 12, 1, 3, 0, tzinfo=dt.timezone.utc)


def _r(image, method, family, metric, value, num=None, den=None, **kw):
    return {"image_id": image, "method": method, "family": family, "metric": metric, "value": value,
            "num": value if num is None else num, "den": 1.0 if den is None else den, "dataset": "toy",
            "split": "test", **kw}


def _run_rows(layout_wrong: tuple[int, int], seg: tuple[float, float], secs: tuple[float, float],
              rss: tuple[float, float], occ: tuple[tuple[int, int], tuple[int, int]]) -> list[dict]:
    """Two images a (2 pixels) and b (8 pixels) of ours_auto, plus a box_layout baseline."""
    rows = []
    for i, (img, px) in enumerate((("a", 2), ("b", 8))):
        w = layout_wrong[i]
        rows += [_r(img, "ours_auto", "layout_label", "err_overall", w / px, w, px),
                 _r(img, "box_layout", "layout_label", "err_overall", 0.5, px / 2, px),
                 _r(img, "ours_auto", "segmentation", "mean_cov_weighted", seg[i], seg[i] * 100, 100),
                 _r(img, "ours_auto", "occupancy", "precision", occ[i][0] / 10, occ[i][0], 10),
                 _r(img, "ours_auto", "occupancy", "recall", occ[i][1] / 10, occ[i][1], 10),
                 _r(img, "ours_auto", "timing", "layout", secs[i]),
                 _r(img, "ours_auto", "timing", "peak_rss_mb", rss[i]),
                 _r(img, "ours_auto", "status", "ok", 1.0)]
    return rows


@pytest.fixture()
def ws(tmp_path):
    ws = Workspace(str(tmp_path / "ws"))
    # r1: layout 1/2 + 0/8 wrong = 10 %; r2: 2/2 + 2/8 = 40 % (worse by 30 points)
    ws.write_metric_rows(_run_rows((1, 0), (0.2, 1.0), (1.0, 3.0), (500, 700), ((5, 2), (5, 4))), run_id="r1")
    ws.write_metric_rows(_run_rows((2, 2), (0.6, 1.0), (0.5, 0.5), (400, 400), ((8, 6), (8, 6))), run_id="r2")
    base = {"model_id": "default", "stages": {"layout": {"nms_dist": 0.15}, "scoring": {"voxel_size": 0.03}}}
    for rid, nms, start in (("r1", 0.15, T0), ("r2", 0.2, T0 + dt.timedelta(days=1))):
        cfg = json.loads(json.dumps(base))
        cfg["stages"]["layout"]["nms_dist"] = nms
        ws.write_run_record({"run_id": rid, "dataset": "toy", "split": "test", "config_json": json.dumps(cfg),
                             "code_version": f"0.1.0+{rid}", "started_at": start,
                             "ended_at": start + dt.timedelta(seconds=90), "n_ok": 2, "n_failed": 0,
                             "n_skipped": 0, "status": "completed"})
    ws.write_errors([{"image_id": "b", "stage": "fitting", "message": "ValueError: no exemplar fits"}],
                    run_id="r2")
    return ws


def test_tables_pool_as_the_paper_and_keep_memory_out_of_seconds(ws):
    tables = {t.title: t for t in report_tables(ws.read_metrics(["r1"]).to_pylist())}
    lay = tables["Layout error (pixel %, 5 classes)"]
    assert lay.columns == ["ours_auto", "box_layout"]
    assert lay.rows[0][2] == [pytest.approx(10.0), pytest.approx(50.0)]      # Σwrong/Σpixels, not 25 %
    seg = tables["Instance segmentation (RMRC, mean over images)"]
    assert seg.rows[0][2] == [pytest.approx(0.6)]                           # mean of per-image values
    secs = tables["Seconds per image (mean)"]
    assert [m for m, _, _ in secs.rows] == ["layout"]                       # no peak_rss_mb among seconds
    assert secs.rows[0][2] == [pytest.approx(2.0)]
    mem = tables["Memory per image (MiB, mean)"]
    assert mem.rows == [("peak_rss_mb", "Peak RSS", [pytest.approx(600.0)])]


def test_deltas_have_the_metric_direction(ws):
    a = report_tables(ws.read_metrics(["r2"]).to_pylist())
    b = report_tables(ws.read_metrics(["r1"]).to_pylist())
    cmp = {(c["family"], c["metric"], c["method"]): c for c in compare_tables(a, b)}
    lay = cmp[("layout_label", "err_overall", "ours_auto")]
    assert lay["delta"] == pytest.approx(30.0) and not lay["higher_better"]
    occ = cmp[("occupancy", "precision", "ours_auto")]
    assert occ["delta"] == pytest.approx(0.8 - 0.5) and occ["higher_better"]
    assert not higher_is_better("timing", "fitting") and not higher_is_better("timing", "peak_rss_mb")
    assert higher_is_better("retrieval", "top1_acc") and not higher_is_better("frame", "err_deg")


def test_the_page_shows_the_numbers_in_their_cells(ws, tmp_path):
    res = build_report(ws, ["r2", "r1"], str(tmp_path / "out" / "rep.html"), images=False)
    page = open(res["paths"]["html"]).read()
    lay = table_by_header(page, "layout_label")
    assert [c["text"] for c in lay["rows"][0]] == ["layout_label", "ours_auto", "box_layout"]
    assert [c["text"] for c in row(lay, "Overall")] == ["Overall", "40.0", "50.0"]
    assert lay["rows"][0][1]["title"] == method_note("ours_auto")            # each method explained
    (head,) = [t for t in tables_of(page) if t["id"] == "headline-delta"]
    cells = row(head, "layout error (%)")
    assert [c["text"] for c in cells[1:]] == ["40.0", "10.0", "+30.0"] and cells[3]["class"] == "worse"
    occ = row(head, "occupancy precision")
    assert [c["text"] for c in occ[1:]] == ["0.800", "0.500", "+0.300"] and occ[3]["class"] == "better"
    (diff,) = [t for t in tables_of(page) if t["id"] == "config-diff"]
    assert [[c["text"] for c in r] for r in diff["rows"][1:]] == [["stages.layout.nms_dist", "0.2", "0.15"]]
    mem = table_by_header(page, "timing")                                    # the seconds table ...
    assert [r[0]["text"] for r in mem["rows"][1:]] == ["layout", "images"]   # ... has no memory row
    imgs = next(t for t in tables_of(page) if t["id"] == "images-table")
    b = row(imgs, "b")
    assert b[1]["text"] == "ok, with errors" and float(b[2]["v"]) == pytest.approx(25.0)
    assert "ValueError: no exemplar fits" in page
    # the terminal: every line fits 100 columns; the comparison says which way
    assert max(len(x) for x in res["text"].splitlines()) <= 100
    assert re.search(r"^layout error \(%\) +40\.0 +10\.0 +\+30\.0 +worse$", res["text"], re.M)
    assert "| layout error (%) | 40.0 | 10.0 | +30.0 (worse) |" in res["markdown"]


def test_default_run_is_the_latest_compared_with_the_one_before(ws, tmp_path):
    res = build_report(ws, None, str(tmp_path / "latest.html"), images=False)
    assert res["run_id"] == "r2" and res["compared"] == ["r1"]
    res = build_report(ws, ["r1"], str(tmp_path / "first.html"), images=False)
    assert res["run_id"] == "r1" and res["compared"] == []


def test_trend_figures_equal_the_pooled_tables(ws):
    # a duplicate row written later replaces the first (storage keeps the latest); a NaN row is skipped
    ws.write_metric_rows([_r("a", "ours_auto", "layout_label", "err_overall", 0.0, 0, 2),
                          _r("c", "ours_auto", "layout_label", "err_overall", math.nan, math.nan, math.nan),
                          _r("c", "ours_auto", "segmentation", "mean_cov_weighted", math.nan)], run_id="r1")
    pools = run_pools(ws)
    for rid in ("r1", "r2"):
        direct = {(t.spec.family, m, c): v for t in summarize(ws.read_metrics([rid]).to_pylist())
                  for m, _, vals in t.rows for c, v in zip(t.columns, vals)}
        pooled = {(t.spec.family, m, c): v for t in summarize([dict(r, run_id=rid) for r in pools[rid]])
                  for m, _, vals in t.rows for c, v in zip(t.columns, vals)}
        assert pooled.keys() == direct.keys()
        for k in direct:
            assert pooled[k] == pytest.approx(direct[k], nan_ok=True), (rid, k)
    lay = {r["method"]: r for r in pools["r1"] if r["family"] == "layout_label"}
    assert lay["ours_auto"]["num"] == 0 and lay["ours_auto"]["den"] == 10     # 0/2 (rewritten) + 0/8
    assert pools["r1"] == run_pools(ws)["r1"]                                 # the cached sums read back


def test_pooled_sums_are_recomputed_when_a_run_gets_new_rows(ws):
    before = {r["metric"]: r for r in run_pools(ws)["r2"] if r["family"] == "timing"}
    ws.write_metric_rows([_r("c", "ours_auto", "timing", "layout", 2.0)], run_id="r2")
    after = {r["metric"]: r for r in run_pools(ws)["r2"] if r["family"] == "timing"}
    assert before["layout"]["num"] == pytest.approx(1.0) and after["layout"]["num"] == pytest.approx(3.0)


def test_runs_table_with_one_row_per_attempt(ws, monkeypatch):
    cfg = json.dumps({"stages": {"layout": {"nms_dist": 0.3}}})
    rows = pa.Table.from_pylist([
        # the later attempt first: the order of the rows must not matter
        {"run_id": "r3", "attempt": "20261201T031000-bbbbbb", "dataset": "toy", "split": "test",
         "started_at": T0 + dt.timedelta(minutes=10), "ended_at": T0 + dt.timedelta(minutes=10, seconds=7),
         "duration_s": 7.0, "n_ok": 2, "n_failed": 0, "n_reused": 1, "stages_computed": 2, "stages_reused": 7,
         "status": "completed", "code_version": "v1", "config_hash": "h2", "config_json": cfg},
        {"run_id": "r3", "attempt": "20261201T030000-aaaaaa", "dataset": "toy", "split": "test", "started_at": T0,
         "ended_at": T0 + dt.timedelta(seconds=5),
         "duration_s": 5.0, "n_ok": 1, "n_failed": 1, "n_reused": 0, "stages_computed": 9, "stages_reused": 0,
         "status": "interrupted", "code_version": "v1", "config_hash": "h1", "config_json": cfg}])
    monkeypatch.setattr(ws, "read_runs", lambda: rows)
    (r3,) = load_runs(ws).values()
    assert (r3.attempt, r3.status, r3.n_reused, r3.duration_s, r3.config_hash) == \
        ("20261201T031000-bbbbbb", "completed", 1, 7.0, "h2")
    assert r3.config["stages"]["layout"]["nms_dist"] == 0.3


def test_runs_table_of_today_gets_a_config_hash(ws):
    from scenelib.config import stable_hash

    runs = load_runs(ws)
    assert runs["r1"].attempt is None and runs["r1"].n_reused == 0 and runs["r1"].duration_s == 90.0
    assert runs["r1"].config_hash == stable_hash(runs["r1"].config["stages"])  # as the metric rows carry it


def test_config_diff_lists_changed_added_and_removed_settings():
    a = {"stages": {"layout": {"nms_dist": 0.2, "x": [1, 2]}}, "limit": 5}
    b = {"stages": {"layout": {"nms_dist": 0.15, "x": [1, 2]}, "fitting": {"keep": 3}}}
    assert config_diff(a, b) == [("limit", 5, None), ("stages.fitting.keep", None, 3),
                                 ("stages.layout.nms_dist", 0.2, 0.15)]


def test_wide_terminal_tables_wrap_at_100_columns():
    header = ["retrieval"] + [f"cca:3d+sift-method-{i}" for i in range(9)]
    text = fit_table("Region retrieval accuracy", header, [["Top-1 (1-NN)"] + ["0.578"] * 9])
    lines = text.splitlines()
    assert max(len(x) for x in lines) <= 100
    assert sum(x.startswith("Top-1 (1-NN)") for x in lines) >= 2           # labels repeated per block
    assert all(h in text for h in header)


def test_unknown_or_empty_runs_give_one_line(ws, tmp_path):
    with pytest.raises(UserError) as e:
        build_report(ws, ["nope"], str(tmp_path / "x.html"))
    assert str(e.value) == "no metric rows for run(s) nope (latest runs with metrics: r1, r2)"
    with pytest.raises(UserError, match=r"^no runs of dataset 'nyu' with metric rows \(datasets with runs: toy\)$"):
        build_report(ws, None, str(tmp_path / "x.html"), dataset="nyu")
    empty = Workspace(str(tmp_path / "empty"))
    with pytest.raises(UserError, match=r"^no metric rows in workspace .*empty \(run `scene3d evaluate` first\)$"):
        build_report(empty, None, str(tmp_path / "x.html"))
    assert not (tmp_path / "empty").exists()                                  # nothing created
    with pytest.raises(UserError, match="must name an .html file"):
        build_report(ws, ["r1"], str(tmp_path / "x.txt"))


def test_image_pages_say_not_computed_without_stage_outputs(ws, tmp_path):
    from scenelib.camera import NYU_CAMERA
    from scenelib.scene import Frame

    cam = NYU_CAMERA.scaled(0.125)
    rng = np.random.default_rng(0)
    ds = ws.dataset("toy", create=True)
    for img in ("a", "b"):
        ds.write_image(img, Frame(rgb=rng.integers(0, 255, cam.shape + (3,), dtype=np.uint8),
                                  depth=np.full(cam.shape, 2.0, np.float32), camera=cam, image_id=img), split="test")
    res = build_report(ws, ["r2"], str(tmp_path / "rep.html"))
    assert res["image_pages"] == 2
    page = open(tmp_path / "rep_files" / "b.html").read()
    assert "not computed (no composition output)" in page
    assert "failed: ValueError: no exemplar fits" in page                     # the stage's error
    assert page.count("<img ") >= 2                                           # input colour and depth
    shot = next((tmp_path / "rep_files" / "img").iterdir())
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_command_prints_100_columns_and_one_line_errors(ws, tmp_path, capsys):
    from flows.cli import main

    assert main(["report", "--run-id", "r2", "--run-id", "r1", "--out", str(tmp_path / "c.html"), "--no-images",
                 "--workspace", ws.url]) == 0
    out = capsys.readouterr().out
    assert max(len(x) for x in out.splitlines() if not x.startswith("report: ")) <= 100   # paths aside
    assert "Layout error (pixel %, 5 classes) — run r2" in out and f"report: {tmp_path / 'c.html'}" in out
    assert main(["report", "--dataset", "nyu", "--workspace", ws.url]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: no runs of dataset 'nyu' with metric rows (datasets with runs: toy)"]
