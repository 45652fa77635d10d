"""The dashboard: one HTML page of a run (the paper's tables, a comparison with another run,
trends over the dataset's runs, per-image distributions and a sortable per-image table)
and one page per image in a folder beside it."""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass, field

from scenelib.evaluation.tables import TABLES, Table, TableSpec, summarize

from ..errors import UserError
from . import html as H
from .catalog import FAMILY_NOTES, HEADLINE, MEMORY_METRICS, higher_is_better, method_note, metric_note
from .data import (IMAGE_COLUMNS, RunInfo, config_diff, image_rows, load_runs, pipeline_method, run_pools,
                   stage_names)
from .images import DEPTH_CMAP, ERROR_CMAP, colour_bar, image_panels
from .plots import bars_plot, cached, distributions_plot, stage_seconds_plot, trends_plot
from .text import fit_table

__all__ = ["Dashboard", "build_dashboard", "resolve_runs", "report_tables", "compare_tables", "headline_pairs",
           "MEMORY_TABLE"]

#: the memory rows of the ``timing`` family, in a table of their own (never among seconds)
MEMORY_TABLE = TableSpec("timing", "Memory per image (MiB, mean)", (("peak_rss_mb", "Peak RSS"),), digits=0)
#: the paper's tables with the seconds table holding seconds only
_SECONDS = TableSpec("timing", "Seconds per image (mean)", (), digits=3)


@dataclass
class Dashboard:
    """What :func:`build_dashboard` wrote and computed."""

    html: str                              # the main page
    folder: str                            # the image pages and pictures
    run_id: str
    compared: list[str]
    tables: list[Table]
    text: str                              # the terminal version (≤ 100 columns)
    headline_markdown: str
    image_pages: int
    seconds: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------- tables
def report_tables(rows: list[dict]) -> list[Table]:
    """The paper's tables of metric rows, pooled by ``summarize``; memory rows in their own table."""
    secs = [r for r in rows if not (r["family"] == "timing" and r["metric"] in MEMORY_METRICS)]
    mem = [r for r in rows if r["family"] == "timing" and r["metric"] in MEMORY_METRICS]
    specs = tuple(_SECONDS if s.family == "timing" else s for s in TABLES)
    out = summarize(secs, tables=specs)
    if mem:
        out += summarize(mem, tables=(MEMORY_TABLE,))
    return out


def _cells(tables: list[Table]) -> dict[tuple[str, str, str], tuple[float, Table, str]]:
    """(family, metric, column) → (value, table, row label)."""
    out = {}
    for t in tables:
        for metric, label, vals in t.rows:
            for c, v in zip(t.columns, vals):
                out[(t.spec.family, metric, c)] = (v, t, label)
    return out


def compare_tables(a: list[Table], b: list[Table]) -> list[dict]:
    """Every figure present in both: ``{family, metric, label, method, a, b, delta, higher_better}``."""
    ca, cb = _cells(a), _cells(b)
    out = []
    for key, (va, t, label) in ca.items():
        if key not in cb:
            continue
        vb = cb[key][0]
        fam, met, col = key
        out.append({"family": fam, "metric": met, "label": label, "title": t.title, "method": col, "a": va,
                    "b": vb, "delta": va - vb, "higher_better": higher_is_better(fam, met),
                    "digits": t.spec.digits})
    return out


def headline_pairs(a: list[Table], b: list[Table], method_a: str | None,
                   method_b: str | None) -> list[tuple[str, str, str, float, float, int]]:
    """The headline figures of each run's own method: ``(family, metric, label, a, b, digits)``."""
    ca, cb = _cells(a), _cells(b)
    out = []
    for fam, met, label in HEADLINE:
        x, y = ca.get((fam, met, method_a or "")), cb.get((fam, met, method_b or ""))
        if x or y:
            out.append((fam, met, label, x[0] if x else math.nan, y[0] if y else math.nan,
                        (x or y)[1].spec.digits))
    return out


