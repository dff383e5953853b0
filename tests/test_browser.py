"""The report page in a real browser: headless Chromium at 1,280 px.

Checks that the page has no horizontal overflow (``scrollWidth <= clientWidth``) and
that every image loads (``naturalWidth > 0``). A copy of the page gets a small script
that writes those numbers into the DOM, which ``--dump-dom`` prints. Skipped, saying
why, when no Chromium is installed (``make install-browser``).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner

from softobs.cli import main
from softobs.report import page as report

ROOT = Path(__file__).resolve().parents[1]
ROBOT = str(ROOT / "configs" / "robot.yaml")
OBSERVER = str(ROOT / "configs" / "observer.yaml")
BROWSERS = ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome")
WIDTH = 1280

SCENARIO = """\
scenario:
  name: browser_contact
  truth: nonlinear
  duration: 1.5
  rate: 100.0
  seed: 5
  pressure: {type: constant, value: 3.0}
  contacts:
    - {disc: 3, rim_deg: 180, force: [0.0, 1.0, 0.0], start: 0.6, end: 1.1, ramp: 0.05}
  noise: {markers: 5.0e-5}
"""

PROBE = """<script>
window.addEventListener('load', function () {
  var d = document.documentElement;
  var imgs = Array.prototype.map.call(document.images, function (i) {
    return {src: i.getAttribute('src'), complete: i.complete, width: i.naturalWidth};
  });
  var out = document.createElement('pre');
  out.id = 'softobs-probe';
  out.textContent = JSON.stringify({scrollWidth: d.scrollWidth, clientWidth: d.clientWidth,
                                    bodyScrollWidth: document.body.scrollWidth,
                                    images: imgs});
  document.body.appendChild(out);
});
</script>"""


def browser() -> str | None:
    """The first headless-capable Chromium on PATH, or None."""
    return next((p for p in map(shutil.which, BROWSERS) if p), None)


def probe_page(index: Path, width: int = WIDTH) -> dict:
    """Load a copy of `index` with the probe script; return what the probe measured."""
    exe = browser()
    text = index.read_text(encoding="utf-8").replace("</body>", PROBE + "</body>")
    probe = index.with_name("probe.html")
    probe.write_text(text, encoding="utf-8")
    try:
        r = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu",
                            "--hide-scrollbars", f"--window-size={width},900",
                            "--virtual-time-budget=10000", "--dump-dom",
                            probe.resolve().as_uri()],
                           capture_output=True, text=True, timeout=120, check=False)
    finally:
        probe.unlink()
    m = re.search(r"<pre id=\"softobs-probe\">(.*?)</pre>", r.stdout, re.S)
    assert m, f"the probe did not run (exit {r.returncode}): {r.stderr[-500:]}"
    return json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))


@pytest.fixture(scope="module")
def report_index(tmp_path_factory):
    if browser() is None:
        pytest.skip("no headless Chromium found (install it with 'make install-browser': "
                    "Debian's chromium-headless-shell or chromium)")
    d = tmp_path_factory.mktemp("browser")
    run = CliRunner()

    def cli(*args):
        r = run.invoke(main, [str(a) for a in args])
        assert r.exit_code == 0, (r.output, r.exception)

    cli("precompute", "--robot", ROBOT, "--observer", OBSERVER, "-o", d / "t.npz", "--quiet")
    (d / "s.yaml").write_text(SCENARIO)
    cli("simulate", d / "s.yaml", "-o", d / "log.csv", "--quiet")
    cli("estimate", d / "log.csv", "--tables", d / "t.npz", "-o", d / "res", "--quiet")
    return Path(report.build_report(d / "res", d / "res" / "report"))


def test_report_fits_1280px_and_every_image_loads(report_index):
    got = probe_page(report_index)
    assert got["scrollWidth"] <= got["clientWidth"] <= WIDTH, got
    assert got["bodyScrollWidth"] <= WIDTH, got
    srcs = {i["src"] for i in got["images"]}
    assert {"summary.png", "fig5_torques.png", "coordinates.png"} <= srcs
    bad = [i for i in got["images"] if not (i["complete"] and i["width"] > 0)]
    assert not bad, bad


def test_probe_sees_an_overflowing_page(report_index, tmp_path):
    """The check can fail: a page with a 2,000 px wide table overflows."""
    wide = tmp_path / "index.html"
    wide.write_text("<!DOCTYPE html><html><body><table><tr><td style='min-width:2000px'>x"
                    "</td></tr></table><img src='missing.png'></body></html>")
    got = probe_page(wide)
    assert got["scrollWidth"] > WIDTH
    assert got["images"][0]["width"] == 0
