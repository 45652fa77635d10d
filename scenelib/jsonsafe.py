"""JSON-safe copies of values that hold numpy scalars and arrays, tuples, dataclasses, paths or dates.

The one conversion behind everything scene3d writes as JSON: store attributes,
configs as dicts and their hashes, stage summaries, training reports.

>>> to_jsonable({"n": np.int64(3), "xy": (1.5, np.float32(2.0)), 4: np.arange(2)})
{'n': 3, 'xy': [1.5, 2.0], '4': [0, 1]}
>>> to_jsonable([float("nan"), float("inf")], nonfinite="none")
[None, None]
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any

import numpy as np

__all__ = ["NONFINITE", "to_jsonable"]

#: what :func:`to_jsonable` may do with NaN / ±inf floats
NONFINITE = ("keep", "none", "str")

_PLAIN = frozenset({str, int, bool, type(None)})


def to_jsonable(x: Any, *, nonfinite: str = "keep", sort_keys: bool = False) -> Any:
    """A copy of ``x`` made of plain JSON types (dict, list, str, int, float, bool, None).

    ======================================  ===========================================
    value                                   becomes
    ======================================  ===========================================
    str, int, bool, None                    itself
    float (numpy floats too)                itself; NaN / ±inf as ``nonfinite`` says
    dict or other mapping                   dict with ``str(key)`` keys, in their order
                                            (sorted by that string with ``sort_keys``)
    list, tuple                             list
    dataclass instance                      dict of its fields, in field order
    numpy array                             nested lists (``tolist``)
    numpy scalar                            the Python scalar (``item``)
    datetime, date                          ISO 8601 text (``isoformat``)
    path                                    its text (``str``)
    anything else                           itself (``json.dumps``'s ``default`` decides)
    ======================================  ===========================================

    Values are converted at any depth.

    Parameters
    ----------
    x : the value
    nonfinite : {"keep", "none", "str"}
        NaN / ±inf floats (also inside arrays): ``"keep"`` leaves them
        (``json.dumps`` writes ``NaN`` / ``Infinity``: the store's
        attributes, stage summaries), ``"none"`` makes them None (strict JSON:
        training reports and model metadata), ``"str"`` makes them
        ``"nan"``, ``"inf"``, ``"-inf"`` (config dicts and stable hashes).
    sort_keys : bool
        Sort every mapping's keys (config dicts and stable hashes: the same
        config gives the same dict whatever order it was built in).

    Returns
    -------
    The converted copy (``x`` itself when it is a plain scalar).
    """
    if nonfinite not in NONFINITE:
        raise ValueError(f"nonfinite must be one of {', '.join(NONFINITE)}, got {nonfinite!r}")
    return _convert(x, nonfinite, sort_keys)


def _float(x: float, nonfinite: str):
    if nonfinite == "keep" or math.isfinite(x):
        return x
    return None if nonfinite == "none" else str(x)


def _convert(x: Any, nonfinite: str, sort_keys: bool) -> Any:
    # exact builtin types first: a composed scene's store attributes hold thousands of
    # leaves, and the ABC checks below cost far more per leaf (9.2 -> 1.4 ms for 62 KB)
    t = type(x)
    if t in _PLAIN:
        return x
    if t is float:
        return _float(x, nonfinite)
    if t is dict or isinstance(x, Mapping):
        items = x.items()
        if sort_keys:
            items = sorted(items, key=lambda kv: str(kv[0]))
        return {k if type(k) is str else str(k): _convert(v, nonfinite, sort_keys) for k, v in items}
    if t is list or t is tuple or isinstance(x, (list, tuple)):
        return [_convert(v, nonfinite, sort_keys) for v in x]
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _convert(getattr(x, f.name), nonfinite, sort_keys) for f in dataclasses.fields(x)}
    if isinstance(x, np.ndarray):
        out = x.tolist()
        if x.dtype.kind in "biu" or (x.dtype.kind == "f" and nonfinite == "keep"):
            return out                      # nothing left to convert
        return _convert(out, nonfinite, sort_keys)
    if isinstance(x, np.generic):
        return _convert(x.item(), nonfinite, sort_keys)
    if isinstance(x, float):
        return _float(float(x), nonfinite)
    if isinstance(x, (_dt.datetime, _dt.date)):
        return x.isoformat()
    if isinstance(x, PurePath):
        return str(x)
    return x
