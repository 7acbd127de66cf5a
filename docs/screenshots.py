"""Screenshots of what a user sees, rendered by headless Chromium: the study's HTML report with a
headline table open, and one Rerun recording in rerun's own web viewer.

Usage (from the project root, on a finished study in WORKDIR; the config files the study was
run with, if any besides ``config/config.yaml``)::

    python docs/screenshots.py WORKDIR [--configfile config/test.yaml] \
        [--table thruster_headline] [--recording Gyro1Drift Thruster2Closed] [--out docs]

writes ``docs/report.png`` and ``docs/recording_<recording>.png``. Needs Debian's ``chromium`` (or
``chromium-browser``, ``google-chrome``) on PATH and the ``rerun`` of the project's
environment. Every server it starts listens on 127.0.0.1 only and is stopped before it exits.

The report is a single-page application without addresses for its views, so a copy of it is
opened with a few lines of script appended (:func:`open_result`) that click through the menu to
the table's eye button as a reader would; the browser test (``tests/test_report_browser.py``)
reads back what that frame rendered.
"""

from __future__ import annotations

import argparse
import contextlib
import html
import http.server
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The browsers tried, in order.
BROWSERS = ("chromium", "chromium-browser", "google-chrome")
#: Where the appended script leaves what the table's frame rendered (hidden, read from the DOM).
PROBE_ID = "mexfdi-probe"


class BrowserError(RuntimeError):
    """Chromium, rerun or the report did not give what was asked (the message says which)."""


def chromium() -> str | None:
    """The first of :data:`BROWSERS` on PATH, or None."""
    return next((p for p in map(shutil.which, BROWSERS) if p), None)


def build_report(workdir: Path, out: Path, configfiles: Sequence[Path] = ()) -> Path:
    """``snakemake --report out`` of the finished study in ``workdir``.

    Raises
    ------
    BrowserError
        Snakemake failed (its last output in the message).
    """
    cmd = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(workdir)]
    if configfiles:
        cmd += ["--configfile", *map(str, configfiles)]
    proc = subprocess.run([*cmd, "--report", str(out)], capture_output=True, text=True,
                          timeout=600)
    if proc.returncode != 0 or not out.is_file():
        raise BrowserError(f"snakemake --report failed: {proc.stderr[-2000:]}")
    return out


def _script(result: str) -> str:
    # What a reader does: the result's category, its subcategory, the eye button on its row;
    # then what the frame that button opened rendered (innerText: only what is laid out),
    # into a hidden element of the page. A result the report offers as a download opens no
    # frame, and the probe says so.
    return _SCRIPT.replace("__RESULT__", json.dumps(result)).replace("__PROBE__",
                                                                     json.dumps(PROBE_ID))


_SCRIPT = """
<script>
(function () {
  const path = __RESULT__;
  const probe = {result: path, frame: false, text: "", table: null, error: ""};
  function done() {
    const pre = document.createElement("pre");
    pre.id = __PROBE__; pre.hidden = true; pre.textContent = JSON.stringify(probe);
    document.body.appendChild(pre);
  }
  function step(k, fn) { setTimeout(function () {
    try { fn(); } catch (e) { probe.error = String(e); done(); } }, k); }
  step(500, function () {
    let cat = null, sub = null;
    for (const c in categories) for (const s in categories[c])
      if (categories[c][s].includes(path)) { cat = c; sub = s; }
    if (cat === null) throw new Error("not in the report: " + path);
    app.setView({navbarMode: "subcategory", category: cat, subcategory: sub});
    step(500, function () {
      const name = results[path].name;
      const row = Array.from(document.querySelectorAll("nav tr"))
        .find(function (tr) { return tr.textContent.includes(name); });
      if (!row) throw new Error("no row in the menu for " + name);
      const button = row.querySelector("a");
      if (button.hasAttribute("download")) throw new Error("offered as a download: " + name);
      button.click();
      step(1500, function () {
        const frame = document.querySelector("iframe");
        if (!frame) throw new Error("no frame opened for " + name);
        const r = frame.getBoundingClientRect();
        probe.frame = {x: r.x, y: r.y, width: r.width, height: r.height,
                       viewport: [window.innerWidth, window.innerHeight]};
        const doc = frame.contentDocument;
        if (!doc) throw new Error("the frame's document cannot be read");
        const table = doc.querySelector("table");
        if (table) { const t = table.getBoundingClientRect();
          probe.table = {width: t.width, height: t.height}; }
        probe.text = doc.body.innerText;
        done();
      });
    });
  });
})();
</script>
"""


def open_result(report: Path, result: str, out: Path) -> Path:
    """A copy of ``report`` at ``out`` that opens ``result`` (its path in the report,
    ``results/tables/thruster_headline.html``) once loaded."""
    text = report.read_text(encoding="utf-8")
    i = text.rfind("</body>")
    if i < 0:
        raise BrowserError(f"{report}: no </body>, not a Snakemake report")
    out.write_text(text[:i] + _script(result) + text[i:], encoding="utf-8")
    return out