def _headline(tables: list[Table], method: str | None) -> list[tuple[str, str, str, float, int]]:
    cells = _cells(tables)
    out = []
    for fam, met, label in HEADLINE:
        hit = cells.get((fam, met, method or ""))
        if hit:
            out.append((fam, met, label, hit[0], hit[1].spec.digits))
    return out


# --------------------------------------------------------------------------- runs
def _start(info: RunInfo | None, pool: list[dict]) -> float:
    if info and info.started_at:
        return info.started_at.timestamp()
    import datetime as _dt

    firsts = [r["first_at"] for r in pool if r.get("first_at")]
    return _dt.datetime.fromisoformat(min(firsts)).timestamp() if firsts else 0.0


def _dataset_of(info: RunInfo | None, pool: list[dict]) -> str | None:
    if info and info.dataset:
        return info.dataset
    ds = [r["dataset"] for r in pool if r.get("dataset")]
    return ds[0] if ds else None


def resolve_runs(ws, run_ids: list[str] | None, dataset: str | None):
    """``(primary, [compared…], runs, pools)``: the run reported, the runs it is compared with.

    No run given: the latest run (of ``dataset``, if given), compared with the one
    before it. One run: compared with the run of its dataset before it. Several:
    the first compared with each of the others.
    """
    pools = run_pools(ws)
    runs = load_runs(ws)
    if not pools:
        raise UserError(f"no metric rows in workspace {ws.url} (run `scene3d evaluate` first)")
    order = sorted(pools, key=lambda r: (_start(runs.get(r), pools[r]), r))
    if run_ids:
        missing = [r for r in run_ids if r not in pools]
        if missing:
            have = ", ".join(order[-5:])
            raise UserError(f"no metric rows for run(s) {', '.join(missing)} (latest runs with metrics: {have})")
        primary, others = run_ids[0], list(dict.fromkeys(r for r in run_ids[1:] if r != run_ids[0]))
    else:
        cands = [r for r in order if dataset is None or _dataset_of(runs.get(r), pools[r]) == dataset]
        if not cands:
            known = sorted({d for r in order if (d := _dataset_of(runs.get(r), pools[r]))})
            raise UserError(f"no runs of dataset {dataset!r} with metric rows (datasets with runs: "
                            f"{', '.join(known) or 'none'})")
        primary, others = cands[-1], []
    if not others:
        ds = _dataset_of(runs.get(primary), pools[primary])
        same = [r for r in order if _dataset_of(runs.get(r), pools[r]) == ds]
        i = same.index(primary)
        others = [same[i - 1]] if i > 0 else []
    return primary, others, runs, pools, order


# --------------------------------------------------------------------------- HTML sections
def _run_facts(rid: str, info: RunInfo | None, pool: list[dict]) -> dict[str, str]:
    codes = {r.get("code_version") for r in pool if r.get("code_version")}
    hashes = {r.get("config_hash") for r in pool if r.get("config_hash")}
    return {"run": rid,
            "dataset / split": f"{_dataset_of(info, pool) or '?'} / {(info.split if info else None) or '?'}",
            "started": info.when if info else "",
            "status": (info.status or "") if info else "(no run record)",
            "images ok / failed / reused": ("" if not info else
                                            f"{info.n_ok if info.n_ok is not None else '–'} / "
                                            f"{info.n_failed if info.n_failed is not None else '–'} / "
                                            f"{info.n_reused if info.n_reused is not None else '–'}"),
            "duration": f"{info.duration_s:.0f} s" if info and info.duration_s is not None else "",
            "code version": (info.code_version if info and info.code_version else ", ".join(sorted(codes))),
            "config hash": (info.config_hash if info and info.config_hash else ", ".join(sorted(hashes)))}


def _family_label(t: Table) -> str:
    return "memory" if t.spec.title == MEMORY_TABLE.title else t.spec.family


