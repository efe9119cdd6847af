"""A URDF robot in a configuration (``robot = { urdf = ... }``) and on the command line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import robots
from ioc.app import config
from ioc.app.cli import main
from ioc.app.specs import ProblemSpec
from ioc.data import DemoSet
from tests.data.arm3 import CONFIG
from tests.data.arm3 import write_config as write

ARM3 = Path(__file__).parent.parent / "data" / "arm3.urdf"


def test_urdf_paths_are_relative_to_the_config_file(tmp_path, monkeypatch):
    path = write(tmp_path)
    monkeypatch.chdir(tmp_path / "models")  # elsewhere: the path must not depend on the cwd
    cfg = config.load(path)
    expected = robots.from_urdf(ARM3, locked_joints=["finger_joint"])
    assert cfg.robot.name == expected.name and cfg.robot.frame == "tool0"
    assert Path(cfg.raw["robot"]["urdf"]).is_absolute()
    # the raw table builds the same problem anywhere (workers of a parallel fit, experiments)
    problem = ProblemSpec.from_config(cfg.raw).build()
    result = cfg.solver.solve(cfg.problem)
    np.testing.assert_allclose(cfg.solver.solve(problem).xs, result.xs, atol=1e-12)
    assert result.success


CASES = [
    ('"../models/arm3.urdf"', '"../models/none.urdf"', r"robot: URDF file '.*none.urdf' does not"),
    ('frame = "tool0"', 'frame = "hand"', "robot: robot 'urdf:arm3@.*' has no frame 'hand'"),
    ('"finger_joint"]', '"wrist"]', "robot: .*locked joint 'wrist' is not a joint"),
    ("locked_joints =", "colour = 3, locked_joints =", "unknown key 'colour' in the robot table"),
    ("locked_joints =", "package_dirs = 3, locked_joints =",
     "robot package_dirs: expected a list of strings; got 3"),
    ("dt = 0.05", "robot_options = { n_links = 2 }\ndt = 0.05",
     "robot_options apply to registry robots"),
]  # fmt: skip


@pytest.mark.parametrize("old, new, message", CASES)
def test_bad_robot_tables_give_one_line(tmp_path, capsys, old, new, message):
    assert old in CONFIG
    path = write(tmp_path, CONFIG.replace(old, new, 1))
    with pytest.raises(config.ConfigError, match=message):
        config.load(path)
    assert main(["solve", str(path), "--out", str(tmp_path / "plan.npz")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ioc: error: ") and err.count("\n") == 1


def test_a_urdf_file_given_as_a_name_is_explained(tmp_path):
    text = CONFIG.replace(CONFIG.splitlines()[1], 'robot = "arm3.urdf"')
    with pytest.raises(config.ConfigError, match='write robot = { urdf = "arm3.urdf" }'):
        config.load(write(tmp_path, text))


def test_solve_and_align_with_the_urdf_robot(tmp_path, capsys):
    path = write(tmp_path)
    plan = tmp_path / "plan.npz"
    assert main(["solve", str(path), "--out", str(plan), "--quiet"]) == 0
    demos = DemoSet.load(plan)
    assert demos.robot.startswith("urdf:arm3@")
    # --robot PATH.urdf where a name goes; another lock of the joints is another robot
    out = tmp_path / "intended.npz"
    status = main(["align", "--demos", str(plan), "--robot", str(ARM3), "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2 and "the demonstrations are for robot 'urdf:arm3@" in err
    assert "the same URDF robot with other joints" in err


def test_view_a_urdf_demo_set(tmp_path, capsys):
    pytest.importorskip("meshcat")
    plan = tmp_path / "plan.npz"
    assert main(["solve", str(write(tmp_path)), "--out", str(plan), "--quiet"]) == 0
    status = main(["view", str(plan), "--html", str(tmp_path / "r.html"), "--quiet"])
    assert status == 2 and "pass --robot PATH.urdf" in capsys.readouterr().err
    status = main(["view", str(plan), "--html", str(tmp_path / "r.html"), "--robot", str(ARM3),
                   "--robot-option", 'locked_joints=["finger_joint"]', "--quiet"])  # fmt: skip
    assert status == 0 and (tmp_path / "r.html").stat().st_size > 1000
