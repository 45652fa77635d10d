"""scenelib.jsonsafe.to_jsonable: the one numpy / dataclass → JSON conversion, and the formats built on it."""

from __future__ import annotations

import dataclasses
import datetime
import json
from pathlib import Path, PurePosixPath

import numpy as np
import pytest

from scenelib.config import config_hash, config_to_dict, stable_hash
from scenelib.jsonsafe import NONFINITE, to_jsonable


@dataclasses.dataclass(frozen=True)
class Inner:
    sigma: float = 0.025
    ratio: float = float("inf")


@dataclasses.dataclass(frozen=True)
class Outer:
    name: str = "layout"
    steps: tuple = (1, 2, 3)
    inner: Inner = Inner()
    weights: dict = dataclasses.field(default_factory=lambda: {"z": 1.5, "a": float("nan"), 3: None})
    flag: bool = True


def _types(x):
    """The value with every leaf replaced by its type name (to see that no numpy type is left)."""
    if isinstance(x, dict):
        return {k: _types(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_types(v) for v in x]
    return type(x).__name__


def test_numpy_scalars_become_python_scalars():
    out = to_jsonable({"f64": np.float64(0.1), "f32": np.float32(0.5), "i": np.int64(-3), "u": np.uint8(250),
                       "b": np.bool_(True), "s": np.str_("wall")})
    assert out == {"f64": 0.1, "f32": 0.5, "i": -3, "u": 250, "b": True, "s": "wall"}
    assert _types(out) == {"f64": "float", "f32": "float", "i": "int", "u": "int", "b": "bool", "s": "str"}


def test_arrays_become_nested_lists():
    out = to_jsonable({"m": np.arange(6, dtype=np.int16).reshape(2, 3), "f": np.array([0.5, 2.0], np.float32),
                       "b": np.array([True, False]), "zero_d": np.array(4.5), "empty": np.zeros((0, 3))})
    assert out == {"m": [[0, 1, 2], [3, 4, 5]], "f": [0.5, 2.0], "b": [True, False], "zero_d": 4.5, "empty": []}
    assert _types(out["m"]) == [["int"] * 3] * 2 and _types(out["f"]) == ["float", "float"]


def test_tuples_lists_and_nesting():
    x = {"a": (1, (2, [3, (np.int32(4),)])), "b": [{"c": (np.float64(1.5),)}]}
    assert to_jsonable(x) == {"a": [1, [2, [3, [4]]]], "b": [{"c": [1.5]}]}
    assert isinstance(to_jsonable((1, 2)), list)


@pytest.mark.parametrize("nonfinite, expected", [
    ("keep", None),                                     # NaN stays NaN (checked below)
    ("none", [None, None, None, 1.0]),
    ("str", ["nan", "inf", "-inf", 1.0]),
])
def test_nonfinite_policy_for_python_and_numpy_floats_and_arrays(nonfinite, expected):
    values = [float("nan"), np.float64("inf"), -np.inf, 1.0]
    for x in (values, np.array(values), [np.float32(v) for v in values]):
        out = to_jsonable(x, nonfinite=nonfinite)
        if expected is None:
            assert np.isnan(out[0]) and out[1:] == [np.inf, -np.inf, 1.0]
        else:
            assert out == expected


def test_strict_json_with_nonfinite_none():
    report = {"precision": np.float64("nan"), "per_class": {1: (0.5, float("inf"))}, "n": np.int64(4)}
    text = json.dumps(to_jsonable(report, nonfinite="none"), allow_nan=False)
    assert json.loads(text) == {"precision": None, "per_class": {"1": [0.5, None]}, "n": 4}


def test_unknown_nonfinite_policy_is_refused():
    with pytest.raises(ValueError, match="nonfinite must be one of keep, none, str, got 'drop'"):
        to_jsonable(1.0, nonfinite="drop")
    assert NONFINITE == ("keep", "none", "str")


def test_dataclasses_become_dicts_in_field_order():
    out = to_jsonable(Outer())
    assert list(out) == ["name", "steps", "inner", "weights", "flag"]
    assert out["inner"] == {"sigma": 0.025, "ratio": float("inf")}
    assert out["steps"] == [1, 2, 3]
    assert to_jsonable(Outer) is Outer                  # a dataclass type is no instance


def test_mapping_keys_become_text_and_sort_keys_sorts_every_level():
    x = {"z": {"b": 1, "a": 2}, 10: "ten", 2: "two"}
    assert list(to_jsonable(x)) == ["z", "10", "2"]
    assert list(to_jsonable(x)["z"]) == ["b", "a"]
    s = to_jsonable(x, sort_keys=True)
    assert list(s) == ["10", "2", "z"] and list(s["z"]) == ["a", "b"]
    from types import MappingProxyType

    assert to_jsonable(MappingProxyType({1: np.int8(1)})) == {"1": 1}


def test_paths_and_dates_become_text():
    t = datetime.datetime(2026, 12, 17, 18, 4, 14, tzinfo=datetime.timezone.utc)
    out = to_jsonable({"p": Path("/work/ws") / "store.zarr", "q": PurePosixPath("a/b"), "t": t,
                       "d": datetime.date(2026, 1, 2)})
    assert out == {"p": "/work/ws/store.zarr", "q": "a/b", "t": "2026-12-17T18:04:14+00:00", "d": "2026-01-02"}


def test_other_values_are_left_to_json_default():
    s = {3, 1}
    assert to_jsonable({"s": s})["s"] is s
    assert json.dumps(to_jsonable({"s": s}), default=lambda v: sorted(v)) == '{"s": [1, 3]}'


def test_input_is_not_modified():
    x = {"a": [1, (2, 3)], "b": np.arange(3)}
    to_jsonable(x, nonfinite="none", sort_keys=True)
    assert x["a"] == [1, (2, 3)] and isinstance(x["b"], np.ndarray)


# -- the formats built on it: unchanged texts and hashes ----------------------------------------------------------
def test_config_dict_and_hashes_unchanged():
    """Config dicts and stable hashes (cache keys of every stage output) are what they always were."""
    assert json.dumps(config_to_dict(Outer())) == (
        '{"name": "layout", "steps": [1, 2, 3], "inner": {"sigma": 0.025, "ratio": "inf"}, '
        '"weights": {"3": null, "a": "nan", "z": 1.5}, "flag": true}')
    assert config_hash(Outer()) == "9b0142d430066f8a"
    assert stable_hash({"b": [1, (2.5, "x")], "a": np.int64(7), "c": np.float32(0.5)}) == "e2c30911456460c1"
    assert stable_hash({"a": 1, "b": 2}) == stable_hash({"b": 2, "a": 1})
