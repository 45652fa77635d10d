"""Runs of the real stages sharing outputs (2 tiny SynthRooms images), the documented
DuckDB queries run against their files, and a baselines-only run without trained models."""

from __future__ import annotations

import os
import re
from pathlib import Path

import duckdb
import pytest

from helpers import FAST

from flows.evaluate import evaluate_dataset

DOC = Path(__file__).resolve().parents[2] / "docs" / "architecture.md"


def doc_sql_blocks() -> list[str]:
    """The ```sql code blocks of the storage section of docs/architecture.md, verbatim."""
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("## 5. Workspace and storage"):text.index("## 6. Metrics and methods")]
    return re.findall(r"```sql\n(.*?)```", section, flags=re.S)


def fast(**more):
    out = {k: dict(v) for k, v in FAST.items()}
    for k, v in more.items():
        out.setdefault(k, {}).update(v)
    return out


def attempt(ws, run_id):
    return [r for r in ws.read_runs().to_pylist() if r["run_id"] == run_id][-1]


def test_runs_share_outputs_and_the_documented_queries_read_them(synth_ws, tmp_path, monkeypatch):
    ws = synth_ws
    common = dict(dataset="synthrooms", workspace=ws.url, limit=2, workers=2)
    ids = ws.dataset("synthrooms").image_ids("test")[:2]
    a = evaluate_dataset(**common, run_id="real-a", configs=fast())
    assert a["images_failed"] == 0, a["outcomes"]
    n_stages = len(a["stages"])
    b = evaluate_dataset(**common, run_id="real-b", configs=fast())
    row = attempt(ws, "real-b")
    assert (b["stages_computed"], row["stages_computed"], row["stages_reused"], row["n_reused"]) == \
        (0, 0, 2 * n_stages, 2)
    c = evaluate_dataset(**common, run_id="real-c", configs=fast(composition={"noise_ratio": 1.05}))
    row = attempt(ws, "real-c")
    computed = {(r["image_id"], r["stage"]) for r in ws.read_manifest("real-c").to_pylist() if r["computed"]}
    assert computed == {(i, s) for i in ids for s in ("composition", "scoring")}
    assert row["stages_computed"] == c["stages_computed"] == 4 and row["stages_reused"] == 2 * (n_stages - 2)

    # the documented queries, verbatim, from the folder that holds `workspace/`
    blocks = doc_sql_blocks()
    assert len(blocks) == 2
    readme = (DOC.parents[1] / "README.md").read_text(encoding="utf-8")
    assert f"```sql\n{blocks[0]}```" in readme                # the README's query is this one
    here = tmp_path / "cwd"
    here.mkdir()
    os.symlink(ws.root, here / "workspace")
    monkeypatch.chdir(here)
    got = duckdb.sql(blocks[0]).fetchall()
    expected = ws.query("SELECT run_id, method, sum(num) / sum(den) AS e, count(*) AS n FROM metrics "
                        "WHERE family = 'layout_label' AND metric = 'err_overall' "
                        "GROUP BY run_id, method ORDER BY run_id, method").to_pylist()
    assert [(r[0], r[1], r[3]) for r in got] == [(e["run_id"], e["method"], e["n"]) for e in expected]
    assert [r[2] for r in got] == pytest.approx([e["e"] for e in expected])
    assert {r[0] for r in got} == {"real-a", "real-b", "real-c"} and all(r[3] == 2 for r in got)
    assert {r[1] for r in got} >= {"ours_auto", "ours_layout", "box_layout", "gt_render"}
    runs = duckdb.sql(blocks[1]).fetchall()
    assert [(r[0], r[2], r[4]) for r in runs] == [("real-a", "completed", 2 * n_stages),
                                                   ("real-b", "completed", 0), ("real-c", "completed", 4)]


def test_baselines_only_needs_no_trained_models(tmp_path, capsys):
    """`scene3d evaluate --methods sensor,bbox,box_layout,gt_render` on a workspace without
    models: the scoring stage alone, no model stage."""
    from scenelib.synth import SynthConfig, generate_scene, image_id_of

    from flows.cli import main
    from storage import Workspace

    ws = Workspace(str(tmp_path / "ws"))
    ds = ws.dataset("synthrooms", create=True)
    for i in range(2):
        s = generate_scene(0, i, SynthConfig(width=160, height=120))
        ds.write_image(image_id_of(i), s.frame, split="test", gt=s.gt, extra=s.extra(), attrs=s.attrs)
    assert ws.list_models() == []
    rc = main(["evaluate", "--workspace", ws.url, "--methods", "sensor,bbox,box_layout,gt_render",
               "--run-id", "base", "--workers", "1"])
    out = capsys.readouterr()
    assert rc == 0, out.err[-2000:]
    manifest = ws.read_manifest("base").to_pylist()
    assert {r["stage"] for r in manifest} == {"scoring"} and len(manifest) == 2
    row = attempt(ws, "base")
    assert (row["status"], row["stages_computed"], row["n_ok"], row["n_failed"]) == ("completed", 2, 2, 0)
    rows = ws.read_metrics("base").to_pylist()
    methods = {r["method"] for r in rows if r["family"] not in ("timing", "status")}
    assert methods == {"sensor", "bbox", "box_layout", "gt_render"}
    assert all(r["value"] == 1.0 for r in rows if r["family"] == "status")
    # the whole pipeline still asks for its models, in one line
    rc = main(["evaluate", "--workspace", ws.url, "--run-id", "full", "--workers", "1"])
    assert rc == 2 and "no trained models" in capsys.readouterr().err
