"""Trajectory replay in MeshCat: an animated robot and the end-effector trace of every trajectory.

`replay` builds one MeshCat scene: a robot instance per trajectory, animated with MeshCat's
animation API (so a saved HTML file plays on its own, with no server), and a colored line strip
for the path of `frame` along each trajectory. Robots with a `visual_model` are drawn from their
meshes through `pinocchio.visualize.MeshcatVisualizer`; robots built in code (no visual model)
get a stick figure from their kinematics: a sphere per joint (a box for prismatic joints and
free-flyers), a cylinder from each joint to its children and frames, and a sphere at `frame`.

meshcat is imported lazily, inside `replay`: importing this module never imports it.
"""

from __future__ import annotations

import contextlib
import io
import os
import select
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio

from ioc import lifeline
from ioc.costs.kinematics import frame_index, frame_positions
from ioc.errors import NonFiniteError, ShapeError
from ioc.files import write_text
from ioc.types import Array, Trajectory

_INSTALL_HINT = (
    'ioc.viz needs meshcat, from the `viz` extra: pip install "ioc[viz]" (in a source checkout: '
    'pip install -e ".[viz]")'
)

# Tableau 10: trace k gets _COLORS[k % 10]; robot instance k's end-effector marker too.
_COLORS = (
    0x1F77B4,
    0xFF7F0E,
    0x2CA02C,
    0xD62728,
    0x9467BD,
    0x8C564B,
    0xE377C2,
    0x7F7F7F,
    0xBCBD22,
    0x17BECF,
)
_SKELETON_COLOR = 0xB0B0B0


@dataclass(frozen=True)
class Replay:
    """What `replay` built: the HTML file written, the live server's URL, the animation length.

    With `open_server=True` the MeshCat server keeps running until `close()` (or the end of a
    `with` block, or interpreter exit); otherwise it is already stopped and `close()` does nothing.
    """

    html: Path | None
    """The HTML file written, or None."""
    url: str | None
    """URL of the running MeshCat server (127.0.0.1), or None once it is stopped."""
    frames: int
    """Number of animation frames (the longest trajectory's T + 1)."""
    duration: float
    """Animation length in seconds, (frames - 1) * dt."""
    _visualizer: Any = field(default=None, repr=False, compare=False)

    def close(self) -> None:
        """Stops the MeshCat server, if still running (idempotent)."""
        if self._visualizer is not None:
            _close_visualizer(self._visualizer)

    def __enter__(self) -> Replay:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"Replay(frames={self.frames}, duration={self.duration:g} s, html={self.html}, "
            f"url={self.url})"
        )


