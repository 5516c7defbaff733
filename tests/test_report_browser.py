"""The committed report's index.html in a real headless browser (Chromium).

Served over a localhost HTTP server started here, and driven over the Chrome DevTools
Protocol (websocket-client): every image decodes (naturalWidth > 0), every contents
link resolves to an element with that id, the console logs no error (nor does a
resource fail to load), and a screenshot of the first screen is not one colour.

Without a browser the test skips, except in CI (``CI=true``), where it fails.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import http.server
import io
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
REPORTS = [REPO / "reports", REPO / "reports" / "scene"]
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)

CHECKS_JS = """
(() => {
  const images = [...document.images].map(i => ({src: i.src.slice(0, 40),
      ok: i.complete && i.naturalWidth > 0}));
  const links = [...document.querySelectorAll('a[href^="#"]')].map(a => ({
      href: a.getAttribute('href'),
      ok: document.getElementById(decodeURIComponent(a.getAttribute('href').slice(1))) !== null}));
  return JSON.stringify({title: document.title, images, links,
      width: window.innerWidth, height: window.innerHeight});
})()
"""


def _browser() -> str | None:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def browser() -> str:
    path = _browser()
    if path is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("CI=true but no Chromium found (.ci/run installs it with apt-get)")
        pytest.skip("no Chromium installed (apt-get install chromium)")
    return path


@contextlib.contextmanager
def _serve(directory: Path):
    handler = functools.partial(_QuietHandler, directory=str(directory))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(5)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 - the stdlib's signature
        pass


class _Page:
    """One page target of a headless Chromium, over its DevTools websocket."""

    def __init__(self, url: str) -> None:
        import websocket

        self.ws = websocket.create_connection(url, timeout=60, suppress_origin=True)
        self.next_id = 0
        self.events: list[dict] = []

    def call(self, method: str, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv())
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self.events.append(message)

    def wait_for(self, event: str, timeout: float = 60.0) -> None:
        if any(e.get("method") == event for e in self.events):
            return
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            message = json.loads(self.ws.recv())
            self.events.append(message)
            if message.get("method") == event:
                return
        raise TimeoutError(event)

    def close(self) -> None:
        self.ws.close()


@contextlib.contextmanager
def _chromium(binary: str):
    profile = tempfile.mkdtemp(prefix="dampstab-chromium-")
    proc = subprocess.Popen(
        [
            binary,
            *FLAGS,
            f"--user-data-dir={profile}",
            "--remote-debugging-port=0",
            "--remote-allow-origins=*",
            "--window-size=1280,900",
            "about:blank",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        port_file = Path(profile) / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not (port_file.exists() and port_file.read_text().strip()):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("Chromium did not start its DevTools endpoint")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30) as r:
            targets = json.load(r)
        page = next(t for t in targets if t.get("type") == "page")
        yield _Page(page["webSocketDebuggerUrl"])
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


def _errors(events: list[dict]) -> list[str]:
    out = []
    for e in events:
        method, params = e.get("method"), e.get("params", {})
        if method == "Runtime.exceptionThrown":
            out.append(str(params.get("exceptionDetails", {}).get("text")))
        elif method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            out.append(str(params.get("args")))
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            out.append(str(params["entry"].get("text")))
    return out


@pytest.mark.parametrize("directory", REPORTS, ids=lambda p: str(p.relative_to(REPO)))
def test_report_page_in_a_real_browser(browser, directory):
    from matplotlib.image import imread

    if not (directory / "index.html").is_file():
        pytest.fail(f"{directory}/index.html is missing (regenerate the committed report)")
    with _serve(directory) as base, _chromium(browser) as page:
        try:
            for domain in ("Page", "Runtime", "Log"):
                page.call(f"{domain}.enable")
            page.call("Page.navigate", url=f"{base}/index.html")
            page.wait_for("Page.loadEventFired")
            result = page.call("Runtime.evaluate", expression=CHECKS_JS, returnByValue=True)
            checks = json.loads(result["result"]["value"])
            shot = page.call("Page.captureScreenshot", format="png")
            errors = _errors(page.events)
        finally:
            page.close()
    assert checks["title"].startswith("dampstab stability report")
    assert checks["images"], "the page shows no image"
    bad = [i["src"] for i in checks["images"] if not i["ok"]]
    assert not bad, f"images that do not decode: {bad}"
    assert checks["links"], "no contents links"
    broken = [link["href"] for link in checks["links"] if not link["ok"]]
    assert not broken, f"contents links without a target: {broken}"
    assert errors == [], f"console errors: {errors}"
    pixels = imread(io.BytesIO(base64.b64decode(shot["data"])), format="png")
    assert pixels.shape[0] > 100 and pixels.shape[1] > 100
    flat = pixels.reshape(-1, pixels.shape[-1])
    assert len(np.unique(flat, axis=0)) > 1, "the first screen is a single colour"
