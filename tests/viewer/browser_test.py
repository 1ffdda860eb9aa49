#!/usr/bin/env python3
"""The viewer in a real browser (ctest label `browser`): runs the short demo with dnmap-viewer, opens the
page in headless Chromium (WebGL through SwiftShader), drives it over the DevTools protocol, takes two
screenshots some seconds apart and checks that the map covers a real share of the canvas and that it grew
between them. Then it waits for the demo's own verdict (its map against the city's ground truth, at the
DEMO_MIN_* thresholds ctest sets) and fails with it: this is also the suite's short demo without security
and with one server. Screenshots and the measured figures land in $DEMO_OUT (browser_1.png, browser_2.png,
browser.json)."""
import base64, io, json, os, re, shutil, signal, socket, subprocess, sys, tempfile, threading, time, urllib.request

import websocket  # python3-websocket (Debian)
from PIL import Image  # python3-pil (Debian)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
OUT = os.environ.get("DEMO_OUT", os.path.join(ROOT, "out", "viewer_browser"))
# The demo city (dnmap sim defaults: centred on the origin, about 170 m across) seen from the south, the same for both shots.
VIEW = os.environ.get("VIEWER_TEST_VIEW", "-55,-115,105,0,-5,0")
MIN_COVER = float(os.environ.get("VIEWER_TEST_MIN_COVER", "0.015"))  # share of the canvas (5 scans per robot: 3 % seen)
MIN_GROWTH = float(os.environ.get("VIEWER_TEST_MIN_GROWTH", "1.05"))  # second shot over the first
CLEAR = (0x10, 0x14, 0x1A)  # the page's background
FIRST_MESH_MAX_S = float(os.environ.get("VIEWER_TEST_FIRST_MESH_MAX_S", "240"))  # a loaded machine trains slowly
SECOND_SHOT_MAX_S = float(os.environ.get("VIEWER_TEST_SECOND_SHOT_MAX_S", "100"))
VERDICT_MAX_S = float(os.environ.get("VIEWER_TEST_VERDICT_MAX_S", "240"))  # after the second shot


def log(*a):
    print("[browser_test %5.1fs]" % (time.time() - T0), *a, flush=True)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cdp:
    """A minimal DevTools-protocol client over the browser's WebSocket (python3-websocket)."""

    def __init__(self, url):
        self.ws = websocket.create_connection(url, timeout=180, suppress_origin=True)
        self.next_id = 0

    def call(self, method, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            m = json.loads(self.ws.recv())
            if m.get("id") == self.next_id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m["result"]

    def eval(self, expression):
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"page error in {expression}: {r['exceptionDetails']}")
        return r["result"].get("value")


def coverage(png_bytes):
    """Share of pixels that are not the background (the map, its borders, the robots)."""
    img = Image.open(io.BytesIO(png_bytes)).convert("RGB")
    px = img.getdata()
    n = sum(1 for p in px if max(abs(p[0] - CLEAR[0]), abs(p[1] - CLEAR[1]), abs(p[2] - CLEAR[2])) > 24)
    return n / (img.width * img.height)


def canvas_png(cdp):
    url = cdp.eval("document.querySelector('canvas').toDataURL('image/png')")
    return base64.b64decode(url.split(",", 1)[1])


def shot(cdp, name):
    data = base64.b64decode(cdp.call("Page.captureScreenshot", format="png")["data"])
    with open(os.path.join(OUT, name), "wb") as f:
        f.write(data)
    canvas = canvas_png(cdp)
    with open(os.path.join(OUT, name.replace(".png", "_canvas.png")), "wb") as f:
        f.write(canvas)
    stats = cdp.eval("JSON.stringify(window.dnmapStats)")
    return coverage(canvas), json.loads(stats)


