"""Frozen stage-config dataclasses: typed field values and stable hashing.

A config value given as text (``--set layout.nms_dist=0.3``) or as a JSON / Python
value (``--config`` files, flow parameters) is turned into the field's declared
type by :func:`coerce_field` (``int``, ``float``, ``bool``, ``str``, tuples and
other sequences, ``Optional``, ``Literal``); a value that does not fit raises one
``ValueError`` naming the field, the value and the type expected. Numbers are
kept by value (``350`` for a float field is ``350.0``), sequences as tuples, so
equal configs hash equal and frozen configs stay hashable.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import functools
import hashlib
import json
import types
import typing
from typing import Any

import numpy as np

from .jsonsafe import to_jsonable

__all__ = ["coerce_config", "coerce_field", "config_field_types", "config_hash", "config_to_dict",
           "parse_field_text", "stable_hash", "stage_rng", "type_name"]

_TRUE = {"true", "yes", "on", "1"}
_FALSE = {"false", "no", "off", "0"}


@functools.lru_cache(maxsize=None)
def config_field_types(cls: type) -> dict[str, Any]:
    """Field name -> declared type of a config dataclass (string annotations resolved).

    A bare ``tuple`` field gets the element type of its default (``(2, 4, 6)``: ``int``;
    ints and floats mixed: ``float``), so that its items are checked too.
    """
    if not (dataclasses.is_dataclass(cls) and isinstance(cls, type)):
        raise TypeError(f"{cls!r} is not a dataclass type")
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001 - an unresolvable annotation: that field takes any value
        hints = {}
    out = {}
    for f in dataclasses.fields(cls):
        tp = hints.get(f.name, Any)
        if tp in (tuple, list, collections.abc.Sequence):
            default = f.default if f.default is not dataclasses.MISSING else (
                f.default_factory() if f.default_factory is not dataclasses.MISSING else ())
            tp = tuple[_element_type(default), ...]
        out[f.name] = tp
    return out


def _element_type(items: Any) -> Any:
    kinds = {type(v) for v in (items or ())}
    if not kinds:
        return Any
    if kinds <= {int}:
        return int
    if kinds <= {int, float}:
        return float
    if len(kinds) == 1 and kinds <= {str, bool}:
        return kinds.pop()
    return Any


def type_name(tp: Any) -> str:
    """A short readable name of a type annotation (``float``, ``tuple of float``, ``'a' | 'b'``)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return "any value"
    if tp is type(None):
        return "none"
    if origin is typing.Literal:
        return " | ".join(repr(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(type_name(a) for a in args)
    if origin in (tuple, list, collections.abc.Sequence):
        if origin is tuple and args and (len(args) != 2 or args[1] is not Ellipsis):
            return f"{len(args)} values ({', '.join(type_name(a) for a in args)})"
        return f"a sequence of {type_name(args[0]) if args else 'values'}"
    return getattr(tp, "__name__", str(tp))


class _Mismatch(Exception):
    pass


def _coerce(value: Any, tp: Any, text: bool) -> Any:
    """``value`` as type ``tp``; ``text``: ``value`` is a command line's text."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return _freeze(_decode(value) if text else value)
    if isinstance(value, np.generic):
        value = value.item()
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and (value is None or (text and value.strip().lower() in ("none", "null"))):
            return None
        for a in (a for a in args if a is not type(None)):
            try:
                return _coerce(value, a, text)
            except _Mismatch:
                continue
        raise _Mismatch
    if origin is typing.Literal:
        for choice in args:
            try:
                v = _coerce(value, type(choice), text)
            except _Mismatch:
                continue
            if v == choice:
                return choice
        raise _Mismatch
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        if isinstance(value, str) and value.strip().lower() in _TRUE | _FALSE:
            return value.strip().lower() in _TRUE
        raise _Mismatch
    if tp is int:
        if isinstance(value, str):
            value = _number(value)
        if isinstance(value, bool):
            raise _Mismatch
        if isinstance(value, int):
            return int(value)
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise _Mismatch
    if tp is float:
        if isinstance(value, str):
            value = _number(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Mismatch
        return float(value)
    if tp is str:
        if text:
            v = _decode(value)
            return v if isinstance(v, str) else value
        if isinstance(value, str):
            return value
        raise _Mismatch
    if origin in (tuple, list, collections.abc.Sequence) or tp in (tuple, list):
        items = _items(value) if text else value
        if isinstance(items, (str, bytes, dict)) or not isinstance(items, collections.abc.Iterable):
            raise _Mismatch
        items = list(items)
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(items) != len(args):
                raise _Mismatch
            return tuple(_coerce(v, a, text and isinstance(v, str)) for v, a in zip(items, args))
        el = args[0] if args else Any
        return tuple(_coerce(v, el, text and isinstance(v, str)) for v in items)
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise _Mismatch
    return value  # an annotation this module does not interpret: taken as given


def _number(text: str) -> int | float:
    t = text.strip()
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        raise _Mismatch from None


def _decode(text: Any) -> Any:
    if not isinstance(text, str):
        return text
    try:
        return json.loads(text)
    except ValueError:
        return text


def _items(text: Any) -> Any:
    """A command line's sequence: a JSON array ``[1, 2]``, or ``1,2`` (empty text: no items)."""
    if not isinstance(text, str):
        return text
    t = text.strip()
    if t.startswith(("[", "(")):
        try:
            return json.loads("[" + t[1:-1] + "]" if t.startswith("(") else t)
        except ValueError:
            raise _Mismatch from None
    return [v.strip() for v in t.split(",")] if t else []


def _freeze(x: Any) -> Any:
    if isinstance(x, list):
        return tuple(_freeze(v) for v in x)
    return x


def coerce_field(cls: type, name: str, value: Any, *, text: bool = False, where: str | None = None) -> Any:
    """``value`` for field ``name`` of config dataclass ``cls``, in the field's type.

    Parameters
    ----------
    text : bool
        ``value`` is a command line's text (``"0.3"``, ``"1,2,3"``, ``"[1, 2]"``, ``"true"``,
        ``"none"``); otherwise a JSON / Python value (a string for a number field is still
        read as a number).
    where : str, optional
        How the caller names the field in the error (default ``Class.field``).

    Raises
    ------
    ValueError
        ``"<where>=<value>: expected <type>"`` for a value that does not fit, or an
        unknown field (naming the known ones).
    """
    types_ = config_field_types(cls)
    label = where or f"{cls.__name__}.{name}"
    if name not in types_:
        raise ValueError(f"{label}: unknown config field {name!r} of {cls.__name__} "
                         f"(fields: {', '.join(sorted(types_))})")
    tp = types_[name]
    try:
        return _coerce(value, tp, text)
    except _Mismatch:
        shown = value if text else json.dumps(value, default=repr)
        raise ValueError(f"{label}={shown}: expected {type_name(tp)}") from None


def coerce_config(cls: type, values: typing.Mapping[str, Any], *, text: bool = False,
                  where: str | None = None) -> dict[str, Any]:
    """:func:`coerce_field` of every item of ``values`` (field -> value)."""
    return {k: coerce_field(cls, k, v, text=text, where=f"{where}.{k}" if where else None)
            for k, v in values.items()}


def parse_field_text(cls: type, name: str, text: str, *, where: str | None = None) -> Any:
    """A command line's ``FIELD=TEXT`` value in field ``name``'s type (:func:`coerce_field`)."""
    return coerce_field(cls, name, text, text=True, where=where)


def _canonical(value: Any, tp: Any) -> Any:
    """``value`` as the hash sees it: ints of float fields as floats, sequences as tuples
    (best effort: a value that does not fit its type is left as it is)."""
    try:
        return _coerce(value, tp, False)
    except (_Mismatch, TypeError, ValueError):
        return value


def _canonical_tree(x: Any) -> Any:
    """Config dataclasses (nested too) with canonical field values (:func:`_canonical`),
    still dataclasses, so that their fields keep their order in the JSON form."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        try:
            types_ = config_field_types(type(x))
        except TypeError:
            types_ = {}
        changes = {f.name: _canonical_tree(_canonical(getattr(x, f.name), types_.get(f.name, Any)))
                   for f in dataclasses.fields(x) if f.init}
        try:
            return dataclasses.replace(x, **changes)
        except Exception:  # noqa: BLE001 - a dataclass that rejects its canonical values: as it is
            return x
    if isinstance(x, dict):
        return {k: _canonical_tree(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_canonical_tree(v) for v in x]
    return x


def config_to_dict(cfg: Any) -> dict:
    """A frozen config dataclass as a JSON-ready dict (nested dataclasses too)."""
    return to_jsonable(_canonical_tree(cfg), nonfinite="str", sort_keys=True)


def stable_hash(obj: Any, n: int = 16) -> str:
    """Hex digest of a JSON-serialisable object, independent of key order."""
    text = json.dumps(to_jsonable(_canonical_tree(obj), nonfinite="str", sort_keys=True), sort_keys=True,
                      separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def config_hash(cfg: Any) -> str:
    """Stable hash of a config dataclass, including its class name."""
    return stable_hash({"class": type(cfg).__qualname__, "fields": config_to_dict(cfg)})


def _u32(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def stage_rng(seed: int, image_id: str, stage: str) -> np.random.Generator:
    """The generator of one (run seed, image, stage): same inputs, same draws.

    The one derivation of every runner (``tasks.frame.compute_stage``), so all give
    identical results.
    """
    return np.random.default_rng([int(seed), _u32(image_id), _u32(stage)])
