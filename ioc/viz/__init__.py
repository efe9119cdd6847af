"""Optional 3-D viewer: replays trajectories of a robot in MeshCat, live or as a standalone page.

    from ioc.viz import replay
    replay(robot, [result.trajectory, demo], dt=0.05, html="replay.html")

Needs the `viz` extra (`pip install "ioc[viz]"`); meshcat is imported only when `replay` runs, so
importing this package works without it. Nothing else in `ioc` imports `ioc.viz`.
"""

from ioc.viz.meshcat import Replay, replay

__all__ = ["Replay", "replay"]
