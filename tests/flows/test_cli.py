"""``scene3d evaluate`` options that reach the flow, and bad input caught before Prefect starts."""

from __future__ import annotations

import pytest

from helpers import toy_dataset

from flows.cli import main
from service.runs import parse_settings
from storage import Workspace


def test_parse_settings():
    assert parse_settings(["layout.nms_dist=0.3", "scoring.baselines=[\"sensor\"]", "regions.proposals=auto"]) == {
        "layout": {"nms_dist": 0.3}, "scoring": {"baselines": ("sensor",)}, "regions": {"proposals": "auto"}}
    with pytest.raises(ValueError, match="STAGE.FIELD=VALUE"):
        parse_settings(["nms_dist=0.3"])


def test_parse_settings_types_the_config_file_and_lets_set_win(tmp_path):
    f = tmp_path / "cfg.json"
    f.write_text('{"layout": {"nms_dist": 350}, "fitting": {"scales": [1, 1.5]}}')
    assert parse_settings(["layout.nms_dist=0.5"], str(f)) == {"layout": {"nms_dist": 0.5},
                                                                "fitting": {"scales": (1.0, 1.5)}}
    f.write_text('{"layout": {"nms_dist": "far"}}')
    with pytest.raises(ValueError, match=r"--config .*cfg.json: layout.nms_dist=\"far\": expected float"):
        parse_settings(None, str(f))
    f.write_text('{"layuot": {"nms_dist": 1}}')
    with pytest.raises(ValueError, match="unknown stage 'layuot'"):
        parse_settings(None, str(f))
    with pytest.raises(ValueError, match="file not found"):
        parse_settings(None, str(tmp_path / "none.json"))


@pytest.mark.parametrize("argv, message", [
    (["--dataset", "nope"], "unknown dataset 'nope'"),
    (["--dataset", "toy", "--force", "bogus"], "--force 'bogus'"),
    (["--dataset", "toy", "--set", "layout.bogus=1"], "unknown config field(s) ['bogus']"),
    (["--dataset", "toy", "--set", "layout.nms_dist=abc"], "--set layout.nms_dist=abc: expected float"),
    (["--dataset", "toy", "--set", "fitting.init_scale_range=1,2,3"],
     "--set fitting.init_scale_range=1,2,3: expected 2 values (float, float)"),
    (["--dataset", "toy", "--set", "scoring.layout_methods=perhaps"], "scoring.layout_methods=perhaps: expected bool"),
    (["--dataset", "toy", "--set", "nostage.x=1"], "unknown stage 'nostage'"),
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
