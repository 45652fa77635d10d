"""The report of real runs, opened from disk in headless Chromium: tables present, every image
loaded, sorting by a column header, a drill-down page, no console error; and the report flow's
Prefect artifacts (headline Markdown, link to the HTML)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from helpers import FAST

from flows.evaluate import evaluate_dataset
from flows.report import artifact_key, report_flow

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
#: where the screenshots go (printed; the test's tmp folder unless set)
SHOTS = os.environ.get("SCENE3D_SCREENSHOTS")


@pytest.fixture(scope="module")
def browser():
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"{CHROMIUM} is not installed (bash scripts/dev.sh test installs it)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(tempfile.mkdtemp(prefix="scene3d-chromium-"),
                                                   executable_path=CHROMIUM, headless=True, args=FLAGS,
                                                   viewport={"width": 1400, "height": 900})
        yield ctx
        ctx.close()


def _open(ctx, url: str):
    page = ctx.new_page()
    problems: list[str] = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.goto(url)
    page.wait_for_load_state("load")
    return page, problems


def _images(page) -> list[list]:
    return page.evaluate("Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth])")


def _column(page, col: int) -> list[str]:
    return page.evaluate(f"Array.from(document.querySelectorAll('#images-table tbody tr'))"
                         f".map(r => r.cells[{col}].getAttribute('data-v') || r.cells[{col}].textContent)")


def test_report_of_real_runs_in_chromium(synth_ws, browser, tmp_path):
    url = synth_ws.url
    evaluate_dataset(dataset="synthrooms", limit=2, workers=2, run_id="web1", configs=FAST, workspace=url)
    changed = {**FAST, "layout": {"nms_dist": 0.2}}
    evaluate_dataset(dataset="synthrooms", limit=2, workers=2, run_id="web2", configs=changed, workspace=url)
    res = report_flow(run_ids=["web2"], out=str(tmp_path / "report.html"), workspace=url)
    assert res["run_id"] == "web2" and res["compared"] == ["web1"] and res["image_pages"] == 2

    # the flow published the headline table and a link to the page
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterKey

    key = artifact_key("web2")
    with get_client(sync_client=True) as client:
        arts = {a.key: a for a in client.read_artifacts(
            artifact_filter=ArtifactFilter(key=ArtifactFilterKey(any_=[key, key + "-html"])))}
    assert arts[key].type == "markdown" and "| layout error (%) |" in arts[key].data
    # Prefect 3 stores a link artifact as Markdown "[text](link)"
    assert arts[key + "-html"].data == f"[dashboard of run web2]({Path(res['paths']['html']).as_uri()})"

    shots = Path(SHOTS) if SHOTS else tmp_path
    shots.mkdir(parents=True, exist_ok=True)
    page, problems = _open(browser, Path(res["paths"]["html"]).as_uri())
    assert page.locator("#images-table tbody tr").count() == 2
    assert page.locator("#headline-delta").count() == 1 and page.locator("#config-diff").count() == 1
    assert page.locator("table").count() >= 10
    imgs = _images(page)
    assert len(imgs) >= 6 and all(ok and w > 0 for _, ok, w in imgs), imgs
    # sort by the first metric column whose values differ between the images
    n_cols = page.locator("#images-table thead th").count()
    col = next(c for c in range(2, n_cols) if len(set(_column(page, c))) == 2)
    header = page.locator("#images-table thead th").nth(col)
    header.click()
    up = _column(page, col)
    assert [float(v) for v in up] == sorted(float(v) for v in up)
    header.click()
    down = _column(page, col)
    assert down == up[::-1] and header.get_attribute("aria-sort") == "descending"
    main_shot = shots / "report-main.png"
    page.screenshot(path=str(main_shot), full_page=True)
    print(f"screenshot: {main_shot}")
    # drill down into the first image
    link = page.locator("#images-table tbody tr a").first
    image_id = link.inner_text()
    link.click()
    page.wait_for_load_state("load")
    assert page.url.endswith(f"/report_files/{image_id}.html")
    assert image_id in page.locator("h1").inner_text()
    imgs = _images(page)
    assert len(imgs) >= 12 and all(ok and w > 0 for _, ok, w in imgs), imgs
    assert {"predicted layout labels", "3D model from above (grey: observed points, red: camera)",
            "predicted − GT layout depth"} <= {alt for alt, _, _ in imgs}
    image_shot = shots / "report-image.png"
    page.screenshot(path=str(image_shot), full_page=True)
    print(f"screenshot: {image_shot}")
    assert problems == []