def _bar_plots(cells: list) -> dict[str, str]:
    """The bar charts of the paper's tables, from their cells: ``{title: data URI}``."""
    return {title: bars_plot(title, list(cols), [tuple(r) for r in rows]) for _, title, cols, rows in cells}


def _paper_section(ws, tables: list[Table]) -> str:
    plots = cached(ws, _bar_plots, [(t.spec.family, t.spec.title, t.columns, t.rows) for t in tables
                                    if t.spec.title != MEMORY_TABLE.title and t.spec.family not in ("timing", "status")])
    parts = ["<p class='note'>Pixels and voxels are pooled over the dataset (Σnum/Σden), as the paper pools; "
             "segmentation MeanCov and the frame error are means of per-image values; layout error is in "
             "percent. Hover a column for its method, a row for its metric.</p>"]
    methods: set[str] = set()
    for t in tables:
        methods |= set(t.columns)
        fam = _family_label(t)
        head = [fam] + t.columns
        rows = []
        for metric, label, vals in t.rows:
            rows.append(f"<tr><td class='l' title='{H.esc(metric_note(t.spec.family, metric))}'>{H.esc(label)}"
                        f"</td>" + "".join(H.num_cell(v, t.spec.digits) for v in vals) + "</tr>")
        rows.append("<tr class='muted'><td class='l'>images</td>" + "".join(f"<td>{n}</td>" for n in t.n_images)
                    + "</tr>")
        img = plots.get(t.spec.title)
        parts.append(f"<h3>{H.esc(t.title)}</h3><p class='note'>{H.esc(FAMILY_NOTES.get(fam, ''))}</p>"
                     "<div class='tables'>"
                     + H.table(head, rows, titles=[""] + [method_note(c) for c in t.columns])
                     + (f"<img class='plot' alt='{H.esc(t.title)} by method' src='{img}'>" if img else "")
                     + "</div>")
    parts.append("<h3>Methods</h3><dl class='methods'>" + "".join(
        f"<dt>{H.esc(m)}</dt><dd>{H.esc(method_note(m))}</dd>" for m in sorted(methods)) + "</dl>")
    return "".join(parts)


def _facts_table(facts: list[dict[str, str]]) -> str:
    keys = list(facts[0])
    rows = [f"<tr><td class='l'>{H.esc(k)}</td>" + "".join(f"<td class='l'>{H.esc(f[k])}</td>" for f in facts)
            + "</tr>" for k in keys[1:]]
    return H.table([""] + [f["run"] for f in facts], rows)


def _comparison_section(primary: str, comp: dict, info_a: RunInfo | None, info_b: RunInfo | None,
                        facts: list[dict]) -> str:
    other, cmp = comp["other"], comp["cmp"]
    parts = [f"<h3>{H.esc(primary)} against {H.esc(other)}</h3>",
             "<p class='note'>Δ = this run − the other; green: better, red: worse (each metric's direction: "
             "errors, seconds and memory lower, the rest higher).</p>", _facts_table(facts)]
    if comp["heads"]:
        rows = [f"<tr><td class='l' title='{H.esc(metric_note(f, m))}'>{H.esc(label)}</td>"
                f"{H.num_cell(a, d)}{H.num_cell(b, d)}{H.delta_cell(a, b, higher_is_better(f, m), d)}</tr>"
                for f, m, label, a, b, d in comp["heads"]]
        parts.append(H.table([f"headline ({comp['ma']} / {comp['mb']})", primary, other, "Δ"], rows,
                             ident="headline-delta"))
    rows = [f"<tr><td class='l'>{H.esc(c['title'])}</td><td class='l'>{H.esc(c['label'])}</td>"
            f"<td class='l'>{H.esc(c['method'])}</td>{H.num_cell(c['a'], c['digits'])}"
            f"{H.num_cell(c['b'], c['digits'])}{H.delta_cell(c['a'], c['b'], c['higher_better'], c['digits'])}</tr>"
            for c in cmp]
    parts.append(f"<details><summary>every figure of both runs, same method ({len(cmp)})</summary>"
                 + H.table(["table", "metric", "method", primary, other, "Δ"], rows, cls="sortable", left=3)
                 + "</details>")
    diff = config_diff(info_a.config if info_a else {}, info_b.config if info_b else {})
    if not (info_a and info_b and info_a.config and info_b.config):
        parts.append("<p class='note'>No configuration recorded for one of the runs (no run record).</p>")
    elif not diff:
        parts.append("<p class='note'>Same configuration: the differences come from the code or the data.</p>")
    else:
        rows = [f"<tr><td class='l'><code>{H.esc(k)}</code></td><td class='l'>{H.esc(a)}</td>"
                f"<td class='l'>{H.esc(b)}</td></tr>" for k, a, b in diff]
        parts.append(f"<h3>Configuration differences ({len(diff)})</h3>"
                     + H.table(["setting", primary, other], rows, left=3, ident="config-diff"))
    return "".join(parts)


