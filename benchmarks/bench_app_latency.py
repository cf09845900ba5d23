"""Slider latency of the app: seconds from releasing a gain slider to the new plotted data,
with one session and with two sessions releasing at the same moment.

Starts ``twinrotor app`` on a free local port, opens it in headless chromium (Playwright),
drags the pitch kp_e slider ``--drags`` times and prints, per release, the wall time until
the plotted psi data changed in the browser, with the server's own "simulated in" figure
of each run. Then two sessions (two browser contexts, as two students) release their
sliders together ``--drags`` times: if one session's run waited for the other's, the
second latency would be about twice the first; the ratio of the medians says it.
With the paper's cascade a run is ~50 ms of a ~0.8 s latency (the rest is the transfer and
the redraw in the browsers, which share the machine's cores with the server); with
``--query controller=cascade-robust`` a run takes about a second and the ratio shows
whether the server runs two sessions' simulations at once.
Needs chromium and the ``app`` extra. Run:  python benchmarks/bench_app_latency.py [--drags 5]
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import socket
import statistics
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"]
READY = ("() => window.Bokeh && Bokeh.documents.length && "
         "Bokeh.documents[0].get_model_by_name('curves') && "
         "Bokeh.documents[0].get_model_by_name('curves').data.psi.length > 0")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_server(url: str, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        with contextlib.suppress(OSError):
            urllib.request.urlopen(url, timeout=60).close()
            return
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"twinrotor app did not come up at {url}")
        time.sleep(0.5)


WATCH = """() => {
  const curves = Bokeh.documents[0].get_model_by_name('curves');
  window._changed = null;
  curves.properties.data.change.connect(() => { window._changed = Date.now(); });
}"""


def _open(browser, url: str, locus: bool = False):
    ctx = browser.new_context(viewport={"width": 1500, "height": 1250})
    page = ctx.new_page()
    page.set_default_timeout(60_000)
    page.goto(url, timeout=120_000)
    page.wait_for_function(READY)
    if locus:  # the pole map with its root locus, drawn after every run
        page.locator(".locus-toggle input").check()
        page.locator(".pole-map img").wait_for()
    page.evaluate(WATCH)
    return page


def _press(page, dx: float) -> None:
    """Grab the pitch kp_e slider's handle and move it by dx px (not released)."""
    box = page.locator(".slider-kp_e-0 .noUi-handle").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + dx, y, steps=4)


def _release_all(pages: list, dx: float) -> list[float]:
    """Release every page's slider at once; seconds from each release to its new data."""
    for page in pages:
        page.evaluate("() => { window._changed = null; }")
        _press(page, dx)
    released = []
    for page in pages:
        released.append(time.time())
        page.mouse.up()
    out = []
    for page, t0 in zip(pages, released, strict=True):
        page.wait_for_function("() => window._changed !== null", timeout=60_000)
        out.append(page.evaluate("() => window._changed") / 1000.0 - t0)
    return out


def _server_times(page) -> str:
    return page.locator(".run-timing span").inner_text().split("s simulated in ")[-1]


def server_only(query: str, repeats: int) -> tuple[list[float], list[float]]:
    """Wall times of one run, and of two runs handed to the app's worker pool at once, in
    this process (no browser): what the server itself does for two sessions."""
    from twinrotor.app.controls import Controls
    from twinrotor.app.page import RUNS
    from twinrotor.app.runs import run

    initial = dict(urllib.parse.parse_qsl(query))
    settings = Controls(lambda: None, lambda fn: fn(), initial=initial).settings()
    run(settings)  # compiled and warm
    one, two = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        RUNS.submit(run, settings).result()
        one.append(time.perf_counter() - start)
        start = time.perf_counter()
        for future in [RUNS.submit(run, settings) for _ in range(2)]:
            future.result()
        two.append(time.perf_counter() - start)
    return one, two


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drags", type=int, default=5)
    parser.add_argument("--query", default="",
                        help="the page's address query, e.g. controller=cascade-robust "
                             "(a run of seconds: then the simulation dominates the latency)")
    parser.add_argument("--locus", action="store_true",
                        help="tick the pole map with its root locus in every session")
    args = parser.parse_args(argv)
    if args.drags < 1:
        raise SystemExit(f"--drags must be at least 1, got {args.drags}")
    alone, pair = server_only(args.query, args.drags)
    print(f"server only: one run {statistics.median(alone):.3f} s, two runs at once "
          f"{statistics.median(pair):.3f} s (medians of {args.drags}): "
          f"{statistics.median(pair) / statistics.median(alone):.2f}x (2x: one waits)")
    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("chromium is not installed")
    from playwright.sync_api import sync_playwright

    port = _free_port()
    url = f"http://127.0.0.1:{port}/"
    page_url = url + (f"?{args.query}" if args.query else "")
    proc = subprocess.Popen([sys.executable, "-m", "twinrotor.cli", "app", "--port", str(port),
                             "--no-browser"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=ROOT)  # fmt: skip
    one: list[float] = []
    two: list[float] = []
    server: list[str] = []
    try:
        _wait_for_server(url, proc)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            first = _open(browser, page_url, args.locus)
            _release_all([first], 50)  # the session's first update is its slowest: not timed
            for i in range(args.drags):
                one += _release_all([first], -50 if i % 2 == 0 else 50)
                server.append(_server_times(first))
            second = _open(browser, page_url, args.locus)
            _release_all([second], 50)
            for i in range(args.drags):
                two += _release_all([first, second], -50 if i % 2 == 0 else 50)
            browser.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    m1, m2 = statistics.median(one), statistics.median(two)
    print(f"one session, slider release -> new plotted data: "
          f"{', '.join(f'{s:.3f}' for s in one)} s (median {m1:.3f} s); server side: "
          f"{'; '.join(server)}")
    print(f"two sessions released together: {', '.join(f'{s:.3f}' for s in two)} s "
          f"(median {m2:.3f} s)")
    print(f"two sessions / one: {m2 / m1:.2f}x (2x would mean one run waits for the other)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
