"""The worked examples of docs/extending.md run as written, in order, and print what they say."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_document_has_the_three_examples():
    text = DOC.read_text()
    for heading in ("## A method", "## A stage", "## A metric"):
        assert heading in text
    assert len(_blocks()) == 4


def test_the_examples_run(capsys, monkeypatch):
    import sys
    import types

    from tasks.registry import _REGISTRY

    module = types.ModuleType("extending_example")  # dataclasses look their module up
    monkeypatch.setitem(sys.modules, module.__name__, module)
    namespace = module.__dict__
    try:
        for code in _blocks():
            exec(compile(code, str(DOC), "exec"), namespace)  # noqa: S102 - the project's own docs
    finally:
        for name in ("holes", "holes_eval"):  # leave the registry as it was
            _REGISTRY.pop(name, None)
    out = capsys.readouterr().out
    assert "flat wall: layout depth error" in out
    assert re.search(r"missing depth: \d+\.\d% of the image", out)
    assert "object_pixels_missing" in out
    # the examples computed real figures
    share = namespace["result"].share
    assert 0.0 < share < 1.0
    row = namespace["mine"][0]
    assert row["den"] > 0 and row["value"] == pytest.approx(row["num"] / row["den"])
