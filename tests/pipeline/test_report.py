"""``artraj report``: the HTML report, opened in headless Chromium with WebGL (SwiftShader)."""

import functools
import http.server
import shutil
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from artraj.pipeline.cli import main
from artraj.pipeline.formats import RunFolder
from artraj.pipeline.report import THREE_DIR, THREE_FILES
from tests.pipeline.synth_sample import copy_sample

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FRAMES = 40

needs_three = pytest.mark.skipif(not (THREE_DIR / "build" / "three.module.js").is_file(),
                                 reason="tools/js/node_modules/three missing (make test installs it)")
needs_chromium = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="chromium missing (make test installs it)")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """The sample, first 40 frames: limb stage (K = 6), smoothing, export."""
    out = copy_sample(tmp_path_factory.mktemp("report") / "run", FRAMES)
    assert main(["limbs", str(out), "--basis-size", "6"]) == 0
    assert main(["smooth", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def server(run_dir):
    """The run's export/ folder served over http on 127.0.0.1 (an ephemeral port)."""
    (run_dir / "export").mkdir(exist_ok=True)
    handler = functools.partial(_QuietHandler, directory=str(run_dir / "export"))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def _chromium(tmp_path: Path, url: str, *extra: str) -> subprocess.CompletedProcess:
    profile = tmp_path / "chromium-profile"
    return subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={profile}", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--window-size=1200,900", "--virtual-time-budget=20000", *extra, url],
        capture_output=True, text=True, timeout=180)


def _status(dom: str) -> tuple[str, str]:
    import re

    m = re.search(r'<span id="viewer-status" data-state="(\w+)">([^<]*)</span>', dom)
    assert m, "no #viewer-status in the dumped DOM"
    return m.group(1), m.group(2)


def _viewer_status(tmp_path: Path, url: str, attempts: int = 3) -> tuple[str, str]:
    """#viewer-status of the page as Chromium leaves it, given up to ``attempts`` launches.

    A launch that dumps the page while it still says "loading" (CI saw this once on a busy machine: a cold
    first Chromium start ran out its virtual time before the module scripts had run) is tried again; an
    "error" or "ok" is final. The last launch's stderr is kept for the failure message.
    """
    for _ in range(attempts):
        dom = _chromium(tmp_path, url, "--dump-dom")
        assert dom.returncode == 0, dom.stderr[-2000:]
        state, text = _status(dom.stdout)
        if state != "loading":
            return state, text
    return state, text + " | chromium stderr: " + dom.stderr[-1500:]


def _view_is_drawn(png: Path) -> tuple[float, float]:
    """(share of the 3D view's pixels unlike its background, their colour spread) of a screenshot."""
    import cv2

    img = cv2.imread(str(png))
    assert img is not None, f"{png}: not an image"
    view = img[80:540].astype(float)  # the canvas: below the header, above the controls (1200x900 window)
    background = np.array([0x2c, 0x24, 0x20], dtype=float)  # scene.background #20242c in BGR
    differs = np.abs(view - background).max(axis=-1) > 24
    return float(differs.mean()), float(view.std())


@needs_three
@needs_chromium
def test_report_with_glb_plays_it_in_webgl_and_draws_something(run_dir, server, tmp_path):
    assert main(["export", str(run_dir)]) == 0
    assert main(["report", str(run_dir)]) == 0
    export = RunFolder(run_dir).export_dir
    html = (export / "report.html").read_text()
    for dst in THREE_FILES:
        assert (export / "report_files" / "three" / dst).is_file()
    assert "https://" not in html and "http://" not in html.replace("http://127.0.0.1:8000", "")  # nothing online
    # every figure it links to is there, and there is one overlay per requested frame
    for src in __import__("re").findall(r'src="\./(report_files/[^"]+)"', html):
        assert (export / src).is_file(), src
    assert html.count('src="./report_files/frame_') == 6
    for heading in ("basis size K", "reconstructibility", "solver gap", "reprojection RMS", "Per-stage timings",
                    "smooth", "limbs"):
        assert heading in html

    state, text = _viewer_status(tmp_path, f"{server}/report.html")
    assert state == "ok", text
    assert text.startswith("ok: webgl2, glb (1 animation)"), text
    assert f"{FRAMES} frames" in text

    shot = tmp_path / "report.png"
    for _ in range(3):  # as for the DOM: a launch that shoots before the first frame is drawn is tried again
        res = _chromium(tmp_path, f"{server}/report.html", f"--screenshot={shot}")
        assert res.returncode == 0 and shot.is_file(), res.stderr[-2000:]
        drawn, spread = _view_is_drawn(shot)
        if drawn > 0.005:
            break
    # the grid, the skinned body and the joints cover a few percent of the view; a blank canvas is 0
    assert 0.005 < drawn < 0.9, drawn
    assert spread > 5, spread


@needs_three
@needs_chromium
def test_report_without_glb_animates_the_joints(run_dir, server, tmp_path):
    glb = RunFolder(run_dir).export_dir / "motion.glb"
    glb.unlink(missing_ok=True)
    assert main(["report", str(run_dir), "--frames", "2"]) == 0
    html = (RunFolder(run_dir).export_dir / "report.html").read_text()
    assert html.count('src="./report_files/frame_') == 2
    state, text = _viewer_status(tmp_path, f"{server}/report.html")
    assert (state, text.split(",")[:2]) == ("ok", ["ok: webgl2", " joints"]), text


def test_missing_three_names_the_install_command(run_dir, tmp_path, capsys):
    before = sorted(p.name for p in (run_dir / "export").glob("*")) if (run_dir / "export").exists() else []
    assert main(["report", str(run_dir), "--three-dir", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "three.js files missing" in err and "scripts/install_system_tools.sh" in err
    after = sorted(p.name for p in (run_dir / "export").glob("*")) if (run_dir / "export").exists() else []
    assert after == before


@needs_three
def test_missing_motion_is_an_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    assert "motion.json: missing" in capsys.readouterr().err
