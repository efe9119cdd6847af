"""Demonstrations: recorded or synthetic motions, their sets and their file format.

Typical use::

    robot = robots.load("ur5")
    demos = DemoSet.load("demos.npz").check_robot(robot)
    xs = demos[0].states(robot.model)  # (K, nq + nv); v estimated if missing
    demos = generate(problem, starts, w_true, solver=ILQR(max_iter=200), robot="ur5",
                     noise=0.01, rng=rng)
    demos.save("demos.npz")  # atomic; the format of DESIGN.md section 4

:mod:`ioc.demos.base` holds the two classes, :mod:`ioc.demos.io` the file format and
:mod:`ioc.demos.generate` the synthetic demonstrations and :mod:`ioc.demos.importers` the
readers of recorded data sets (PbDlib letters, ds-opt kinesthetic and drawn demonstrations).
"""

from ioc.demos.base import Demonstration, DemoSet
from ioc.demos.generate import generate
from ioc.demos.importers import load_ds_opt, load_pbdlib_letter, shared_data_dir
from ioc.demos.io import FORMAT, VERSION, DemoFileError

__all__ = [
    "FORMAT",
    "VERSION",
    "DemoFileError",
    "DemoSet",
    "Demonstration",
    "generate",
    "load_ds_opt",
    "load_pbdlib_letter",
    "shared_data_dir",
]
