"""Stage config overrides are typed by their dataclass field (scenelib.config.coerce_field,
tasks.registry.parse_overrides) and configs hash canonically."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

import pytest

from scenelib.config import coerce_field, config_hash, config_to_dict, parse_field_text
from tasks.registry import get_stage, parse_overrides


@dataclass(frozen=True)
class Cfg:
    n: int = 3
    x: float = 0.5
    flag: bool = True
    name: str = "auto"
    pair: tuple[float, float] = (0.1, 0.9)
    many: tuple[float, ...] = (1.0, 2.0)
    radii: tuple = (2, 4, 6)  # bare tuple: items typed by the default's
    words: tuple = ("a", "b")
    limit: Optional[float] = None
    mode: Literal["auto", "annotated"] = "auto"


@pytest.mark.parametrize("field, text, value", [
    ("n", "7", 7), ("n", "350.0", 350), ("x", "350", 350.0), ("x", "1e-3", 0.001),
    ("flag", "false", False), ("flag", "True", True), ("flag", "0", False),
    ("name", "annotated", "annotated"), ("name", '"quoted"', "quoted"), ("name", "12", "12"),
    ("pair", "0.2,0.8", (0.2, 0.8)), ("pair", "[0, 1]", (0.0, 1.0)),
    ("many", "1,2,3", (1.0, 2.0, 3.0)), ("many", "[]", ()), ("many", "", ()),
    ("radii", "3,5", (3, 5)), ("words", "x,y", ("x", "y")), ("words", '["x, y"]', ("x, y",)),
    ("limit", "none", None), ("limit", "2", 2.0), ("mode", "annotated", "annotated"),
])
def test_command_line_text_is_read_as_the_field_type(field, text, value):
    got = parse_field_text(Cfg, field, text)
    assert got == value and type(got) is type(value)
    if isinstance(value, tuple):
        assert all(type(a) is type(b) for a, b in zip(got, value))


@pytest.mark.parametrize("field, text, expected", [
    ("x", "abc", "expected float"), ("n", "3.5", "expected int"), ("n", "three", "expected int"),
    ("flag", "maybe", "expected bool"), ("pair", "1,2,3", "expected 2 values (float, float)"),
    ("many", "1,b", "expected a sequence of float"), ("radii", "2,4.5", "expected a sequence of int"),
    ("limit", "lots", "expected float or none"), ("mode", "magic", "expected 'auto' | 'annotated'"),
    ("many", "[1, 2", "expected a sequence of float"),
])
def test_bad_text_is_one_error_naming_field_value_and_type(field, text, expected):
    with pytest.raises(ValueError) as e:
        parse_field_text(Cfg, field, text, where=f"--set s.{field}")
    assert str(e.value) == f"--set s.{field}={text}: {expected}"


@pytest.mark.parametrize("field, value, out", [
    ("x", 350, 350.0), ("n", 4.0, 4), ("many", [1, 2], (1.0, 2.0)), ("radii", [1, 2], (1, 2)),
    ("x", "0.25", 0.25), ("limit", None, None), ("flag", 1, True),
])
def test_json_values_are_typed_too(field, value, out):
    got = coerce_field(Cfg, field, value)
    assert got == out and type(got) is type(out)


@pytest.mark.parametrize("field, value", [("x", True), ("n", 2.5), ("name", 3), ("many", "1,2"),
                                          ("flag", 2), ("pair", [1.0]), ("x", [1.0])])
def test_bad_json_values_are_rejected(field, value):
    with pytest.raises(ValueError, match=f"Cfg.{field}=.*: expected"):
        coerce_field(Cfg, field, value)


def test_unknown_field_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown config field 'nope' of Cfg"):
        coerce_field(Cfg, "nope", 1)


def test_the_hash_is_canonical_numbers_by_value_sequences_as_tuples():
    assert config_hash(Cfg(x=350)) == config_hash(Cfg(x=350.0))
    assert config_hash(Cfg(many=[1, 2])) == config_hash(Cfg(many=(1.0, 2.0)))
    assert config_hash(Cfg(x=0.5)) != config_hash(Cfg(x=0.25))
    assert config_to_dict(Cfg(x=350))["x"] == 350.0 and isinstance(config_to_dict(Cfg(x=350))["x"], float)


def test_make_config_types_values_and_keeps_the_config_hashable():
    fitting = get_stage("fitting")
    cfg = fitting.make_config({"scales": [0.9, 1]})
    assert cfg.scales == (0.9, 1.0) and isinstance(hash(cfg), int)
    layout = get_stage("layout")
    a, b = layout.make_config({"nms_dist": 350}), layout.make_config({"nms_dist": 350.0})
    assert a == b and config_hash(a) == config_hash(b)
    with pytest.raises(ValueError, match="layout.nms_dist=\"abc\": expected float"):
        layout.make_config({"nms_dist": "abc"})


def test_parse_overrides_checks_stage_and_field_names():
    assert parse_overrides(["layout.nms_dist=350", "fitting.scales=1,2"]) == {
        "layout": {"nms_dist": 350.0}, "fitting": {"scales": (1.0, 2.0)}}
    with pytest.raises(ValueError, match=r"--set nostage.x=1: unknown stage 'nostage' \(stages: .*preprocess, layout"):
        parse_overrides(["nostage.x=1"])
    with pytest.raises(ValueError, match=r"--set layout.bogus=1: stage 'layout': unknown config field\(s\) \['bogus'\]"):
        parse_overrides(["layout.bogus=1"])
    with pytest.raises(ValueError, match="expected STAGE.FIELD=VALUE"):
        parse_overrides(["layout.nms_dist"])
    with pytest.raises(ValueError, match=r"configs: layout.nms_dist=\[1\]: expected float"):
        parse_overrides(configs={"layout": {"nms_dist": [1]}})