def _trend_section(ws, ws_order: list[str], runs: dict[str, RunInfo], pools: dict[str, list[dict]],
                   dataset: str | None) -> tuple[str, list[str]]:
    same = [r for r in ws_order if _dataset_of(runs.get(r), pools[r]) == dataset]
    if len(same) < 2:
        return (f"<p class='note'>Only {len(same)} run of dataset {H.esc(dataset)} has metrics: no trend yet.</p>",
                same)
    series: dict[tuple[str, str], list[float]] = {(f, m): [] for f, m, _ in HEADLINE}
    hashes, versions, methods = [], [], []
    for rid in same:
        pool = pools[rid]
        method = pipeline_method(pool)
        methods.append(method or "")
        rows = [dict(r, run_id=rid, image_id=None) for r in pool if r["method"] == method]
        cells = _cells(summarize(rows))
        for f, m, _ in HEADLINE:
            hit = cells.get((f, m, method or ""))
            series[(f, m)].append(hit[0] if hit else math.nan)
        facts = _run_facts(rid, runs.get(rid), pool)
        hashes.append(facts["config hash"])
        versions.append(facts["code version"])
    plot = cached(ws, trends_plot, [(label, higher_is_better(f, m), series[(f, m)]) for f, m, label in HEADLINE],
                  same, hashes, versions)
    rows = []
    for i, rid in enumerate(same):
        info = runs.get(rid)
        rows.append(f"<tr><td data-v='{i + 1}'>{i + 1}</td><td class='l'>{H.esc(rid)}</td>"
                    f"<td class='l'>{H.esc(info.when if info else '')}</td><td class='l'>{H.esc(methods[i])}</td>"
                    f"<td class='l'><code>{H.esc(versions[i])}</code></td><td class='l'><code>{H.esc(hashes[i])}"
                    "</code></td>" + "".join(H.num_cell(series[(f, m)][i], 3) for f, m, _ in HEADLINE) + "</tr>")
    table = H.table(["#", "run", "started", "method", "code version", "config hash"]
                    + [label for _, _, label in HEADLINE], rows, cls="sortable", left=6)
    return (f"<p class='note'>{len(same)} runs of dataset {H.esc(dataset)}, oldest first; each point is a run's "
            f"pooled figure for its own method.</p><img class='plot' alt='trends' src='{plot}'>"
            f"<details open><summary>the points: run, code version, config hash</summary>{table}</details>", same)


# --------------------------------------------------------------------------- image pages
def _legend_layout() -> str:
    from scenelib.scene import LAYOUT_COLOURS, LAYOUT_NAMES

    return "<p class='legend'>" + "".join(
        f"<span><i class='sw' style='background:rgb{tuple(int(c) for c in LAYOUT_COLOURS[k])}'></i>"
        f"{H.esc(LAYOUT_NAMES[k].replace('_', ' '))}</span>" for k in range(1, 6)) + \
        "<span><i class='sw' style='background:rgb(0,0,0)'></i>none / object</span></p>"