def _browser(*args: str, timeout: float = 180) -> str:
    exe = chromium()
    if exe is None:
        raise BrowserError(f"none of {', '.join(BROWSERS)} on PATH")
    with tempfile.TemporaryDirectory() as profile:
        # A data: frame is a page of its own origin: reading what it rendered needs the
        # same-origin policy off (a throwaway profile, local files only).
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
               "--no-first-run", "--disable-web-security", "--disable-site-isolation-trials",
               f"--user-data-dir={profile}", "--enable-unsafe-swiftshader",
               "--use-angle=swiftshader", *args]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise BrowserError(f"{exe} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return proc.stdout


def dump_dom(page: Path, size: tuple[int, int] = (1400, 1000), budget_ms: int = 10000) -> str:
    """The DOM of ``page`` after its scripts ran for ``budget_ms`` of virtual time."""
    return _browser(f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={budget_ms}",
                    "--dump-dom", page.resolve().as_uri())


def probe(dom: str) -> dict:
    """What :func:`open_result`'s script found, from a dumped DOM.

    Raises
    ------
    BrowserError
        No probe in the page (its script did not run to the end).
    """
    m = re.search(rf'<pre id="{PROBE_ID}" hidden="">(.*?)</pre>', dom, re.S)
    if m is None:
        raise BrowserError("the page's script left no result")
    return json.loads(html.unescape(m.group(1)))


def screenshot(url: str, png: Path, size: tuple[int, int] = (1400, 1000),
               budget_ms: int | None = 10000, height: int | None = None) -> Path:
    """A screenshot of ``url`` at ``size``, after ``budget_ms`` of virtual time (None: at the
    page's load event), cut to ``height`` px if given: headless Chromium lays the page out
    in a viewport shorter than the window it captures, and leaves the rest blank."""
    budget = [f"--virtual-time-budget={budget_ms}"] if budget_ms is not None else []
    _browser(f"--window-size={size[0]},{size[1]}", *budget, f"--screenshot={png.resolve()}", url)
    if not png.is_file():
        raise BrowserError(f"no screenshot written to {png}")
    if height is not None:
        import matplotlib.image as mpimg

        pixels = mpimg.imread(png)
        mpimg.imsave(png, pixels[:height])
    return png


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for(port: int, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 1):
            return
        time.sleep(0.2)
    raise BrowserError(f"nothing listens on 127.0.0.1:{port} after {timeout:g} s")


@contextlib.contextmanager
def _serve(page: bytes, hold_s: float) -> Iterator[int]:
    """A page on 127.0.0.1 whose load event waits ``hold_s`` of real time (for a hidden image):
    rerun's viewer compiles its WebAssembly off the virtual clock, so the screenshot waits on
    the wall clock instead."""

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            if self.path == "/hold":
                time.sleep(hold_s)
                body, kind = b"", "image/gif"
            else:
                body, kind = page, "text/html; charset=utf-8"
            self.send_response(200)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield int(server.server_address[1])
    finally:
        server.shutdown()
        server.server_close()


def recording_screenshot(rrd: Path, png: Path, size: tuple[int, int] = (1600, 1000),
                         wait_s: float = 25.0) -> Path:
    """A screenshot of ``rrd`` in rerun's web viewer (``rerun --web-viewer``, on 127.0.0.1),
    ``wait_s`` after the page started loading.

    Raises
    ------
    BrowserError
        ``rerun`` is not on PATH, or its servers did not start.
    """
    exe = shutil.which("rerun")
    if exe is None:
        raise BrowserError("rerun is not on PATH (the project's environment has it)")
    web, grpc = _free_port(), _free_port()
    # BROWSER=true: rerun would open the viewer in a browser of the desktop. A session of
    # its own: the `rerun` script runs the viewer as a child, stopped with it as a group.
    viewer = subprocess.Popen(
        [exe, "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(web),
         "--port", str(grpc), str(rrd)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env={**os.environ, "BROWSER": "true"}, start_new_session=True)
    try:
        _wait_for(web)
        _wait_for(grpc)
        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
        page = (f'<!DOCTYPE html><html><body style="margin:0;overflow:hidden">'
                f'<iframe src="{html.escape(url)}" style="border:0;width:100vw;height:100vh">'
                f'</iframe><img src="/hold" alt="" style="display:none"></body></html>')
        with _serve(page.encode(), wait_s) as port:
            return screenshot(f"http://127.0.0.1:{port}/", png, size, budget_ms=None)
    finally:
        os.killpg(viewer.pid, signal.SIGTERM)
        try:
            viewer.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(viewer.pid, signal.SIGKILL)
            viewer.wait()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("workdir", type=Path, help="a finished study (the folder holding results/)")
    ap.add_argument("--configfile", type=Path, nargs="*", default=[],
                    help="the config files the study ran with besides config/config.yaml")
    ap.add_argument("--table", default="thruster_headline",
                    help="the table the report screenshot opens (results/tables/<table>.html)")
    ap.add_argument("--recording", nargs="+", default=["Gyro1Drift", "Thruster2Closed"],
                    help="the recordings shown (results/rerun/<recording>.rrd), each into "
                         "recording_<recording>.png")
    ap.add_argument("--out", type=Path, default=ROOT / "docs")
    args = ap.parse_args()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            report = build_report(args.workdir, Path(tmp) / "report.html", args.configfile)
            page = open_result(report, f"results/tables/{args.table}.html",
                               Path(tmp) / "view.html")
            found = probe(dump_dom(page))
            if found["error"]:
                raise BrowserError(f"the report did not open {args.table}: {found['error']}")
            screenshot(page.as_uri(), args.out / "report.png",
                       height=int(found["frame"]["viewport"][1]))
        for name in args.recording:
            recording_screenshot(args.workdir / "results" / "rerun" / f"{name}.rrd",
                                 args.out / f"recording_{name}.png")
    except BrowserError as e:
        print(f"screenshots: {e}", file=sys.stderr)
        return 2
    print(f"wrote {args.out / 'report.png'} and the recordings' "
          f"{', '.join(f'recording_{n}.png' for n in args.recording)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
