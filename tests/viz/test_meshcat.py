"""ioc.viz.replay: import boundary, HTML export, server cleanup, and a headless-browser render."""

from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio
import pytest

import robots

meshcat = pytest.importorskip("meshcat")

from ioc.viz import Replay, replay  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DT = 0.05


def sweep(robot, T=40, amplitude=0.8):
    """Configurations (T + 1, nq): a straight sweep in the tangent space away from q0."""
    direction = np.linspace(1.0, 0.5, robot.nv) * amplitude
    return np.array(
        [
            pinocchio.integrate(robot.model, robot.q0, s * direction)
            for s in np.linspace(0, 1, T + 1)
        ]
    )


def run_python(code):
    return subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


def test_import_ioc_does_not_import_meshcat():
    result = run_python("import sys, ioc; print('meshcat' in sys.modules)")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


def test_import_viz_does_not_import_meshcat():
    result = run_python("import sys, ioc.viz; print('meshcat' in sys.modules)")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


def test_missing_meshcat_raises_import_error_naming_the_extra():
    code = (
        "import sys; sys.modules['meshcat'] = None\n"
        "import numpy as np, robots\n"
        "from ioc.viz import replay\n"
        "robot = robots.load('planar_arm')\n"
        "try:\n"
        "    replay(robot, np.zeros((3, robot.nq)), dt=0.1, html='unused.html')\n"
        "except ImportError as error:\n"
        "    print(error)\n"
    )
    result = run_python(code)
    assert result.returncode == 0, result.stderr
    assert 'pip install "ioc[viz]"' in result.stdout


def assert_self_contained(text):
    assert "MeshCat.Viewer" in text
    # main.min.js is inlined: its webpack runtime and three.js are in the page itself.
    assert len(re.findall(r"<script>", text)) >= 2
    assert "THREE" in text
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.IGNORECASE)
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']https?:", text, re.IGNORECASE)
    assert not re.search(r"\bsrc\s*=\s*[\"']https?:", text, re.IGNORECASE)
    # The scene and the animation are embedded as data: URLs fed to the viewer.
    assert "data:application/octet-binary;base64," in text
    assert text.count("handle_command_bytearray") > 10


def animation_command_present(text):
    """Whether one embedded command is the set_animation (msgpack-encoded, base64 in the page)."""
    import base64

    import umsgpack

    for blob in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", text):
        command = umsgpack.unpackb(base64.b64decode(blob))
        if command.get("type") == "set_animation":
            return command
    return None


@pytest.mark.parametrize(
    ("name", "min_size", "max_size"),
    [("ur5", 3_000_000, 60_000_000), ("planar_arm", 800_000, 3_000_000)],
)
def test_html_export_is_self_contained(tmp_path, name, min_size, max_size):
    robot = robots.load(name)
    qs = sweep(robot)
    vs = np.zeros((len(qs), robot.nv))
    html = tmp_path / "out" / f"{name}.html"
    result = replay(robot, [qs, np.hstack([qs[:30], vs[:30]])], dt=DT, html=html)
    assert isinstance(result, Replay)
    assert result.html == html and result.url is None
    assert result.frames == 41 and result.duration == pytest.approx(40 * DT)
    assert html.is_file() and min_size < html.stat().st_size < max_size
    assert [p.name for p in html.parent.iterdir()] == [html.name]  # no temporary file left
    text = html.read_text(encoding="utf-8")
    assert_self_contained(text)
    command = animation_command_present(text)
    assert command is not None and command["options"]["play"] is True
    paths = {animation["path"] for animation in command["animations"]}
    assert "/meshcat/robot_0/marker" in paths and "/meshcat/robot_1/marker" in paths
    clip = command["animations"][0]["clip"]
    assert clip["fps"] == pytest.approx(1 / DT)
    assert len(clip["tracks"][0]["keys"]) == 41
    assert "frames=41" in repr(result)


@pytest.mark.parametrize("name", robots.names())
def test_every_registry_robot_can_be_replayed(tmp_path, name):
    robot = robots.load(name)
    html = tmp_path / "replay.html"
    replay(robot, sweep(robot, T=5), dt=DT, html=html, animate_all=False)
    assert_self_contained(html.read_text(encoding="utf-8"))


