"""The real browser test of `lgtsim view`: Playwright driving headless
Chromium (Debian's /usr/bin/chromium, or LGTSIM_CHROMIUM) against the server
on the Motorcycle scene. Run by ctest (tests/CMakeLists.txt, `viewer_browser`)
with LGTSIM_EXE, LGTSIM_SCENE_DIR and LGTSIM_VIEWER_SCREENSHOT set.

It moves the sphere slider and compares the image shown with `lgtsim render`
of the same parameters (SSIM >= 0.99 after the JPEG encoding), clicks a pixel
and compares the focus distance shown with that pixel's depth (computed here
from disp0.pfm and calib.txt), sends 1,000 malformed messages and closes
sockets mid-frame and checks the server still serves a correct frame,
measures the fresh-parameter frame rate at 741x500 (pipelined and with
--pipeline off) and 1482x1000 (printed, not asserted), saves the screenshot
the README shows, and plays an `lgtsim animate` MP4 in Chromium's own <video>.
"""
import io
import json
import os
import re
import socket
import subprocess
import tempfile
import threading
import time

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import sync_playwright
from skimage.metrics import structural_similarity

EXE = os.environ.get("LGTSIM_EXE", "")
SCENE = os.environ.get("LGTSIM_SCENE_DIR", "")
CHROMIUM = os.environ.get("LGTSIM_CHROMIUM", "/usr/bin/chromium")
SCREENSHOT = os.environ.get("LGTSIM_VIEWER_SCREENSHOT", "")
SSIM_MIN = 0.99  # the bar: the frame after JPEG against render's PNG


def start_server(*extra):
    """`lgtsim view --port 0 ...`; returns (process, url) once it printed its URL."""
    if not EXE or not os.path.exists(os.path.join(SCENE, "im0.png")):
        pytest.fail("LGTSIM_EXE / LGTSIM_SCENE_DIR not set (run through ctest)")
    log = tempfile.TemporaryFile(mode="w+")
    p = subprocess.Popen([EXE, "view", "--scene", SCENE, "--port", "0", *extra], stdout=subprocess.PIPE,
                         stderr=log, text=True)
    line = []
    reader = threading.Thread(target=lambda: line.append(p.stdout.readline()), daemon=True)
    reader.start()
    reader.join(60)
    if not line or not line[0].startswith("http://"):
        p.kill()
        log.seek(0)
        pytest.fail(f"lgtsim view printed no URL: {line!r}; stderr: {log.read()}")
    return p, line[0].strip(), log


def stop_server(p, log):
    assert p.poll() is None, "the server died"
    p.terminate()  # SIGTERM: a clean stop
    assert p.wait(30) == 0
    log.seek(0)
    return log.read()


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def server():
    p, url, log = start_server()
    yield p, url
    print(stop_server(p, log)[-2000:])


def open_page(browser, url):
    page = browser.new_page(viewport={"width": 1400, "height": 880})
    page.goto(url)
    page.wait_for_function("window.lgtsimViewer.settled()", timeout=60000)
    return page


@pytest.fixture(scope="module")
def page(browser, server):
    pg = open_page(browser, server[1])
    yield pg
    pg.close()


def settle(page, timeout=60000):
    """Waits until the frame shown is of the newest accepted parameters."""
    page.wait_for_function("window.lgtsimViewer.settled()", timeout=timeout)
    return page.evaluate("window.lgtsimViewer.state")


def shown_image(page):
    """The frame on screen, decoded: (H, W, 3) uint8 sRGB."""
    data = page.evaluate("Array.from(new Uint8Array(window.lgtsimViewer.displayedBytes))")
    return np.asarray(Image.open(io.BytesIO(bytes(data))).convert("RGB"))