def _image_page(ws, run_id: str, dataset: str, row, rows_of_image: list[dict], stages: list[str],
                main_name: str, prev_next: tuple[str | None, str | None], put_png, bars: dict[str, str]) -> str:
    panels, facts = image_panels(ws, run_id, dataset, row.image_id)
    figs = []
    for p in panels:
        if p.load is None or p.name is None:
            figs.append(f"<figure><div class='missing'>{H.esc(p.note or 'not computed')}</div>"
                        f"<figcaption>{H.esc(p.caption)}</figcaption></figure>")
        else:
            src = put_png(p.name, p.load)
            figs.append(f"<figure><img alt='{H.esc(p.caption)}' src='{src}'><figcaption>{H.esc(p.caption)}"
                        + (f" — {H.esc(p.note)}" if p.note else "") + "</figcaption></figure>")
    scales = []
    if facts.get("vmax"):
        scales.append(f"<span class='bar'>depth <img alt='depth scale' src='{bars['depth']}'> 0 – "
                      f"{facts['vmax']:.2f} m ({DEPTH_CMAP}; dark grey: no depth)</span>")
    if facts.get("emax"):
        scales.append(f"<span class='bar'>error <img alt='error scale' src='{bars['error']}'> "
                      f"−{facts['emax']:.2f} – +{facts['emax']:.2f} m ({ERROR_CMAP}; red: model farther)</span>")
    # per-stage timings and status
    err = dict(row.errors)
    st_rows = []
    for s in stages:
        if s in err:
            st_rows.append(f"<tr class='bad'><td class='l'>{H.esc(s)}</td><td>–</td><td class='w'>failed: "
                           f"{H.esc(err[s])}</td></tr>")
        elif s in row.seconds:
            st_rows.append(f"<tr><td class='l'>{H.esc(s)}</td>{H.num_cell(row.seconds[s], 2)}<td class='l'>ok</td></tr>")
        else:
            st_rows.append(f"<tr><td class='l'>{H.esc(s)}</td><td>–</td><td class='l muted'>not computed</td></tr>")
    for s, msg in row.errors:
        if s not in stages:
            st_rows.append(f"<tr class='bad'><td class='l'>{H.esc(s)}</td><td>–</td><td class='w'>{H.esc(msg)}</td></tr>")
    # this image's figures, every method: the paper's tables for this one image
    figs_html = []
    for t in report_tables(rows_of_image):
        if t.spec.family in ("timing", "status"):
            continue
        trs = [f"<tr><td class='l' title='{H.esc(metric_note(t.spec.family, metric))}'>{H.esc(label)}</td>"
               + "".join(H.num_cell(v, t.spec.digits) for v in vals) + "</tr>" for metric, label, vals in t.rows]
        figs_html.append(f"<div><h3>{H.esc(t.title)}</h3>"
                         + H.table([t.spec.family] + t.columns, trs, titles=[""] + [method_note(c) for c in t.columns])
                         + "</div>")
    prev, nxt = prev_next
    nav = [("← report", f"../{main_name}")] + ([("previous", f"{prev}.html")] if prev else []) \
        + ([("next", f"{nxt}.html")] if nxt else [])
    body = (f"<h2>Status: {H.esc(row.status)}</h2>"
            + "".join(f"<p class='bad'>{H.esc(s)}: {H.esc(m)}</p>" for s, m in row.errors)
            + f"<div class='grid'>{''.join(figs)}</div><p>{' '.join(scales)}</p>{_legend_layout()}"
            + "<h2>Stages</h2>" + H.table(["stage", "seconds", "status"], st_rows, left=1)
            + (f"<p class='note'>peak memory {row.peak_rss_mb:.0f} MiB</p>" if not math.isnan(row.peak_rss_mb) else "")
            + "<h2>This image's figures</h2><div class='tables'>" + "".join(figs_html) + "</div>")
    return H.page(f"{row.image_id} — run {run_id}", f"dataset {H.esc(dataset)}", nav, body)


