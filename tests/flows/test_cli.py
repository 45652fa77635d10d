"""``scene3d evaluate`` options that reach the flow, and bad input caught before Prefect starts."""

from __future__ import annotations

import pytest

from helpers import toy_dataset

from flows.cli import main
from service.runs import parse_settings
from storage import Workspace


def test_parse_settings():
    assert parse_settings(["layout.nms_dist=0.3", "scoring.baselines=[\"sensor\"]", "regions.proposals=auto"]) == {
        "layout": {"nms_dist": 0.3}, "scoring": {"baselines": ["sensor"]}, "regions": {"proposals": "auto"}}
    with pytest.raises(ValueError, match="STAGE.FIELD=VALUE"):
        parse_settings(["nms_dist=0.3"])


@pytest.mark.parametrize("argv, message", [
    (["--dataset", "nope"], "unknown dataset 'nope'"),
    (["--dataset", "toy", "--force", "bogus"], "--force 'bogus'"),
    (["--dataset", "toy", "--set", "layout.bogus=1"], "unknown config field(s) ['bogus']"),
    (["--dataset", "toy", "--proposals", "magic"], "--proposals must be 'auto' or 'annotated'"),
    (["--dataset", "toy", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "either --workers or --scheduler"),
    (["--dataset", "toy", "--limit", "0"], "--limit must be >= 1"),
])
def test_bad_evaluate_options_give_one_line(tmp_path, capsys, argv, message):
    ws = Workspace(str(tmp_path / "ws"))
    toy_dataset(ws, "toy", 1)
    ws.save_model("default", "boundary", {}, {})  # a model id to resolve
    rc = main(["evaluate", "-w", ws.url, "--model-id", "default", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
