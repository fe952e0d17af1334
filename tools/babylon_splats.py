"""Babylon.js' view of a GLB's Gaussian splats, drawn by a real browser: headless Chromium
(software WebGL through SwiftShader) loads tools/babylon_splats.html, whose module reads the
file with Babylon's own glTF loader and KHR_gaussian_splatting extension, plays the first
clip to --time and draws the splats from the given camera. The canvas comes back as a PNG.

    .venv/bin/python tools/babylon_splats.py FILE.glb --out OUT.png --size 200 \
        --eye X,Y,Z --target X,Y,Z --fov RADIANS --time SECONDS [--bg R,G,B]

The camera is in glTF's right-handed Y-up axes with +Y kept up and a horizontal field of
view, as `riggs render --eye --target --fov` takes it (in degrees there). Prints one JSON
line: {"splats", "meshes", "seconds"}. Needs Debian's chromium and tools/node_modules
(`bash tools/setup.sh`).
"""

from __future__ import annotations

import argparse
import base64
import http.server
import json
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
from pathlib import Path

TOOLS = Path(__file__).resolve().parent


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if path := shutil.which(name):
            return path
    sys.exit("babylon_splats: chromium not found: run `bash tools/setup.sh`")


def serve(glb: Path, result: dict, done: threading.Event):
    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *a, **k):
            super().__init__(*a, directory=str(TOOLS), **k)

        def log_message(self, *a):
            pass

        def do_GET(self):
            if urllib.parse.urlparse(self.path).path == "/asset.glb":
                body = glb.read_bytes()
                self.send_response(200)
                self.send_header("Content-Type", "model/gltf-binary")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)
                return
            super().do_GET()

        def do_POST(self):
            n = int(self.headers.get("Content-Length", 0))
            result.update(json.loads(self.rfile.read(n)))
            self.send_response(204)
            self.end_headers()
            done.set()

    Handler.extensions_map = {**Handler.extensions_map, ".mjs": "text/javascript", ".js": "text/javascript"}
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("glb", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--size", default="200", help="W or W,H pixels")
    ap.add_argument("--eye", required=True)
    ap.add_argument("--target", required=True)
    ap.add_argument("--fov", type=float, required=True, help="horizontal, radians")
    ap.add_argument("--time", type=float, default=0.0)
    ap.add_argument("--bg", default="1,1,1")
    ap.add_argument("--timeout", type=float, default=240.0)
    a = ap.parse_args()
    if not a.glb.is_file():
        sys.exit(f"babylon_splats: {a.glb}: no such file")
    if not (TOOLS / "node_modules" / "@babylonjs" / "loaders").is_dir():
        sys.exit("babylon_splats: tools/node_modules/@babylonjs missing: run `bash tools/setup.sh`")
    w, h = (a.size.split(",") * 2)[:2]
    result: dict = {}
    done = threading.Event()
    server = serve(a.glb.resolve(), result, done)
    query = urllib.parse.urlencode({"w": w, "h": h, "eye": a.eye, "target": a.target, "fov": a.fov,
                                    "time": a.time, "bg": a.bg})
    url = f"http://127.0.0.1:{server.server_address[1]}/babylon_splats.html?{query}"
    start = time.time()
    with tempfile.TemporaryDirectory(prefix="riggs-chromium-") as profile:
        proc = subprocess.Popen(
            [chromium(), "--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
             "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
             "--no-first-run", f"--user-data-dir={profile}", f"--window-size={w},{h}", url],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            finished = done.wait(a.timeout)
        finally:
            proc.kill()
            _, err = proc.communicate()
            server.shutdown()
    if not finished:
        sys.exit(f"babylon_splats: no picture from Chromium within {a.timeout:.0f} s\n{err[-2000:]}")
    if "error" in result:
        sys.exit(f"babylon_splats: {a.glb}: {result['error']}")
    png = result["png"].split(",", 1)[1]
    a.out.write_bytes(base64.b64decode(png))
    print(json.dumps({"splats": result["splats"], "meshes": result["meshes"],
                      "seconds": round(time.time() - start, 1)}))


if __name__ == "__main__":
    main()
