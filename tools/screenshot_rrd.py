"""Render a .rrd recording to a PNG in rerun's own viewer, headless where need be.

    python tools/screenshot_rrd.py runs/task1.rrd shot.png
    python tools/screenshot_rrd.py runs/task1.rrd tc.png --view "all episodes: target-centred"
    python tools/screenshot_rrd.py runs/flight.rrd f.png --tab 0 --timeline sim_time --time 120

Without a display (Linux), it starts Xvfb; the viewer then renders with Mesa's software
Vulkan (``apt-get install xvfb mesa-vulkan-drivers libvulkan1``). It starts the viewer
binary that ships with rerun-sdk on FILE, drives it with ``rerun.experimental.ViewerClient``
(pick a tab, maximise one view, set the time), saves a screenshot and, with Pillow
installed, scales it down to ``--width`` pixels and quantises it to keep the PNG small.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_xvfb(size: str) -> tuple[subprocess.Popen, str]:
    for n in range(90, 130):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            break
    else:
        raise RuntimeError("no free X display number")
    w, h = (int(v) for v in size.split("x"))
    proc = subprocess.Popen(  # 3x the window, so the pointer (mid-screen) is off the window
        ["Xvfb", f":{n}", "-screen", "0", f"{3 * w}x{3 * h}x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    for _ in range(50):
        if Path(f"/tmp/.X11-unix/X{n}").exists():
            return proc, f":{n}"
        time.sleep(0.1)
    proc.terminate()
    raise RuntimeError("Xvfb did not start (apt-get install xvfb)")


def connect(cls: Any, url: str, timeout: float) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        try:
            return cls.connect(url)
        except ConnectionError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def wait_loaded(client: Any, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = client.get_state()
            if state.recordings and not state.loading and state.views:
                return
        except Exception:  # the viewer is still starting
            pass
        time.sleep(0.5)
    raise TimeoutError("the viewer did not load the recording in time")


def choose(client: Any, tab: str | None, view: str | None) -> None:
    """Activate a tab (index or name prefix) and/or maximise a view (name prefix)."""
    got = client.get_blueprint()
    bp = got.blueprint
    if tab is not None:
        tabs = [
            c["ContainerBlueprint"]
            for c in bp.values()
            if c.get("ContainerBlueprint", {}).get("container_kind") == "Tabs"
        ]
        if not tabs:
            raise SystemExit("the blueprint has no tabs")
        contents = tabs[0].get("contents") or []
        names = [
            (bp.get("/" + p, {}).get("ContainerBlueprint", {}).get("display_name") or "")
            for p in contents
        ]
        if tab.isdigit() and int(tab) < len(contents):
            target = contents[int(tab)]
        else:
            hits = [p for p, n in zip(contents, names, strict=True) if n.startswith(tab)]
            if not hits:
                raise SystemExit(f"no tab {tab!r}; tabs: {names}")
            target = hits[0]
        tabs[0]["active_tab"] = target
    if view is not None:
        views = [v for v in client.get_state().views if v.name.startswith(view)]
        if not views:
            names = [v.name for v in client.get_state().views]
            raise SystemExit(f"no view named {view!r}; views: {names}")
        bp["/viewport"]["ViewportBlueprint"]["maximized"] = views[0].view_id
    client.set_blueprint(bp, store_id=got.store_id)


def shrink(path: Path, width: int) -> None:
    try:
        from PIL import Image
    except ImportError:
        print("Pillow is not installed: the screenshot is left at full size", file=sys.stderr)
        return
    img = Image.open(path).convert("RGB")
    if img.width > width:
        img = img.resize((width, round(img.height * width / img.width)), Image.LANCZOS)
    img = img.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    img.save(path, optimize=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rrd", type=Path)
    p.add_argument("png", type=Path)
    p.add_argument("--tab", help="tab to show: index or name prefix (default: the stored one)")
    p.add_argument("--view", help="maximise the view whose name starts with this")
    p.add_argument("--timeline", default=None, help="timeline for --step/--time")
    p.add_argument("--step", type=int, help="set the time cursor to this step")
    p.add_argument("--time", type=float, help="set the time cursor to these seconds")
    p.add_argument("--size", default="1600x1000", help="viewer window, points (1600x1000)")
    p.add_argument("--width", type=int, default=1600, help="PNG width after scaling (1600)")
    p.add_argument("--settle", type=float, default=4.0, help="seconds before the shot (4)")
    p.add_argument("--timeout", type=float, default=240.0, help="seconds to wait for the viewer")
    args = p.parse_args(argv)
    if not args.rrd.is_file():
        p.error(f"no such file: {args.rrd}")

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from rerun.experimental import ViewerClient

    from mavtrack.recording.stream import viewer_executable

    env = dict(os.environ)
    home = tempfile.mkdtemp(prefix="rrdshot-home-")
    run = tempfile.mkdtemp(prefix="rrdshot-run-")
    os.chmod(run, 0o700)
    env.update(HOME=home, XDG_RUNTIME_DIR=run, RERUN_APP_ONLY="true")
    xvfb = None
    if sys.platform.startswith("linux") and not env.get("DISPLAY"):
        xvfb, env["DISPLAY"] = start_xvfb(args.size)
    port = free_port()
    viewer = subprocess.Popen(
        [
            viewer_executable(),
            "--port",
            str(port),
            "--window-size",
            args.size,
            "--hide-welcome-screen",
            str(args.rrd.resolve()),
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        client = connect(ViewerClient, f"rerun+http://127.0.0.1:{port}/proxy", args.timeout)
        wait_loaded(client, args.timeout)
        if args.tab is not None or args.view is not None:
            choose(client, args.tab, args.view)
        if args.step is not None:
            client.set_time(args.timeline or "step", sequence=args.step, play_state="paused")
        elif args.time is not None:
            client.set_time(args.timeline or "sim_time", duration=args.time, play_state="paused")
        out = args.png.resolve()
        out.parent.mkdir(parents=True, exist_ok=True)
        saved = 0
        for _ in range(5):  # plots animate to their ranges: let the software renderer settle
            time.sleep(args.settle)
            try:
                client.save_screenshot(str(out))
                saved += 1
            except TimeoutError:  # a busy machine: the viewer paints slowly
                continue
            if saved == 2:
                break
        if not saved:
            raise SystemExit("the viewer did not paint a screenshot in time")
        shrink(out, args.width)
        print(f"{out} ({out.stat().st_size // 1024} KB)")
    finally:
        viewer.terminate()
        try:
            viewer.wait(timeout=20)
        except subprocess.TimeoutExpired:
            viewer.kill()
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(timeout=20)
    return 0


if __name__ == "__main__":
    sys.exit(main())
