"""Demonstrations: recorded or synthetic motions, their sets and their file format.

Typical use::

    robot = robots.load("ur5")
    demos = DemoSet.load("demos.npz").check_robot(robot)
    xs = demos[0].states(robot.model)  # (K, nq + nv); v estimated if missing
    demos.save("demos.npz")  # atomic; the format of DESIGN.md section 4

:mod:`ioc.data.base` holds a demonstration, :mod:`ioc.data.demoset` a set, :mod:`ioc.data.io` the file format and
:mod:`ioc.data.importers` the readers of recorded data sets (PbDlib letters, ds-opt
kinesthetic and drawn demonstrations). Joint recordings of any robot come in through
:mod:`ioc.data.csvfile`, :mod:`ioc.data.hdf5file` and :mod:`ioc.data.rosbag` (imported on
their own: h5py and rosbags are optional), mapped and resampled by :mod:`ioc.data.recording`. Synthetic demonstrations are made by the application,
:mod:`ioc.app.generate`.
"""

from ioc.data.base import Demonstration
from ioc.data.demoset import DemoSet
from ioc.data.importers import load_ds_opt, load_pbdlib_letter, shared_data_dir
from ioc.data.io import FORMAT, VERSION, DemoFileError

__all__ = [
    "FORMAT",
    "VERSION",
    "DemoFileError",
    "DemoSet",
    "Demonstration",
    "load_ds_opt",
    "load_pbdlib_letter",
    "shared_data_dir",
]