def replay(
    robot: Any,
    trajectories: Any,
    *,
    dt: float,
    frame: str | None = None,
    html: str | os.PathLike[str] | None = None,
    open_server: bool = False,
    animate_all: bool = True,
    loop: bool = True,
) -> Replay:
    """Replays trajectories of a robot in MeshCat, exported as HTML and/or served live.

    Args:
        robot: A `robots.RobotModel` (uses `.model`, `.visual_model`, `.frame`).
        trajectories: One trajectory or a sequence of them. Each is a `Trajectory` (its `xs`),
            or an array of configurations (T + 1, nq) or states (T + 1, nq + nv); only the first
            nq columns are used. Trajectories may have different lengths: shorter ones hold
            their last configuration until the longest ends.
        dt: Time step between consecutive configurations (s), positive.
        frame: Frame whose path is drawn as a line strip per trajectory; `robot.frame` when None.
        html: Path of a standalone HTML file to write (atomically); it embeds the viewer's
            JavaScript and the scene, plays the animation on open and needs no server.
        open_server: Keep the MeshCat server running (127.0.0.1) for a live view at the returned
            `url`; stop it with `Replay.close()`.
        animate_all: One robot instance per trajectory when True; only the first trajectory's
            robot when False (meshes are embedded once per instance, so this shrinks the HTML).
        loop: Repeat the animation forever when True; play it once when False.

    Returns:
        The `Replay`.

    Raises:
        ImportError: If meshcat is not installed (the message names the `viz` extra).
        ValueError: If `dt` is not positive, no trajectory is given, or neither `html` nor
            `open_server` asks for an output; `frame` unknown.
        ShapeError: If a trajectory is not 2-D with nq or nq + nv columns.
        NonFiniteError: If a configuration holds NaN or infinite values.
    """
    meshcat = _import_meshcat()
    if not dt > 0.0:
        raise ValueError(f"dt must be positive; got {dt}")
    if html is None and not open_server:
        raise ValueError("nothing to produce: pass html=PATH and/or open_server=True")
    model: pinocchio.Model = robot.model
    frame_id = frame_index(model, robot.frame if frame is None else frame)
    paths = _configurations(trajectories, model.nq, model.nv)
    frames = max(len(qs) for qs in paths)
    paths = [_pad(qs, frames) for qs in paths]
    html_path = None if html is None else Path(html)

    server, zmq_url = _start_server()
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL on start
            vis = meshcat.Visualizer(zmq_url=zmq_url)
    except BaseException:
        _stop(server)
        raise
    vis.window.server_proc = server  # stopped with the visualizer (_close_visualizer)
    try:
        animation = meshcat.animation.Animation(default_framerate=1.0 / dt)
        traces = [frame_positions(model, frame_id, qs) for qs in paths]
        instances = paths if animate_all else paths[:1]
        for k, qs in enumerate(instances):
            root = f"robot_{k}"
            if robot.visual_model is not None:
                _add_meshes(vis, animation, model, robot.visual_model, root, qs)
            else:
                _add_skeleton(vis, animation, model, root, qs, frame_id, _extent(model, traces))
            _add_marker(vis, animation, root, traces[k], _COLORS[k % len(_COLORS)], traces)
        for k, positions in enumerate(traces):
            _add_trace(vis, f"traces/{k}", positions, _COLORS[k % len(_COLORS)])
        _place_camera(vis, model, traces)
        repetitions = float("inf") if loop else 1
        vis.set_animation(animation, play=True, repetitions=repetitions)
        if html_path is not None:
            html_path.parent.mkdir(parents=True, exist_ok=True)
            write_text(html_path, vis.static_html())
    except BaseException:
        _close_visualizer(vis)
        raise
    if not open_server:
        _close_visualizer(vis)
        return Replay(html_path, None, frames, (frames - 1) * dt)
    return Replay(html_path, vis.url(), frames, (frames - 1) * dt, vis)


SERVER_TIMEOUT = 60.0
"""Seconds to wait for the MeshCat server to print its address."""


def _start_server() -> tuple[subprocess.Popen, str]:
    """Starts MeshCat's server as a child that exits with this process (:mod:`ioc.lifeline`).

    meshcat's own ``Visualizer()`` starts the same server in a new session with nothing tying
    it to its parent, so a killed ``ioc view`` left it running. Here it runs under the
    lifeline launcher, started as a file with ``-P`` (its folder kept off ``sys.path``) so that
    the child imports neither ``ioc`` nor a module of ``ioc`` named like a standard one.

    Returns:
        The server process and its ZeroMQ address.

    Raises:
        RuntimeError: If the server exits or prints no address within :data:`SERVER_TIMEOUT`.
    """
    command = [sys.executable, "-u", "-P", lifeline.__file__, str(os.getpid()),
               "meshcat.servers.zmqserver"]  # fmt: skip
    server = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.monotonic() + SERVER_TIMEOUT
    line = b""
    while not line.startswith(b"zmq_url="):
        ready, _, _ = select.select([server.stdout], [], [], max(0.0, deadline - time.monotonic()))
        line = server.stdout.readline() if ready else b""
        if not ready or (not line and server.poll() is not None):
            _stop(server)
            raise RuntimeError("the MeshCat server did not start (no address printed)")
    return server, line.decode().strip().partition("=")[2]


def _stop(server: subprocess.Popen) -> None:
    if server.poll() is None:
        server.kill()
        server.wait()
    if server.stdout is not None:
        server.stdout.close()


def _import_meshcat() -> Any:
    try:
        import meshcat
        import meshcat.animation
        import meshcat.geometry
    except ImportError as error:
        raise ImportError(_INSTALL_HINT) from error
    return meshcat