def main():
    os.makedirs(OUT, exist_ok=True)
    port = free_port()
    # The metrics need the density of demo_short's evaluation: at 200 000 samples on the city's meshes
    # the points alone are centimetres apart and the F-score at 10 cm reads about 45 % for a 77 % map.
    env = dict(os.environ, DEMO_SKIP_SETUP="1", DEMO_SCANS=os.environ.get("DEMO_SCANS", "5"),
               DEMO_VIEWER="1", DEMO_VIEWER_PORT=str(port), DEMO_OUT=os.path.join(OUT, "demo"),
               DEMO_QUERY_POINTS=os.environ.get("DEMO_QUERY_POINTS", "500000"),
               DEMO_EVAL_SAMPLES=os.environ.get("DEMO_EVAL_SAMPLES", "1000000"))
    profile = tempfile.mkdtemp(prefix="dnmap-chromium-")
    browser = demo = None
    try:
        # The browser first (it takes seconds to start), so that the page is open before the first tile.
        debug_port = free_port()
        browser = subprocess.Popen(
            ["chromium", "--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", "--window-size=1280,800", f"--remote-debugging-port={debug_port}",
             "--remote-debugging-address=127.0.0.1", f"--user-data-dir={profile}", "--no-first-run",
             "--disable-extensions", "--disable-background-networking", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        page_ws = None
        for _ in range(100):
            try:
                targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{debug_port}/json", timeout=2))
                page_ws = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
                break
            except Exception:
                time.sleep(0.3)
        if page_ws is None:
            raise SystemExit("FAIL: headless chromium did not start")
        cdp = Cdp(page_ws)
        cdp.call("Page.enable")
        cdp.call("Runtime.enable")
        # The demo in a process group of its own: stopping the group stops every process it started.
        demo = subprocess.Popen(["bash", os.path.join(ROOT, "deploy", "demo.sh")], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
        url = None
        deadline = time.time() + 120
        while time.time() < deadline and url is None:
            line = demo.stdout.readline()
            if not line:
                break
            print("   demo:", line.rstrip(), flush=True)
            m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
            if m:
                url = m.group(1)
        if url is None:
            raise SystemExit("FAIL: the demo printed no viewer URL")
        log("viewer at", url)
        # The demo's output must keep flowing or it blocks on a full pipe. Its verdict: "demo: PASS", "demo:
        # FAIL ..." or another "demo: ..." line that stops it (a server or a robot that failed).
        verdict = {"line": None}
        verdict_seen = threading.Event()

        def follow_demo():
            for l in demo.stdout:
                print("   demo:", l.rstrip(), flush=True)
                if l.startswith("demo: ") and verdict["line"] is None:
                    verdict["line"] = l.strip()
                    verdict_seen.set()
            verdict_seen.set()  # the demo ended

        threading.Thread(target=follow_demo, daemon=True).start()

        cdp.call("Page.navigate", url=f"{url}?view={VIEW}")
        log("page opened")

        # First shot: once some regions are on the page.
        t_first = None
        deadline = time.time() + FIRST_MESH_MAX_S
        while time.time() < deadline:
            s = cdp.eval("window.dnmapStats ? JSON.stringify(window.dnmapStats) : null")
            s = json.loads(s) if s else {}
            if s.get("triangles", 0) > 0:
                t_first = time.time()
                break
            time.sleep(0.5)
        if t_first is None:
            raise SystemExit("FAIL: no region mesh reached the page")
        time.sleep(1.0)  # let the first batch render
        c1, s1 = shot(cdp, "browser_1.png")
        log(f"shot 1: coverage {100 * c1:.1f} %, {s1['regions']} regions, {s1['triangles']} triangles")

        # Second shot: at least 8 s later, once the server has trained every region and the page holds the
        # mesh of every tile's latest version (or after SECOND_SHOT_MAX_S).
        deadline = t_first + SECOND_SHOT_MAX_S
        while time.time() < deadline:
            time.sleep(2.0)
            done = cdp.eval("""(() => { const s = window.dnmapState; if (!s || !s.server) return false;
                const idle = s.server.queue_depth === 0 && s.server.work_regions === 0 && s.server.model_version > 0;
                return idle && s.tiles.length > 0 && s.tiles.every(t => t.meshed_version === t.version)
                  && window.dnmapStats.regions >= s.tiles.length; })()""")
            if time.time() - t_first >= 8 and done:
                break
        time.sleep(1.0)
        c2, s2 = shot(cdp, "browser_2.png")
        # Frames per second the page can draw with the whole map (10 frames back to back, each finished).
        draw_fps = cdp.eval("window.dnmapBenchFrames(10)") or 0
        log(f"shot 2: coverage {100 * c2:.1f} %, {s2['regions']} regions, {s2['triangles']} triangles, "
            f"{s2.get('frame_ms', 0):.0f} ms per frame, {draw_fps:.1f} fps drawing back to back")
        stats = json.load(urllib.request.urlopen(url + "stats", timeout=5))
        log(f"tile -> browser p50 {stats.get('browser_latency_p50_s')} s, p95 {stats.get('browser_latency_p95_s')} s "
            f"({stats.get('browser_acks')} updates in place), {stats.get('bytes_sent')} bytes sent, "
            f"{stats.get('dropped_slow')} browsers dropped as slow")
        # The demo's own verdict on its map (it holds the viewer afterwards, DEMO_HOLD=1).
        t_shot = time.time()
        verdict_seen.wait(VERDICT_MAX_S)
        log(f"demo verdict after {time.time() - t_shot:.0f} s: {verdict['line']}")
        result = {"coverage_1": c1, "coverage_2": c2, "page_1": s1, "page_2": s2, "seconds_between": t_shot - t_first,
                  "draw_fps": draw_fps, "viewer": stats, "demo_verdict": verdict["line"]}
        with open(os.path.join(OUT, "browser.json"), "w") as f:
            json.dump(result, f, indent=1)
        log("viewer stats", json.dumps(stats))
        ok = True
        if c2 < MIN_COVER:
            log(f"FAIL: the map covers {100 * c2:.1f} % of the canvas (at least {100 * MIN_COVER:.0f} % expected)")
            ok = False
        if c2 < MIN_GROWTH * c1:
            log(f"FAIL: the map did not grow between the shots ({100 * c1:.1f} % -> {100 * c2:.1f} %)")
            ok = False
        if verdict["line"] != "demo: PASS":
            log(f"FAIL: the demo's map did not pass ({verdict['line'] or 'no verdict within %.0f s' % VERDICT_MAX_S}):"
                f" see {OUT}/demo/eval.json")
            ok = False
        log(("PASS" if ok else "FAIL") + f": screenshots in {OUT}/browser_1.png, browser_2.png")
        return 0 if ok else 1
    finally:
        if browser:
            browser.terminate()
            try:
                browser.wait(10)
            except subprocess.TimeoutExpired:
                browser.kill()
        if demo:
            for sig in (signal.SIGTERM, signal.SIGKILL):  # the demo's group: its server, robots, viewer, client
                try:
                    os.killpg(demo.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    demo.wait(15)
                    time.sleep(1)
                except subprocess.TimeoutExpired:
                    pass
        shutil.rmtree(profile, ignore_errors=True)


T0 = time.time()
if __name__ == "__main__":
    sys.exit(main())