# --------------------------------------------------------------------------- the whole report
def _text(primary: str, tables: list[Table], comps: list[dict]) -> str:
    parts = []
    for t in tables:
        head = [_family_label(t)] + t.columns
        rows = [[label] + [H.fmt(v, t.spec.digits) for v in vals] for _, label, vals in t.rows]
        rows.append(["images"] + [str(n) for n in t.n_images])
        parts.append(fit_table(f"{t.title} — run {primary}", head, rows))
    for c in comps:
        rows = []
        for f, m, label, a, b, d in c["heads"]:
            delta = a - b
            word = "" if math.isnan(delta) or abs(delta) < 0.5 * 10 ** -d else \
                ("better" if (delta > 0) == higher_is_better(f, m) else "worse")
            rows.append([label, H.fmt(a, d), H.fmt(b, d), "–" if math.isnan(delta) else f"{delta:+.{d}f}", word])
        if rows:
            parts.append(fit_table(f"{primary} ({c['ma']}) against {c['other']} ({c['mb']})",
                                   ["headline", primary, c["other"], "Δ", ""], rows))
    return "\n\n".join(parts) + "\n"


def _markdown_headline(primary: str, method: str | None, heads, comps: list[dict]) -> str:
    lines = [f"### scene3d run `{primary}` ({method or 'no pipeline method'})", ""]
    if comps:
        c = comps[0]
        lines += [f"| metric | {primary} | {c['other']} | Δ |", "|---|---:|---:|---:|"]
        for f, m, label, a, b, d in c["heads"]:
            delta = a - b
            mark = "" if math.isnan(delta) or abs(delta) < 0.5 * 10 ** -d else \
                (" (better)" if (delta > 0) == higher_is_better(f, m) else " (worse)")
            lines.append(f"| {label} | {H.fmt(a, d)} | {H.fmt(b, d)} | "
                         f"{'–' if math.isnan(delta) else f'{delta:+.{d}f}'}{mark} |")
    else:
        lines += [f"| metric | {primary} |", "|---|---:|"]
        lines += [f"| {label} | {H.fmt(v, d)} |" for f, m, label, v, d in heads]
    return "\n".join(lines) + "\n"


