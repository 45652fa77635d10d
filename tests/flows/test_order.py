"""Images are handed out longest expected work first (LPT), from the workspace's timing rows."""

from __future__ import annotations

import datetime as dt

import pytest

import toy_stages
from helpers import markers, toy_dataset

from flows.evaluate import evaluate_dataset, longest_first
from service.records import stage_seconds_history
from storage import Workspace


@pytest.fixture()
def ws(tmp_path):
    return Workspace(str(tmp_path / "ws"))


def test_longest_first_orders_by_the_stages_still_to_compute():
    pending = {"a": ["s1", "s2"], "b": ["s1", "s2"], "c": ["s1", "s2"], "d": ["s2"], "e": ["s2"]}
    history = {("a", "s1"): 1.0, ("a", "s2"): 1.0, ("b", "s1"): 5.0, ("b", "s2"): 5.0,
               ("c", "s2"): 1.0,                       # s1 never measured: counts as the longest
               ("d", "s1"): 100.0, ("d", "s2"): 20.0,  # only s2 is left to compute: 20
               ("e", "s2"): 2.0}
    assert longest_first(pending, history) == ["c", "d", "b", "a", "e"]  # a, e tie: given order
    assert longest_first(pending, {}) == list(pending)  # nothing known: the given order
    assert longest_first({}, history) == []


def _timing(image_id, stage, seconds, *, when, dataset="toy", family="timing"):
    return {"dataset": dataset, "split": "test", "image_id": image_id, "method": "ours_auto",
            "family": family, "metric": stage, "value": seconds, "num": seconds, "den": 1.0,
            "config_hash": "c", "code_version": "v", "created_at": when}


def test_stage_seconds_history_keeps_the_latest_timing_of_the_dataset(ws):
    t0 = dt.datetime(2026, 1, 1, tzinfo=dt.timezone.utc)
    ws.write_metric_rows([_timing("img000", "toy_pre", 4.0, when=t0),
                          _timing("img001", "toy_pre", 2.0, when=t0),
                          _timing("img001", "peak_rss_mb", 500.0, when=t0),
                          _timing("img001", "toy_pre", 0.3, when=t0, family="toy")],
                         run_id="old")
    ws.write_metric_rows([_timing("img000", "toy_pre", 1.5, when=t0 + dt.timedelta(hours=1))],
                         run_id="new")
    ws.write_metric_rows([_timing("img000", "toy_pre", 99.0, when=t0 + dt.timedelta(hours=2),
                                  dataset="other")], run_id="elsewhere")  # another dataset's run
    h = stage_seconds_history(ws, "toy", ["toy_pre", "toy_post"])
    assert h == {("img000", "toy_pre"): 1.5, ("img001", "toy_pre"): 2.0}
    assert stage_seconds_history(ws, "toy", []) == {}
    assert stage_seconds_history(Workspace(ws.url), "absent", ["toy_pre"]) == {}


def test_stage_seconds_history_reads_only_the_latest_recorded_runs_of_the_dataset(ws):
    t0 = dt.datetime(2026, 1, 1, tzinfo=dt.timezone.utc)
    for k in range(4):  # run k measured img000 at k seconds, started k hours after t0
        when = t0 + dt.timedelta(hours=k)
        ws.write_metric_rows([_timing("img000", "toy_pre", float(k), when=when),
                              _timing(f"only{k}", "toy_pre", 10.0 + k, when=when)], run_id=f"r{k}")
        ws.write_run_record({"run_id": f"r{k}", "dataset": "toy", "split": "test", "started_at": when})
    ws.write_run_record({"run_id": "other", "dataset": "other", "split": "test",
                         "started_at": t0 + dt.timedelta(hours=9)})  # newest, but another dataset
    h = stage_seconds_history(ws, "toy", ["toy_pre"], recent_runs=2)
    assert h == {("img000", "toy_pre"): 3.0, ("only3", "toy_pre"): 13.0, ("only2", "toy_pre"): 12.0}
    assert len(stage_seconds_history(ws, "toy", ["toy_pre"])) == 5  # the default reaches all four runs


def test_flow_hands_out_the_longest_images_first(ws):
    toy_dataset(ws, "toy", 4)
    seconds = {"img000": 5.0, "img001": 3.0, "img002": 9.0, "img003": 1.0}  # an earlier run's timings
    ws.write_metric_rows([_timing(i, s, v, when=dt.datetime(2026, 1, 1, tzinfo=dt.timezone.utc))
                          for i, v in seconds.items() for s in toy_stages.NAMES], run_id="earlier")
    res = evaluate_dataset(dataset="toy", workspace=ws.url, run_id="lpt", stages=toy_stages.NAMES, workers=1)
    assert res["images_ok"] == 4
    first = toy_stages.NAMES[0]
    ms = markers(ws, "lpt", list(seconds), [first])
    done_order = sorted(seconds, key=lambda i: ms[(i, first)]["written_at"])
    assert done_order == ["img002", "img000", "img001", "img003"]