def test_server_is_stopped_after_export_and_on_close(tmp_path, monkeypatch):
    started = []
    original = meshcat.Visualizer.__init__

    def recording_init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        started.append(self)

    monkeypatch.setattr(meshcat.Visualizer, "__init__", recording_init)
    robot = robots.load("planar_arm")
    replay(robot, sweep(robot, T=5), dt=DT, html=tmp_path / "a.html")
    assert started[-1].window.server_proc.poll() is not None

    with replay(robot, sweep(robot, T=5), dt=DT, open_server=True) as live:
        assert live.html is None
        assert live.url.startswith("http://127.0.0.1:")
        assert started[-1].window.server_proc.poll() is None
    assert started[-1].window.server_proc.poll() is not None
    live.close()  # idempotent


def test_invalid_arguments(tmp_path):
    robot = robots.load("planar_arm")
    qs = sweep(robot, T=3)
    html = tmp_path / "x.html"
    with pytest.raises(ValueError, match="dt must be positive"):
        replay(robot, qs, dt=0.0, html=html)
    with pytest.raises(ValueError, match="nothing to produce"):
        replay(robot, qs, dt=DT)
    with pytest.raises(ValueError, match="no frame 'nope'"):
        replay(robot, qs, dt=DT, frame="nope", html=html)
    with pytest.raises(ValueError, match="expected"):
        replay(robot, np.zeros((4, robot.nq + 1)), dt=DT, html=html)
    with pytest.raises(ValueError, match="non-empty"):
        replay(robot, [], dt=DT, html=html)
    assert not html.exists()


# --- Headless browser: the exported page really renders and animates. ---------------------------

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    # WebGL without a GPU: ANGLE on SwiftShader (software Vulkan), opted into explicitly.
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--window-size=800,600",
)


def chromium_binary():
    for candidate in (os.environ.get("IOC_CHROMIUM"), "chromium", "chromium-browser"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


def screenshot(chromium, page, png, profile, budget_ms):
    """Renders `page` for `budget_ms` of virtual time and saves a PNG; returns seconds taken."""
    start = time.perf_counter()
    subprocess.run(
        [
            chromium,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            f"--virtual-time-budget={budget_ms}",
            f"--screenshot={png}",
            page.as_uri(),
        ],
        capture_output=True,
        timeout=60,
        check=True,
    )
    assert png.is_file(), f"chromium wrote no screenshot {png}"
    return time.perf_counter() - start


def pixels(png):
    from PIL import Image

    with Image.open(png) as image:
        return np.asarray(image.convert("RGB"), dtype=np.int16)


def differing_pixels(a, b, threshold=30):
    return int((np.abs(pixels(a) - pixels(b)).sum(axis=-1) > threshold).sum())


@pytest.mark.slow
def test_exported_page_renders_and_animates_in_headless_chromium(tmp_path):
    chromium = chromium_binary()
    if chromium is None:
        pytest.skip("chromium not installed (run .ci/install_browser.sh); browser test skipped")
    robot = robots.load("planar_arm")
    qs = sweep(robot, T=40, amplitude=1.5)  # 2 s of motion at DT
    page = tmp_path / "replay.html"
    replay(robot, qs, dt=DT, html=page, loop=False)

    empty = tmp_path / "empty.html"
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
        vis = meshcat.Visualizer()
    try:
        empty.write_text(vis.static_html(), encoding="utf-8")
    finally:
        vis.window.zmq_socket.close(linger=0)
        vis.window.server_proc.kill()
        vis.window.server_proc.wait()

    shots = {}
    for label, target, budget in (
        ("empty", empty, 1000),
        ("early", page, 300),
        ("late", page, 1500),
    ):
        png = tmp_path / f"{label}.png"
        seconds = screenshot(chromium, target, png, tmp_path / f"profile-{label}", budget)
        shots[label] = png
        print(f"{label}: {seconds:.1f} s")
    drawn = differing_pixels(shots["empty"], shots["early"])
    moved = differing_pixels(shots["early"], shots["late"])
    print(f"differing pixels: empty vs scene {drawn}, t=0.3 s vs t=1.5 s {moved}")
    height, width, _ = pixels(shots["early"]).shape
    assert (width, height) == (800, 600)
    assert drawn > 2000, "the robot and its trace should be drawn"
    assert moved > 300, "the animation should advance between the two screenshots"