def build_dashboard(ws, run_ids: list[str] | None = None, *, dataset: str | None = None, out: str | None = None,
                    confusion: dict[str, str] | None = None, images: bool = True) -> Dashboard:
    """Write the dashboard of a run (see the module doc) and return what it holds.

    Parameters
    ----------
    run_ids : the run reported first, then the runs it is compared with
        (default: the latest run of ``dataset``, compared with the one before).
    out : the main page (``.html``); the image pages go to ``<stem>_files/``.
    confusion : paths of the retrieval confusion files (``png``, ``csv``, ``json``) to embed / link.
    images : whether to write the per-image pages.
    """
    import base64

    import fsspec

    t0 = time.perf_counter()
    secs: dict[str, float] = {}
    primary, others, runs, pools, order = resolve_runs(ws, list(run_ids or []), dataset)
    secs["runs"] = time.perf_counter() - t0
    out = out or f"{ws.reports_dir}/{primary}.html"
    if not out.endswith(".html"):
        raise UserError(f"--out must name an .html file, got {out!r}")
    fs, path = fsspec.core.url_to_fs(out)
    stem = path[: -len(".html")]
    main_name = stem.rsplit("/", 1)[-1] + ".html"
    folder_name = stem.rsplit("/", 1)[-1] + "_files"
    folder = f"{stem}_files"
    fs.makedirs(f"{folder}/img", exist_ok=True)

    t = time.perf_counter()
    rows = ws.read_metrics([primary]).to_pylist()
    tables = report_tables(rows)
    method = pipeline_method(rows)
    info = runs.get(primary)
    ds_name = _dataset_of(info, pools[primary]) or ""
    comps = []
    for o in others:
        # the other run's figures from its cached per-run sums (the same pooled figures, see .data)
        rows_o = [dict(r, run_id=o, image_id=None) for r in pools[o]]
        tables_o, method_o = report_tables(rows_o), pipeline_method(rows_o)
        comps.append({"other": o, "cmp": compare_tables(tables, tables_o), "ma": method, "mb": method_o,
                      "heads": headline_pairs(tables, tables_o, method, method_o)})
    secs["tables"] = time.perf_counter() - t

    t = time.perf_counter()
    trend_html, _ = _trend_section(ws, order, runs, pools, dataset or ds_name)
    secs["trends"] = time.perf_counter() - t

    t = time.perf_counter()
    errors = ws.read_errors([primary]).to_pylist()
    imgs = image_rows(rows, errors, method)
    stages = stage_names()
    dist = cached(ws, distributions_plot, [(name, [r.values[name] for r in imgs])
                                           for name in ("layout err %", "layout depth err m", "occupancy F")])
    per_stage = {s: [r.seconds[s] for r in imgs if s in r.seconds] for s in stages}
    stage_plot = cached(ws, stage_seconds_plot, per_stage) if any(per_stage.values()) else ""
    secs["distributions"] = time.perf_counter() - t

    # per-image pages
    t = time.perf_counter()
    written: set[str] = set(p.rsplit("/", 1)[-1] for p in fs.ls(f"{folder}/img", detail=False))

    def put_png(name: str, load) -> str:
        """The picture ``name`` in the folder (copied from the cache once: names are unique)."""
        if name not in written:
            with fs.open(f"{folder}/img/{name}", "wb") as fh:
                fh.write(load())
            written.add(name)
        return f"img/{name}"

    bars = {k: "data:image/png;base64," + base64.b64encode(colour_bar(c)).decode()
            for k, c in (("depth", DEPTH_CMAP), ("error", ERROR_CMAP))}
    by_image: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_image[r["image_id"]].append(r)
    ids = [r.image_id for r in imgs]
    n_pages = 0
    if images:
        for k, row in enumerate(imgs):
            page = _image_page(ws, primary, ds_name, row, by_image.get(row.image_id, []), stages, main_name,
                               (ids[k - 1] if k else None, ids[k + 1] if k + 1 < len(ids) else None), put_png, bars)
            with fs.open(f"{folder}/{row.image_id}.html", "w") as fh:
                fh.write(page)
            n_pages += 1
    secs["image_pages"] = time.perf_counter() - t

    # the main page
    t = time.perf_counter()
    heads = _headline(tables, method)
    facts = [_run_facts(primary, info, pools[primary])] + [_run_facts(o, runs.get(o), pools[o]) for o in others]
    parts = ["<h2 id='run'>Run</h2>", _facts_table(facts[:1])]
    if heads:
        parts.append(f"<h3>Headline ({H.esc(method)})</h3>" + H.table(
            ["metric", primary], [f"<tr><td class='l' title='{H.esc(metric_note(f, m))}'>{H.esc(label)}</td>"
                                  f"{H.num_cell(v, d)}</tr>" for f, m, label, v, d in heads]))
    parts += ["<h2 id='tables'>The paper's tables</h2>", _paper_section(ws, tables)]
    parts.append("<h2 id='compare'>Comparison</h2>")
    if not comps:
        parts.append("<p class='note'>No earlier run of this dataset to compare with.</p>")
    for c, f in zip(comps, facts[1:]):
        parts.append(_comparison_section(primary, c, info, runs.get(c["other"]), [facts[0], f]))
    parts += ["<h2 id='trends'>Trends</h2>", trend_html]
    parts += ["<h2 id='distributions'>Distributions</h2>",
              f"<p class='note'>Per image, {H.esc(method)}: layout error, layout depth error and occupancy "
              f"F-score (2PR/(P+R) of the image's voxel precision and recall).</p>",
              f"<img class='plot' alt='per-image distributions' src='{dist}'>"]
    if stage_plot:
        parts.append(f"<img class='plot' alt='seconds per stage' src='{stage_plot}'>")
    mem = [r.peak_rss_mb for r in imgs if not math.isnan(r.peak_rss_mb)]
    if mem:
        parts.append(f"<p class='note'>Peak memory per image (MiB, in its own table above): median "
                     f"{sorted(mem)[len(mem) // 2]:.0f}, max {max(mem):.0f}.</p>")
    # per-image table
    cols = list(IMAGE_COLUMNS)
    trs = []
    for r in imgs:
        link = (f"<a href='{folder_name}/{H.esc(r.image_id)}.html'>{H.esc(r.image_id)}</a>" if images
                else H.esc(r.image_id))
        total = sum(r.seconds.values()) if r.seconds else math.nan
        trs.append(f"<tr{' class=bad' if r.status.startswith('failed') else ''}><td class='l'>{link}</td>"
                   f"<td class='l'>{H.esc(r.status)}</td>"
                   + "".join(H.num_cell(r.values[c], 1 if c == "layout err %" else 3) for c in cols)
                   + H.num_cell(total, 1) + "</tr>")
    parts += [f"<h2 id='images'>Images ({len(imgs)})</h2><p class='note'>Click a column to sort; an image opens its "
              "page (inputs, ground truth, the model's labels, depth, errors, instances and 3D views).</p>",
              H.table(["image", "status"] + cols + ["seconds"], trs, cls="sortable", left=2, ident="images-table")]
    failed = [r for r in imgs if r.errors or r.status.startswith("failed")]
    parts.append(f"<h2 id='failed'>Failed images ({len(failed)})</h2>")
    if failed:
        parts.append(H.table(["image", "stage", "error"], [
            f"<tr><td class='l'><a href='{folder_name}/{H.esc(r.image_id)}.html'>{H.esc(r.image_id)}</a></td>"
            f"<td class='l'>{H.esc(s)}</td><td class='w'>{H.esc(m)}</td></tr>"
            for r in failed for s, m in (r.errors or [("", "status not ok")])], left=3))
    else:
        parts.append("<p class='note'>None.</p>")
    parts.append("<h2 id='retrieval'>Retrieval confusion</h2>")
    if confusion and confusion.get("png"):
        with fsspec.open(confusion["png"], "rb") as fh:
            uri = "data:image/png;base64," + base64.b64encode(fh.read()).decode()
        rel = {k: v.rsplit("/", 1)[-1] for k, v in confusion.items()}
        parts.append("<p class='note'>Top-1 and top-10 confusion of the test regions' retrieved exemplars "
                     "(rows: true category, columns: predicted, numbered alike; white 0, black 1). Files: "
                     + ", ".join(f"<a href='{H.esc(rel[k])}'>{k.upper()}</a>" for k in ("csv", "json") if k in rel)
                     + f".</p><img class='plot confusion' alt='retrieval confusion' src='{uri}'>")
    else:
        parts.append("<p class='note'>No retrieval evaluations in this run.</p>")
    nav = [(t_, f"#{a}") for t_, a in (("run", "run"), ("tables", "tables"), ("comparison", "compare"),
                                       ("trends", "trends"), ("distributions", "distributions"),
                                       ("images", "images"), ("failed", "failed"), ("retrieval", "retrieval"))]
    sub = (f"dataset {H.esc(ds_name)} · method {H.esc(method or '?')} · "
           + (f"compared with {H.esc(', '.join(others))}" if others else "no earlier run"))
    doc = H.page(f"scene3d report — {primary}", sub, nav, "".join(parts))
    with fs.open(path, "w") as fh:
        fh.write(doc)
    secs["main_page"] = time.perf_counter() - t
    secs["total"] = time.perf_counter() - t0
    main_url = out if "://" in out else path
    return Dashboard(html=main_url, folder=folder, run_id=primary, compared=others, tables=tables,
                     text=_text(primary, tables, comps), headline_markdown=_markdown_headline(primary, method, heads, comps),
                     image_pages=n_pages, seconds=secs)
