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
    try:
        convert = _CONVERTERS[nonfinite, bool(sort_keys)]
    except (KeyError, TypeError):
        raise ValueError(f"nonfinite must be one of {', '.join(NONFINITE)}, got {nonfinite!r}") from None
    return convert(x)


def _converter(nonfinite: str, sort_keys: bool):
    """The conversion of one (``nonfinite``, ``sort_keys``), a closure that passes no argument down.

    A composed scene's store attributes hold tens of thousands of leaves, so
    each node costs as few tests as possible: exact builtin types first, the
    ABCs only for what is left.
    """
    plain = _PLAIN | {float} if nonfinite == "keep" else _PLAIN

    def non_finite(x: float):
        if math.isfinite(x):
            return x
        return None if nonfinite == "none" else str(x)

    def convert(x: Any) -> Any:
        # exact builtin types first: the ABC checks below cost far more per leaf
        t = type(x)
        if t in plain:
            return x
        if t is float:
            return non_finite(x)
        if t is list or t is tuple:
            return [convert(v) for v in x]
        if t is dict or isinstance(x, Mapping):
            items = sorted(x.items(), key=lambda kv: str(kv[0])) if sort_keys else x.items()
            return {k if type(k) is str else str(k): convert(v) for k, v in items}
        if isinstance(x, (list, tuple)):
            return [convert(v) for v in x]
        if dataclasses.is_dataclass(x) and not isinstance(x, type):
            return {f.name: convert(getattr(x, f.name)) for f in dataclasses.fields(x)}
        if isinstance(x, np.ndarray):
            out = x.tolist()
            if x.dtype.kind in "biu" or (x.dtype.kind == "f" and nonfinite == "keep"):
                return out                      # nothing left to convert
            return convert(out)
        if isinstance(x, np.generic):
            return convert(x.item())
        if isinstance(x, float):
            return convert(float(x))
        if isinstance(x, (_dt.datetime, _dt.date)):
            return x.isoformat()
        if isinstance(x, PurePath):
            return str(x)
        return x

    return convert


_CONVERTERS = {(nf, sk): _converter(nf, sk) for nf in NONFINITE for sk in (False, True)}