def _configurations(trajectories: Any, nq: int, nv: int) -> list[Array]:
    """The (T + 1, nq) configuration arrays of one trajectory or a sequence of them."""
    if isinstance(trajectories, Trajectory) or (
        isinstance(trajectories, np.ndarray) and trajectories.ndim == 2
    ):
        trajectories = [trajectories]
    if not isinstance(trajectories, Sequence | np.ndarray) or len(trajectories) == 0:
        raise ValueError("trajectories must be a trajectory or a non-empty sequence of them")
    paths = []
    for k, item in enumerate(trajectories):
        xs = np.asarray(item.xs if isinstance(item, Trajectory) else item, dtype=np.float64)
        if xs.ndim != 2 or xs.shape[0] == 0 or xs.shape[1] not in (nq, nq + nv):
            raise ShapeError(
                f"trajectory {k} has shape {xs.shape}; expected (T + 1, nq) = (T + 1, {nq}) or "
                f"(T + 1, nq + nv) = (T + 1, {nq + nv})"
            )
        qs = xs[:, :nq]
        if not np.all(np.isfinite(qs)):
            raise NonFiniteError(f"trajectory {k} has non-finite configurations")
        paths.append(qs)
    return paths


def _pad(qs: Array, frames: int) -> Array:
    """`qs` extended to `frames` rows by repeating its last configuration."""
    return np.vstack([qs, np.repeat(qs[-1:], frames - len(qs), axis=0)])


def _set_keyframe(animation: Any, vis: Any, path: str, t: int, transform: Array) -> None:
    """Records the rigid transform of node `path` at frame `t` (position and quaternion)."""
    with animation.at_frame(vis, t) as frame:
        frame[path].set_transform(transform)


def _add_meshes(
    vis: Any,
    animation: Any,
    model: pinocchio.Model,
    visual_model: pinocchio.GeometryModel,
    root: str,
    qs: Array,
) -> None:
    """Loads the visual meshes under `root` and records their placements along `qs`."""
    from pinocchio.visualize import MeshcatVisualizer

    viewer = MeshcatVisualizer(model, None, visual_model)
    viewer.initViewer(viewer=vis)
    viewer.loadViewerModel(rootNodeName=root)
    viewer.display(qs[0])  # static placements, with mesh scaling, for the first frame
    data = model.createData()
    geometry_data = visual_model.createData()
    for t, q in enumerate(qs):
        pinocchio.forwardKinematics(model, data, q)
        pinocchio.updateGeometryPlacements(model, data, visual_model, geometry_data)
        for g, geometry in enumerate(visual_model.geometryObjects):
            # Keyframes carry no scale: the node keeps the mesh scale of its static transform.
            path = viewer.getViewerNodeName(geometry, pinocchio.GeometryType.VISUAL)
            _set_keyframe(animation, vis, path, t, geometry_data.oMg[g].homogeneous)


def _extent(model: pinocchio.Model, traces: list[Array]) -> float:
    """A length scale of the robot and its motion, for sizing the stick figure."""
    lengths = [np.linalg.norm(p.translation) for p in model.jointPlacements]
    lengths += [np.linalg.norm(f.placement.translation) for f in model.frames]
    reach = float(sum(lengths[1:])) if len(lengths) > 1 else 0.0
    spread = max(float(np.ptp(positions, axis=0).max()) for positions in traces)
    return max(reach / 2.0, spread / 4.0, 0.25)


