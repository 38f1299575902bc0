"""The live page in a real headless Chromium, fed by a real coordinator and a throttled worker."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest
from selenium import webdriver
from selenium.webdriver.chrome.service import Service

from conftest import System, free_port, start_dash

# Curve points drawn on the page: the raw-trial marker traces of the curve graph.
CURVE_POINTS_JS = """
const g = document.querySelector('#curve-graph .js-plotly-plot');
if (!g || !g.data) return -1;
return g.data.filter(t => t.mode === 'markers').reduce((n, t) => n + (t.x ? t.x.length : 0), 0);
"""


def chromium_paths():
    browser = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    driver = os.environ.get("CHROMEDRIVER") or shutil.which("chromedriver")
    if not browser or not driver:
        pytest.fail(
            "headless Chromium is needed: run dashboards/install-test-deps.sh "
            "(apt-get install -y chromium chromium-driver)",
            pytrace=False,
        )
    return browser, driver


@pytest.fixture
def browser():
    binary, driver = chromium_paths()
    profile = tempfile.mkdtemp(prefix="prehend-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for a in [
        "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--disable-dev-shm-usage", f"--user-data-dir={profile}", "--window-size=1400,1000",
    ]:
        opts.add_argument(a)
    d = webdriver.Chrome(service=Service(executable_path=driver), options=opts)
    d.set_page_load_timeout(30)
    yield d
    d.quit()
    shutil.rmtree(profile, ignore_errors=True)


def wait_http(url: str, proc, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not proc.alive():
            pytest.fail(f"prehend-dash exited:\n{proc.log()}", pytrace=False)
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.3)
    pytest.fail(f"prehend-dash did not serve {url}:\n{proc.log()}", pytrace=False)


def text(browser, element_id: str) -> str:
    """The rendered text of an element, "" while Dash has not rendered it yet."""
    return browser.execute_script(
        "const e = document.getElementById(arguments[0]); return e ? e.innerText : '';", element_id
    )


def poll(fn, timeout: float, what: str, interval: float = 0.25):
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = fn()
        if last:
            return last
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout} s waiting for {what} (last: {last!r})", pytrace=False)


def test_live_page_shows_the_experiment_and_its_curve_grows(system, workers, browser):
    c = system.client
    trials = 120
    id = c.submit({"name": "live-smoke", "kind": "smoke", "seed": 5, "trials": trials})["id"]

    port = free_port()
    dash = system.dash(port)
    url = f"http://127.0.0.1:{port}/"
    wait_http(url, dash)
    assert f"Prehend dashboard: {url}" in poll(dash.log, 10, "the printed URL")

    browser.get(url)
    browser.execute_script("window.__prehend_same_page = 42;")
    # The experiment is listed, queued, before any worker runs.
    poll(lambda: id in text(browser, "experiments"), 20, f"{id} in the experiments table")

    # One worker, throttled, so that the run lasts several seconds.
    workers("w-live", threads=1, throttle_ms=60)
    poll(lambda: "w-live" in text(browser, "workers"), 20, "w-live among the workers alive")
    poll(lambda: "running" in text(browser, "progress"), 30, f"{id} running")
    first = poll(lambda: max(0, browser.execute_script(CURVE_POINTS_JS)), 30, "first curve points")
    assert first < trials, "the experiment ended before the page saw it run; throttle more"
    # The curve gains points while the experiment still runs.
    grown = poll(
        lambda: (n := browser.execute_script(CURVE_POINTS_JS)) > first and n, 30, "the curve to gain points"
    )
    st = c.status(id)
    assert grown < trials or st["state"] == "done"
    assert browser.execute_script("return window.__prehend_same_page") == 42, "the page was reloaded"

    # At the end, every trial is on the curve, and the state is shown as done.
    poll(lambda: browser.execute_script(CURVE_POINTS_JS) == trials, 90, f"all {trials} points on the curve")
    poll(lambda: "done" in text(browser, "progress"), 20, "done on the page")
    poll(
        lambda: f"{trials} / {trials}" in text(browser, "experiments"),
        10,
        "the final count in the table",
    )
    throughput = text(browser, "throughput-graph")
    assert "trials/s" in throughput, throughput
    outcomes = poll(lambda: "items" in (t := text(browser, "outcome-graph")) and t, 15, "outcomes")
    assert f"Trial outcomes ({trials} items)" in outcomes, outcomes
    outcomes = poll(lambda: "pending" not in (t := text(browser, "outcome-graph")) and t, 15, "no pending")
    assert "settled" in outcomes, outcomes
    assert browser.execute_script("return window.__prehend_same_page") == 42, "the page was reloaded"

    shot = os.environ.get("PREHEND_SCREENSHOT")
    if shot:
        Path(shot).parent.mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(shot)
    dash.stop()


def test_a_late_dashboard_draws_the_whole_curve_of_a_finished_experiment(system, workers, browser):
    c = system.client
    id = c.submit({"name": "late", "kind": "smoke", "seed": 6, "trials": 30})["id"]
    workers("w-late")
    assert c.wait(id, timeout=60)["state"] == "done"
    port = free_port()
    dash = system.dash(port)
    url = f"http://127.0.0.1:{port}/"
    wait_http(url, dash)
    browser.get(url)
    poll(lambda: id in text(browser, "progress") and "done" in text(browser, "progress"), 20, f"{id} done")
    # No progress event will come any more: the points are the history read at start.
    poll(lambda: browser.execute_script(CURVE_POINTS_JS) == 30, 20, "the 30 points of the history")
    dash.stop()


def test_the_dashboard_waits_for_a_coordinator_started_after_it(tmp_path, browser):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    http = free_port()
    dash = start_dash(endpoint, http, tmp_path)
    s = None
    try:
        poll(lambda: "retrying" in dash.log(), 30, "the dashboard to say it is waiting")
        assert dash.alive()
        s = System(tmp_path, port=port)
        url = f"http://127.0.0.1:{http}/"
        wait_http(url, dash)
        id = s.client.submit({"name": "after", "kind": "null", "trials": 10})["id"]
        browser.get(url)
        poll(lambda: id in text(browser, "experiments"), 20, f"{id} on the page")
    finally:
        dash.stop()
        if s is not None:
            s.stop_all()
