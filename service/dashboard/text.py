"""Plain-text tables for the terminal, at most ``width`` columns wide.

A table wider than that is cut into column blocks that each repeat the row
labels; a label or cell wider than its share is shortened with "…".
"""

from __future__ import annotations

__all__ = ["fit_table", "WIDTH"]

WIDTH = 100
_GAP = 2


def _cut(s: str, n: int) -> str:
    return s if len(s) <= n else s[: max(1, n - 1)] + "…"


def fit_table(title: str, header: list[str], rows: list[list[str]], *, width: int = WIDTH,
              label_width: int = 28) -> str:
    """``title`` then the table (first column left-aligned labels, the rest right-aligned), each line
    at most ``width`` characters; too many columns continue in further blocks under the first."""
    grid = [header] + rows
    lw = min(label_width, max(len(r[0]) for r in grid))
    cw = [min(width - lw - _GAP, max(len(r[i]) for r in grid)) for i in range(1, len(header))]
    blocks: list[list[int]] = [[]]
    used = lw
    for j, w in enumerate(cw):
        if blocks[-1] and used + _GAP + w > width:
            blocks.append([])
            used = lw
        blocks[-1].append(j)
        used += _GAP + w
    out = [_cut(title, width)]
    for b, cols in enumerate(blocks):
        if b:
            out.append("")
        for i, r in enumerate(grid):
            cells = [_cut(r[0], lw).ljust(lw)] + [_cut(r[j + 1], cw[j]).rjust(cw[j]) for j in cols]
            out.append((" " * _GAP).join(cells).rstrip())
            if i == 0:
                out.append((" " * _GAP).join(["-" * lw] + ["-" * cw[j] for j in cols]))
    return "\n".join(out)
