"""The default report as a reader sees it: ``demxval report`` on every engine, then the index and
each part opened in headless Chromium (Debian's ``chromium``, driven by Playwright), every figure
loaded, no console error, no request leaving the page, no page wider than the window (tables
scroll inside their box), every part reached from the index's links;
a screenshot of each first screen kept in the folder the test prints (``$DEMXVAL_ARTEFACTS``,
default ``./test-artefacts``, then ``browser/``)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from demxval.adapters import ENGINES
from demxval.cli import main
from demxval.studies.quick import QUICK_PARTS

#: the engines the default report runs here: all but Kratos, whose periodic protocols run ~30x slower than
#: LIGGGHTS' (measured 4.5e4-5.2e4 particle-steps/s on packings-smoke; invariance-smoke alone is 42 Kratos runs,
#: ~43 min at its shipped rate), which would take CI past its 25 minutes; tests/test_kratos_stages.py runs
#: Kratos' protocols, periodic boundaries and layers on small scenes
REPORT_ENGINES = ",".join(e for e in ENGINES if e != "kratos")

CHROMIUM = os.environ.get("DEMXVAL_CHROMIUM", "/usr/bin/chromium")
#: the flags of a headless run that reaches out to nothing (no updates, no sync, no QUIC probes)
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]
#: the first screen: a laptop's browser window
VIEWPORT = {"width": 1400, "height": 900}


def _require_chromium() -> None:
    if shutil.which(CHROMIUM) is None:
        msg = f"{CHROMIUM} not found: apt-get install -y chromium (scripts/setup.sh does)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg)
        pytest.skip(msg)


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    """The default report (the quick suite on the engines of :data:`REPORT_ENGINES`), written into a fresh folder."""
    _require_chromium()
    tmp = tmp_path_factory.mktemp("browser")
    assert main(["report", "--store", str(tmp / "store"), "--out", str(tmp / "report"), "--engines", REPORT_ENGINES,
                 "--yes"]) == 0
    return tmp / "report"


@pytest.fixture(scope="module")
def browser():
    """A Chromium page of the first screen's size; every console message, page error and request
    that is not the report's own file is collected."""
    _require_chromium()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix="demxval-chromium-") as profile, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True, args=FLAGS,
                                                    viewport=VIEWPORT)
        page = ctx.new_page()
        seen = {"console": [], "errors": [], "outside": []}
        page.on("console", lambda m: seen["console"].append(f"{m.type}: {m.text}"))
        page.on("pageerror", lambda e: seen["errors"].append(str(e)))
        page.route("**/*", lambda route: (seen["outside"].append(route.request.url), route.abort())
                   if not route.request.url.startswith(("file:", "data:")) else route.continue_())
        yield page, seen
        ctx.close()


@pytest.fixture(scope="module")
def artefacts(request) -> Path:
    folder = Path(os.environ.get("DEMXVAL_ARTEFACTS", "test-artefacts")).resolve() / "browser"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():
        print(f"\nbrowser test: screenshots of each first screen in {folder}")
    return folder


def _open(page, seen, url: str) -> dict:
    """Load ``url``; what a reader would see broken: console errors, page errors, requests out,
    images not loaded."""
    for v in seen.values():
        v.clear()
    page.goto(url, wait_until="load")
    images = page.evaluate("() => [...document.images].map(i => ({src: i.src.slice(0, 40), ok: i.complete "
                           "&& i.naturalWidth > 0}))")
    return {"console errors": [m for m in seen["console"] if m.startswith("error")], "page errors": list(seen["errors"]),
            "requests out": list(seen["outside"]), "images": images,
            "title": page.title(), "h1": page.locator("h1").first.inner_text(),
            "width": page.evaluate("() => document.documentElement.scrollWidth")}


#: parts of the default report that are tables only (the invariance checks: a verdict per twin)
TABLES_ONLY = {"invariance-smoke"}


@pytest.mark.slow
def test_the_default_report_renders_in_chromium_with_every_figure(report, browser, artefacts):
    """Index and every part: nothing broken, nothing wider than the window, the first screen decides."""
    page, seen = browser
    index = _open(page, seen, (report / "report.html").as_uri())
    page.screenshot(path=str(artefacts / "index.png"))
    links = page.eval_on_selector_all("a[href$='report.html']", "els => els.map(e => e.href)")
    assert index["console errors"] == index["page errors"] == index["requests out"] == []
    assert index["h1"].startswith("demxval") and len(links) == len(QUICK_PARTS), (index, links)
    assert "FAILs come from" in page.locator("table").first.inner_text()  # the index says where FAILs come from
    for url in links:  # each part, reached as a reader would: from the index
        part = _open(page, seen, url)
        name = Path(url).parent.name
        page.screenshot(path=str(artefacts / f"{name}.png"))
        assert part["console errors"] == part["page errors"] == part["requests out"] == [], (name, part)
        assert all(i["ok"] for i in part["images"]), (name, part["images"])
        assert part["images"] or name in TABLES_ONLY, f"{name}: no figure"
        assert part["h1"].startswith("demxval:"), (name, part["h1"])
        assert part["width"] <= VIEWPORT["width"], f"{name}: the page is {part['width']} px wide (a table overflows)"
        _first_screen_decides(page, name)
    assert sorted(p.name for p in artefacts.iterdir()) == sorted(["index.png", *(f"{p}.png" for p in QUICK_PARTS)])


def _first_screen_decides(page, name: str) -> None:
    """The per-engine counts start on the first screen, and every section below it is folded, its heading
    inside its fold (:data:`FOLD_JS`)."""
    first = page.locator("div.first").first
    box = first.bounding_box()
    assert box and box["y"] < VIEWPORT["height"] / 4, (name, box)
    assert "FAILs come from" in first.inner_text(), name
    assert page.evaluate("() => [...document.querySelectorAll('h2')].every(h => h.closest('details.sec'))"), name
    outside = page.evaluate(FOLD_JS)
    assert outside == [], (name, outside)


#: the headings drawn outside their fold: a section's h2 must sit inside its <summary>, beside the fold's marker
#: and on its first line (issue 18: a long "Agreement between engines" heading, an inline-block wider than what
#: the marker leaves, dropped to the line below the marker and out of the fold's line)
FOLD_JS = """() => [...document.querySelectorAll('details.sec > summary > h2')].filter(h => {
  const s = h.parentElement.getBoundingClientRect(), b = h.getBoundingClientRect();
  const line = parseFloat(getComputedStyle(h).fontSize);
  return !(b.left > s.left && b.right <= s.right + 0.5 && b.top >= s.top - 0.5 && b.bottom <= s.bottom + 0.5
           && b.top < s.top + line);
}).map(h => h.innerText)"""