def cli_render(params, tmp):
    """`lgtsim render` with the viewer's parameters as flags."""
    flags = []
    for key, value in params.items():
        if key in ("lca", "diffraction"):  # switches: present ("true") or absent
            flags.append("--" + key)
        else:
            flags += ["--" + key, value]
    out = os.path.join(tmp, "cli.png")
    r = subprocess.run([EXE, "render", "--scene", SCENE, *flags, "-o", out, "--no-sidecar"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return np.asarray(Image.open(out).convert("RGB"))


def ssim(a, b):
    return structural_similarity(a, b, channel_axis=2, data_range=255)


def read_pfm(path):
    with open(path, "rb") as f:
        assert f.readline().strip() == b"Pf"
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.fromfile(f, dtype="<f4" if scale < 0 else ">f4", count=w * h)
    return np.flipud(data.reshape(h, w))


def scene_depth_m():
    """Z = baseline * f / (d + doffs), as Middlebury defines it (calib.txt, disp0.pfm)."""
    calib = dict(line.strip().split("=", 1) for line in open(os.path.join(SCENE, "calib.txt")) if "=" in line)
    f = float(re.findall(r"[-+0-9.e]+", calib["cam0"])[0])
    d = read_pfm(os.path.join(SCENE, "disp0.pfm")).astype(np.float64)
    return float(calib["baseline"]) * f / (d + float(calib["doffs"])) / 1000.0


def test_sphere_slider_changes_the_image_and_matches_render(page, tmp_path):
    before = shown_image(page)
    page.focus("#sphere")
    for _ in range(8):  # 0 -> 2 D in the slider's 0.25 D steps
        page.keyboard.press("ArrowRight")
    page.wait_for_function("window.lgtsimViewer.state.params.sphere === '2'")
    state = settle(page)
    after = shown_image(page)
    change = np.abs(after.astype(float) - before).mean()
    assert change > 2, f"the image hardly changed ({change:.2f} grey levels)"
    score = ssim(after, cli_render(state["params"], tmp_path))
    print(f"\nsphere 2 D: mean change {change:.1f} grey levels; SSIM against lgtsim render {score:.4f}")
    assert score >= SSIM_MIN


def test_optics_controls_are_renders_flags(page, tmp_path):
    """The higher-orders selector offers the presets the hello lists; the LCA and diffraction boxes and a
    preset each send their flag, and the frame is `lgtsim render` with it (SSIM as above: the JPEG's
    loss). Everything is set back after, for the tests that follow on this page."""
    assert page.eval_on_selector_all("#zernike option", "os => os.map(o => o.value)") == ["", "young",
                                                                                          "keratoconus"]
    steps = [(lambda: page.check("#lca"), "p.lca === 'true'"),
             (lambda: page.select_option("#zernike", "keratoconus"), "p.zernike === 'keratoconus'"),
             (lambda: page.uncheck("#lca"), "p.lca === undefined"),
             (lambda: page.check("#diffraction"), "p.diffraction === 'true'")]
    for act, condition in steps:
        act()
        page.wait_for_function(f"(p => {condition})(window.lgtsimViewer.state.params)")
        state = settle(page)
        score = ssim(shown_image(page), cli_render(state["params"], tmp_path))
        print(f"\n{state['params']}: SSIM against lgtsim render {score:.4f}")
        assert score >= SSIM_MIN
    page.uncheck("#diffraction")
    page.select_option("#zernike", "")
    page.wait_for_function("(p => p.zernike === undefined && p.diffraction === undefined)"
                           "(window.lgtsimViewer.state.params)")
    settle(page)


def test_click_focuses_at_that_pixels_depth(page):
    depth = scene_depth_m()
    x, y = 520, 330
    assert np.isfinite(depth[y, x])
    box = page.locator("#frame").bounding_box()
    w = page.evaluate("document.getElementById('frame').width")
    scale = box["width"] / w
    page.click("#frame", position={"x": (x + 0.5) * scale, "y": (y + 0.5) * scale})
    page.wait_for_function(f"(window.lgtsimViewer.state.focus || {{}}).pixel + '' === '{x},{y}'")
    state = settle(page)
    shown = float(page.inner_text("#focus-distance"))
    print(f"\nclicked ({x}, {y}): shown {shown} m, depth {depth[y, x]:.6f} m; residual "
          f"{page.inner_text('#residual')} D")
    assert abs(shown - depth[y, x]) <= 5e-5 + 1e-6  # shown to 4 decimals; float32 depth
    assert abs(state["focus"]["distance_m"] - depth[y, x]) <= 1e-6 * depth[y, x]
    # The 2 D myope (the slider's last value) cannot relax beyond 0.5 m: the
    # residual is 1/depth - S with no accommodation (the CLI's --focus).
    expected = 1 / depth[y, x] - float(state["params"]["sphere"])
    assert abs(float(page.inner_text("#residual")) - expected) <= 5e-4 + 1e-6  # shown to 3 decimals
    assert state["focus"]["accommodation_D"] == max(0.0, state["focus"]["accommodation_needed_D"])
    page.wait_for_function("window.lgtsimViewer.psf !== null")


def test_malformed_messages_and_closed_sockets_leave_it_serving(page, server, tmp_path):
    errors_before = page.evaluate("window.lgtsimViewer.errors")
    sent = page.evaluate("""() => {
      const V = window.lgtsimViewer, junk = ['', '{', 'null', '[]', '{"set": 1}', '{"set": {"sphere": "x"}}',
        '{"set": {"sphere": 1e999}}', '{"set": {"nope": 1}}', '{"focus_at": [-1, 5]}', '{"focus_at": [1e9, 1]}',
        '{"set": {"pupil": 99}}', '{"set": {"gather": "magic"}}', '{"set": {"rx": "--sphere=3"}}',
        '['.repeat(5000), '{"set": {"sphere": 1, "cylinder": "nan"}}', '\\u0000\\u0001\\u00ff'];
      let n = 0, seed = 1;
      const rand = () => (seed = (seed * 16807) % 2147483647) / 2147483647;
      for (let i = 0; i < 1000; ++i) {
        let m;
        if (i % 3 === 0) m = junk[i % junk.length];
        else if (i % 3 === 1) m = String.fromCharCode(...Array.from({length: 1 + (rand() * 60) | 0}, () => (rand() * 0xd7ff) | 0));
        else m = JSON.stringify({set: {[['sphere', 'axis', 'pupil', 'age', 'x'][(rand() * 5) | 0]]: rand() * 1000 - 500}});
        if (i % 50 === 7) { V.ws.send(new Uint8Array([1, 2, 3])); n++; continue; }
        V.ws.send(m); n++;
      }
      return n;
    }""")
    # Every message is answered, with an error or (a few random values in range) a state.
    page.wait_for_function(f"window.lgtsimViewer.errors + 0 >= {errors_before} + 900", timeout=60000)
    errors = page.evaluate("window.lgtsimViewer.errors") - errors_before
    # Sockets closed mid-frame (a footprint frame takes some 0.5 s), and one
    # message over the 64 KiB limit (that connection is closed).
    page.evaluate("""() => new Promise((done) => {
      let open = 0;
      for (let i = 0; i < 4; ++i) {
        const s = new WebSocket(window.lgtsimViewer.wsUrl);
        s.onopen = () => { s.send(JSON.stringify({set: {gather: 'footprint', sphere: i}})); setTimeout(() => s.close(), 80); };
        s.onclose = () => { if (++open === 5) done(); };
      }
      const big = new WebSocket(window.lgtsimViewer.wsUrl);
      big.onopen = () => big.send('x'.repeat(100000));
      big.onclose = () => { if (++open === 5) done(); };
    })""")
    assert server[0].poll() is None
    # The network thread never waits for a render: while four sockets close
    # in the middle of slow frames (the tree with 20,000 rays: seconds each on
    # this machine), this page's messages are answered at once (the state
    # comes back before any frame; the old join on the network thread held it
    # until those frames ended). Printed, not asserted (the machine is shared); viewer_test's
    # RetiringALoopDoesNotWaitForItsFrame checks it without a clock.
    round_trip = page.evaluate("""() => new Promise((done) => {
      const V = window.lgtsimViewer;
      let closed = 0;
      for (let i = 0; i < 4; ++i) {
        const s = new WebSocket(window.lgtsimViewer.wsUrl);
        s.onopen = () => { s.send(JSON.stringify({set: {gather: 'tree', rays: 20000, sphere: 2 + i, pupil: 8}}));
                           setTimeout(() => s.close(), 300); };
        s.onclose = () => { if (++closed === 4) {
          const t0 = performance.now(), seq0 = V.state.seq;
          V.send({set: {axis: 10}});
          const poll = () => (V.state.seq > seq0 ? done(performance.now() - t0) : setTimeout(poll, 1));
          poll(); } };
      }
    })""")
    print(f"\nstate round trip right after 4 sockets closed mid-frame: {round_trip:.1f} ms")
    page.evaluate("window.lgtsimViewer.send({set: {sphere: 1, axis: 0, pupil: 4, age: null, gather: 'tree'}})")
    page.wait_for_function("window.lgtsimViewer.state.params.sphere === '1'")
    state = settle(page)
    score = ssim(shown_image(page), cli_render(state["params"], tmp_path))
    print(f"\n{sent} malformed messages: {errors} errors back; then SSIM against render {score:.4f}")
    assert score >= SSIM_MIN


def upgrade_status(url, origin, host=None, target=None):
    """The status code a WebSocket upgrade gets (0 when closed unanswered): by default to the URL's /ws with
    its token, Host its address."""
    address_port = url.split("//")[1].split("/")[0]
    address, port = address_port.rsplit(":", 1)
    token = url.split("token=")[1]
    host = host or address_port
    target = target if target is not None else f"/ws?token={token}"
    with socket.create_connection((address, int(port)), timeout=10) as s:
        s.sendall((f"GET {target} HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   f"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
                   + (f"Origin: {origin}\r\n" if origin else "") + "\r\n").encode())
        reply = s.recv(200).decode(errors="replace")
    m = re.match(r"HTTP/1\.1 (\d+)", reply)
    return int(m.group(1)) if m else 0


def test_only_the_pages_own_origin_with_the_token_may_connect(server, browser):
    url = server[1]
    assert re.fullmatch(r"http://127\.0\.0\.1:\d+/\?token=[0-9a-f]{32}", url), url
    page_origin = url.split("/?")[0]
    port = page_origin.rsplit(":", 1)[1]
    assert upgrade_status(url, page_origin) == 101
    assert upgrade_status(url, "http://elsewhere.example") == 403
    # DNS rebinding: evil.example resolved to 127.0.0.1, its page's own origin.
    assert upgrade_status(url, f"http://evil.example:{port}", host=f"evil.example:{port}") == 403
    assert upgrade_status(url, page_origin, target="/ws") == 403  # no token
    assert upgrade_status(url, page_origin, target="/ws?token=" + "0" * 32) == 403
    # The page without its token is refused too, and a page opened without
    # the token cannot connect.
    pg = browser.new_page()
    response = pg.goto(page_origin + "/")
    assert response.status == 403 and "token" in pg.inner_text("body")
    pg.close()


def test_more_clients_than_max_clients_are_refused(browser):
    p, url, log = start_server("--max-clients", "2")
    try:
        pages = [open_page(browser, url) for _ in range(2)]
        assert upgrade_status(url, url.split("/?")[0]) == 503
        pages[0].close()
        deadline, status = time.time() + 10, 503
        while status == 503 and time.time() < deadline:  # the closed page's place, once the server let it go
            time.sleep(0.05)
            status = upgrade_status(url, url.split("/?")[0])
        assert status == 101
        pages[1].close()
    finally:
        stop_server(p, log)


def bench(page, seconds, coalesce=True):
    # No focus distance: no PSF beside each frame; the frame alone is timed.
    page.evaluate("window.lgtsimViewer.send({set: {gather: 'tree', sphere: 0.5, cylinder: 0, pupil: 4, focus: null}})")
    settle(page)
    return page.evaluate(f"window.lgtsimBench({seconds}, 10, {'true' if coalesce else 'false'})")


def bench_server(browser, *extra):
    p, url, log = start_server(*extra)
    pg = open_page(browser, url)
    r = bench(pg, 4)
    pg.close()
    stop_server(p, log)
    return r


def test_frame_rate_of_fresh_parameters(browser, page, tmp_path):
    load = open("/proc/loadavg").read().split()[:3]
    small = bench(page, 4)
    every_state = bench(page, 4, coalesce=False)  # the page redraws its panels on every state message
    serial = bench_server(browser, "--pipeline", "off")  # the same 741x500, render and encode in turn
    big = bench_server(browser, "--upscale", "2")
    figures = {"load_average": load, "741x500": small, "741x500 panels on every state": every_state,
               "741x500 --pipeline off": serial, "1482x1000": big}
    print("\nfresh-parameter frames per second in the browser (tree gather, JPEG q95 4:4:4): "
          f"741x500 {small['fps']:.1f} fps ({serial['fps']:.1f} with --pipeline off: "
          f"{small['fps'] / max(serial['fps'], 1e-9):.2f}x; {every_state['fps']:.1f} with the panels redrawn on every"
          f" state), 1482x1000 {big['fps']:.1f} fps; load {' '.join(load)}")
    for size, r in (("741x500", small), ("741x500 panels on every state", every_state),
                    ("741x500 --pipeline off", serial), ("1482x1000", big)):
        print(f"  {size}: median frame {r['median_server_ms']:.1f} ms on the server = build {r['median_build_ms']:.2f}"
              f" + gather {r['median_gather_ms']:.1f} + encode {r['median_encode_ms']:.1f} ms (sRGB"
              f" {r['median_convert_ms']:.1f} + JPEG {r['median_jpeg_ms']:.1f})")
    if SCREENSHOT:
        with open(os.path.join(os.path.dirname(SCREENSHOT), "viewer_fps.json"), "w") as f:
            json.dump(figures, f, indent=1)
    for r in (small, every_state, serial, big):
        assert r["stale"] == 0  # each frame shown is of newer parameters
        assert r["fresh"] > 0


def test_screenshot(page):
    page.evaluate("""() => { const V = window.lgtsimViewer;
      V.send({set: {sphere: 1.5, cylinder: 0.5, axis: 30, pupil: 5, gather: 'tree'}}); }""")
    page.wait_for_function("window.lgtsimViewer.state.params.sphere === '1.5'")
    settle(page)
    box = page.locator("#frame").bounding_box()
    w = page.evaluate("document.getElementById('frame').width")
    x, y = 360, 300  # on the engine
    page.click("#frame", position={"x": (x + 0.5) * box["width"] / w, "y": (y + 0.5) * box["width"] / w})
    page.wait_for_function(f"(window.lgtsimViewer.state.focus || {{}}).pixel + '' === '{x},{y}'")
    page.evaluate("syncControls(window.lgtsimViewer.state.params)")  # the sliders show what is in force
    page.check("#split-on")
    page.evaluate("() => { const s = document.getElementById('split'); s.value = 35; s.dispatchEvent(new Event('input')); }")
    settle(page)
    page.wait_for_timeout(300)
    if SCREENSHOT:
        page.screenshot(path=SCREENSHOT)
        print(f"\nscreenshot -> {SCREENSHOT}")


def test_animate_mp4_plays_in_chromium(browser, tmp_path):
    """`lgtsim animate`'s MP4 (libx264 through libavcodec) opens in the browser's
    own <video>: its size, and a duration of frames / fps (the last frame counts)."""
    out = tmp_path / "pupil.mp4"
    r = subprocess.run([EXE, "-q", "animate", "--scene", SCENE, "--depth-scale", "0.4", "--crop", "300,180,160,120",
                        "--pupil-change", "2:6", "--frames", "6", "--fps", "24", "--no-sidecar", "-o", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    pg = browser.new_page()
    pg.goto(out.as_uri())  # Chromium's media document: one <video>
    pg.wait_for_function("(document.querySelector('video') || {}).readyState >= 2", timeout=30000)
    v = pg.evaluate("(() => { const v = document.querySelector('video');"
                    " return {w: v.videoWidth, h: v.videoHeight, d: v.duration, error: v.error && v.error.code}; })()")
    pg.close()
    print(f"\nanimate's MP4 in Chromium: {v}")
    assert v["error"] is None
    assert (v["w"], v["h"]) == (160, 120)
    assert abs(v["d"] - 6 / 24) < 1e-3  # the MP4's time base is 1/24 s