def _add_skeleton(
    vis: Any,
    animation: Any,
    model: pinocchio.Model,
    root: str,
    qs: Array,
    frame_id: int,
    scale: float,
) -> None:
    """A stick figure of the kinematic tree under `root`, animated along `qs`."""
    import meshcat.geometry as mg

    material = mg.MeshLambertMaterial(color=_SKELETON_COLOR)
    radius = 0.06 * scale
    children: dict[int, list[Array]] = {j: [] for j in range(model.njoints)}
    for j in range(1, model.njoints):
        children[model.parents[j]].append(np.array(model.jointPlacements[j].translation))
    for f in model.frames:
        if f.type in (pinocchio.FrameType.BODY, pinocchio.FrameType.OP_FRAME):
            children[f.parentJoint].append(np.array(f.placement.translation))
    for j in range(model.njoints):
        node = vis[f"{root}/joints/{model.names[j]}"]
        if j > 0:
            # Prismatic (PX, PY, PZ, PrismaticUnaligned), Planar and FreeFlyer joints: a box.
            if model.joints[j].shortname().startswith(("JointModelP", "JointModelFreeFlyer")):
                node["body"].set_object(mg.Box([2.5 * radius] * 3), material)
            else:
                node["body"].set_object(mg.Sphere(radius), material)
        for c, offset in enumerate(children[j]):
            length = float(np.linalg.norm(offset))
            if length < 1e-9:
                continue
            node[f"link_{c}"].set_object(mg.Cylinder(length, 0.4 * radius), material)
            node[f"link_{c}"].set_transform(_cylinder_placement(offset))
    tip = vis[f"{root}/tip"]
    tip.set_object(mg.Sphere(0.8 * radius), mg.MeshLambertMaterial(color=0x404040))
    data = model.createData()
    for t, q in enumerate(qs):
        pinocchio.framesForwardKinematics(model, data, q)
        for j in range(1, model.njoints):
            _set_keyframe(
                animation, vis, f"{root}/joints/{model.names[j]}", t, data.oMi[j].homogeneous
            )
        _set_keyframe(animation, vis, f"{root}/tip", t, data.oMf[frame_id].homogeneous)
    pinocchio.framesForwardKinematics(model, data, qs[0])
    for j in range(1, model.njoints):
        vis[f"{root}/joints/{model.names[j]}"].set_transform(data.oMi[j].homogeneous)
    tip.set_transform(data.oMf[frame_id].homogeneous)


def _cylinder_placement(offset: Array) -> Array:
    """Transform taking MeshCat's cylinder (centred, along y) to the segment 0 -> `offset`."""
    y = offset / np.linalg.norm(offset)
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    transform = np.eye(4)
    transform[:3, :3] = np.column_stack([x, y, z])
    transform[:3, 3] = offset / 2.0
    return transform


def _add_marker(
    vis: Any, animation: Any, root: str, positions: Array, color: int, traces: list[Array]
) -> None:
    """A small colored sphere following `positions`, tying a robot instance to its trace."""
    import meshcat.geometry as mg

    size = max(max(float(np.ptp(p, axis=0).max()) for p in traces), 0.2)
    node = vis[f"{root}/marker"]
    node.set_object(mg.Sphere(0.02 * size), mg.MeshLambertMaterial(color=color))
    for t, position in enumerate(positions):
        transform = np.eye(4)
        transform[:3, 3] = position
        _set_keyframe(animation, vis, f"{root}/marker", t, transform)
    transform = np.eye(4)
    transform[:3, 3] = positions[0]
    node.set_transform(transform)


def _add_trace(vis: Any, path: str, positions: Array, color: int) -> None:
    import meshcat.geometry as mg

    points = mg.PointsGeometry(np.ascontiguousarray(positions.T, dtype=np.float32))
    vis[path].set_object(mg.Line(points, mg.LineBasicMaterial(color=color, linewidth=2.0)))


def _place_camera(vis: Any, model: pinocchio.Model, traces: list[Array]) -> None:
    """Moves the default camera (which orbits the origin) back until the scene fits in view."""
    data = model.createData()
    pinocchio.forwardKinematics(model, data, pinocchio.neutral(model))
    joints = np.array([placement.translation for placement in data.oMi])
    radius = max(float(np.linalg.norm(np.vstack([*traces, joints]), axis=1).max()), 0.3)
    direction = np.array([1.0, 0.6, 0.7]) / np.linalg.norm([1.0, 0.6, 0.7])
    eye = 2.5 * radius * direction
    # The camera node is rotated to z-up; its child's position is in three.js's y-up axes.
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(eye[0]), float(eye[2]), float(-eye[1])]
    )


def _close_visualizer(vis: Any) -> None:
    """Closes the client socket and kills the server subprocess (idempotent).

    meshcat 0.3.2's `Visualizer.close()` calls a `ViewerWindow.close` that does not exist, so
    this stops the pieces directly.
    """
    window = vis.window
    socket = getattr(window, "zmq_socket", None)
    if socket is not None and not socket.closed:
        socket.close(linger=0)
    process = getattr(window, "server_proc", None)
    if process is not None:
        _stop(process)
