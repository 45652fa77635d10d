"""The report's plots: matplotlib (Agg) figures as SVG data URIs, to inline in the page."""

from __future__ import annotations

import base64
import io
import math
from typing import Sequence

__all__ = ["cached", "figure_uri", "trends_plot", "distributions_plot", "stage_seconds_plot"]

#: bump when the plots change, so cached ones are not reused
PLOT_VERSION = "dashboard-plots/3"


def cached(ws, fn, *args):
    """``fn(*args)`` (plots as data URIs: JSON-able), cached in the workspace under a hash of its name
    and inputs."""
    import json

    from scenelib.config import stable_hash

    key = stable_hash([PLOT_VERSION, fn.__name__, json.dumps(args, default=str, sort_keys=True)], 24)
    path = f"{ws.root}/reports/cache/plots/{key}.json"
    if ws.fs.exists(path):
        with ws.fs.open(path, "r") as fh:
            return json.load(fh)
    out = fn(*args)
    ws.fs.makedirs(f"{ws.root}/reports/cache/plots", exist_ok=True)
    with ws.fs.open(path, "w") as fh:
        json.dump(out, fh)
    return out


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_uri(fig) -> str:
    """Close ``fig`` and return it as an ``data:image/svg+xml`` URI (text drawn as paths)."""
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="svg")
    plt.close(fig)
    return "data:image/svg+xml;base64," + base64.b64encode(buf.getvalue()).decode()


def _finite(xs: Sequence[float]) -> list[float]:
    return [float(x) for x in xs if x is not None and not math.isnan(float(x))]


def trends_plot(series: list[tuple[str, bool, list[float]]], labels: list[str], hashes: list[str],
                versions: list[str]) -> str:
    """One small plot per headline metric over the runs (x = run number, 1 = oldest).

    ``series``: (title, higher is better, one value per run; NaN = none). Markers
    are coloured by config hash; a dotted line marks where the code version changes.
    """
    plt = _plt()
    n = len(series)
    cols = 3
    rows = max(1, math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.3 * rows), squeeze=False)
    x = list(range(1, len(labels) + 1))
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    hash_colour = {h: palette[i % len(palette)] for i, h in enumerate(dict.fromkeys(hashes))}
    changes = [i + 0.5 for i in range(1, len(versions)) if versions[i] != versions[i - 1]]
    for ax, (title, higher, ys) in zip(axes.flat, series):
        ax.plot(x, ys, "-", color="#999", lw=1, zorder=1)
        ax.scatter(x, ys, c=[hash_colour[h] for h in hashes], s=18, zorder=2)
        for c in changes:
            ax.axvline(c, color="#555", ls=":", lw=0.8)
        ax.set_title(f"{title} ({'higher' if higher else 'lower'} is better)", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.set_xlim(0.5, len(x) + 0.5)
        step = max(1, len(x) // 10)
        ax.set_xticks(x[::step])
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.supxlabel("run number (oldest = 1; colour = config hash; dotted = new code version)", fontsize=8)
    fig.tight_layout()
    return figure_uri(fig)


def distributions_plot(hists: list[tuple[str, list[float]]]) -> str:
    """Histograms of per-image values, one panel each (NaN images left out, counted in the title)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(hists), figsize=(3.6 * len(hists), 2.6), squeeze=False)
    for ax, (title, vals) in zip(axes.flat, hists):
        v = _finite(vals)
        if v:
            ax.hist(v, bins=min(30, max(5, len(v) // 3)), color="#4c72b0", edgecolor="white")
            ax.axvline(sum(v) / len(v), color="#c44e52", lw=1, label="mean")
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
        missing = len(vals) - len(v)
        ax.set_title(title + (f" ({missing} images without)" if missing else ""), fontsize=9)
        ax.set_ylabel("images", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return figure_uri(fig)


def stage_seconds_plot(seconds: dict[str, list[float]]) -> str:
    """Box plots of the seconds per image of each stage (timing rows; memory is not here)."""
    plt = _plt()
    names = [s for s, v in seconds.items() if _finite(v)]
    fig, ax = plt.subplots(figsize=(max(5.0, 0.9 * len(names) + 1.5), 2.8))
    if names:
        ax.boxplot([_finite(seconds[s]) for s in names], tick_labels=names, showfliers=True)
        ax.set_yscale("log")
    ax.set_ylabel("seconds per image (log)", fontsize=8)
    ax.set_title("seconds per image, by stage", fontsize=9)
    ax.tick_params(axis="x", labelsize=7)
    for lab in ax.get_xticklabels():
        lab.set_rotation(30)
        lab.set_horizontalalignment("right")
    ax.tick_params(axis="y", labelsize=7)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return figure_uri(fig)


def bars_plot(title: str, columns: list[str], rows: list[tuple[str, str, list[float]]]) -> str:
    """A table as grouped bars: one group per row (metric), one bar per column (method),
    the legend beside the axes."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(4.2, 2.6 + 0.22 * max(1, len(columns)) * len(rows)), 2.6))
    width = 0.8 / max(len(columns), 1)
    for j, c in enumerate(columns):
        xs = [i - 0.4 + (j + 0.5) * width for i in range(len(rows))]
        ys = [0.0 if math.isnan(v[j]) else v[j] for _, _, v in rows]
        ax.bar(xs, ys, width, label=c)
    ax.set_xticks(range(len(rows)), [label for _, label, _ in rows], fontsize=8)
    ax.tick_params(axis="y", labelsize=7)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    return figure_uri(fig)
