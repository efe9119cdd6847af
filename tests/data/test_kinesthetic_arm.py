"""The generalization story: recorded motions planned from held-out starts to held-out ends.

Quick mode (seed 0) is the leave-one-demo-out of ``2D_Lshape`` (3 demos) on the point mass with
15 learner evaluations, each fold's fit from the previous fold's weights. Measured on that run
(RMSE in GUI units x 1000): learned plans 183.3 (190.5 with every fit from [features]),
initial weights 944.7, minimum-jerk line 1055.8, best baseline (nearest demo, anchored) 168.1,
mean anchored 187.5, ProMP 215.0, DMP 227.9; final-point error of the learned plans < 0.01; the
error along the chord (timing) of the learned plans 93.2, of ProMP 121.0. Before the chord
profiles (progress windows, line deviation only): learned 214.3, initial 427.1.
The bounds below keep wide margins; nothing is asserted against the copying baselines, which
win in quick mode (and on most sets: see the story's closing table).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import sys
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from ioc.data.importers import shared_data_dir
from ioc.errors import ValidationError

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "demos" / "kinesthetic_arm_ioc.py"
CONFIG = ROOT / "demos" / "configs" / "kinesthetic_arm.toml"
DATA = shared_data_dir()
needs_data = pytest.mark.skipif(
    DATA is None or not (DATA / "ds_opt_demos").is_dir(),
    reason="shared data folder with ds_opt_demos absent",
)
needs_letters = pytest.mark.skipif(
    DATA is None or not (DATA / "pbdlib_2Dletters").is_dir(),
    reason="shared data folder with pbdlib_2Dletters absent",
)


def _run(story, folder: Path, config: str) -> dict:
    """The story's summary with the configuration ``config`` (TOML text)."""
    path = folder / "config.toml"
    path.write_text(config)
    return story.main(["--config", str(path)])


def _load():
    spec = importlib.util.spec_from_file_location("kinesthetic_arm_ioc", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def story():
    return _load()


@pytest.fixture(scope="module")
def quick(story, tmp_path_factory):
    out = tmp_path_factory.mktemp("kinesthetic_arm")
    summary = story.main(["--quick", "--seed", "0", "--out", str(out)])
    return summary, out


def test_defaults_equal_the_config_file(story):
    with open(CONFIG, "rb") as handle:
        assert tomllib.load(handle) == story.DEFAULTS
    assert story.load_config(CONFIG) == story.load_config(None)
    assert story.load_config(CONFIG, quick=True)["tasks"] == ["2D_Lshape"]


def test_unknown_config_keys_are_errors(story, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[placement_3d]\nscal = 0.5\n")
    with pytest.raises(ValidationError, match="unknown key 'scal'; allowed keys: center"):
        story.load_config(path)
    path.write_text('protocols = ["demo", "tasks"]\n')
    with pytest.raises(ValidationError, match="protocols must be"):
        story.load_config(path)
    path.write_text('tasks = ["3D_kitchen"]\n')
    with pytest.raises(ValidationError, match="unknown task '3D_kitchen'"):
        story.load_config(path)


def test_config_values_of_the_wrong_type_are_errors(story, tmp_path):
    path = tmp_path / "bad.toml"
    for text, message in (
        ('oracle = "yes"\n', "key 'oracle' must be bool .*got 'yes'"),
        ("[geometry]\nvia_even = 2.5\n", r"\[geometry\]: key 'via_even' must be int .*got 2.5"),
        ("dt = true\n", "key 'dt' must be float .*got True"),
        ('tasks = "3D_sink"\n', "key 'tasks' must be list"),
        ("task_shrink = [0.5, 1.5]\n", "task_shrink must be numbers in .0, 1."),
        ("task_shrink = []\n", "task_shrink must be"),
        ("task_stop = [2, -1]\n", "task_stop must be integers >= 0"),
        ("task_stop = [2.5]\n", "task_stop must be integers"),
    ):
        path.write_text(text)
        with pytest.raises(ValidationError, match=message):
            story.load_config(path)
    path.write_text("dt = 1\n[geometry]\nvia_even = 3\n")
    config = story.load_config(path)
    assert config["dt"] == 1.0 and isinstance(config["dt"], float)
    assert config["geometry"]["via_even"] == 3
    path.write_text("task_shrink = [0, 1]\ntask_stop = [3, 0]\n")
    config = story.load_config(path)
    assert config["task_shrink"] == [0.0, 1.0]  # floats, like the rest
    assert story.transfers(config) == [(0.0, 3), (0.0, 0), (1.0, 3), (1.0, 0)]


def test_a_recording_gap_is_bridged_at_the_recorded_speed(story):
    dt, speed = 0.01, 0.2
    t = np.arange(0.0, 1.0, dt)
    p = np.column_stack((speed * t, np.zeros_like(t)))
    v = np.tile([speed, 0.0], (t.size, 1))
    jumped = np.vstack((p[:50], p[50:] + [0.1, 0.0]))  # 10 cm lost: 0.5 s at 0.2 m/s
    closed = story.close_gap(jumped, v, dt, 8.0)
    assert closed.shape[0] == t.size + 50  # 51 steps of 0.01 s replace the jump of 10.2 cm
    steps = np.diff(closed, axis=0)
    np.testing.assert_allclose(steps, np.tile([speed * dt, 0.0], (len(steps), 1)), atol=1e-12)
    assert story.close_gap(p, v, dt, 8.0) is p  # no gap: unchanged
    assert story.close_gap(jumped, v, dt, 0.0) is jumped  # factor 0 keeps the jump


def test_via_regions_and_approach_come_from_where_the_demos_agree(story):
    config = story.load_config(None)
    T, via, goal = 50, np.array([0.3, 0.0, 0.2]), np.array([0.3, 0.3, 0.0])
    s = np.linspace(0.0, 1.0, T + 1)[:, None]
    paths = []
    for start in ([0.0, -0.2, 0.2], [0.1, -0.3, 0.1], [-0.1, -0.25, 0.3], [0.05, -0.1, 0.25]):
        first = np.asarray(start) + np.clip(2 * s, 0, 1) * (via - np.asarray(start))
        paths.append(np.where(s <= 0.5, first, via + np.clip(2 * s - 1, 0, 1) * (goal - via)))
    geometry = story.estimate_geometry(paths, 3, config)
    assert len(geometry.vias) == 1
    center, (begin, end) = geometry.vias[0]
    np.testing.assert_allclose(center, via, atol=0.02)
    assert begin < 0.5 < end
    np.testing.assert_allclose(geometry.approach, (goal - via) / np.linalg.norm(goal - via))


def test_even_via_regions_lie_along_the_demos(story):
    config = story.load_config(None)
    config["geometry"]["via_even"] = 4
    T, goal = 50, np.array([0.5, 0.0, 0.0])
    s = np.linspace(0.0, 1.0, T + 1)[:, None]
    paths = [s * goal + [0.0, dy, 0.0] for dy in (-0.01, 0.0, 0.01)]
    vias = story.estimate_geometry(paths, 3, config).vias
    assert len(vias) == 4
    for k, (center, (begin, end)) in enumerate(vias, start=1):
        np.testing.assert_allclose(center, k / 5 * goal, atol=1e-9)  # on the mean path, evenly
        np.testing.assert_allclose((begin + end) / 2, k / 5, atol=0.01)


def test_demo_timing_is_the_demos_mean_progress(story):
    config = story.load_config(None)
    T, goal = 40, np.array([0.4, 0.2, 0.0])
    s = np.linspace(0.0, 1.0, T + 1)
    late = np.clip((s - 0.3) / 0.7, 0.0, 1.0) ** 2  # a slow start
    paths = [start + late[:, None] * (goal - start) + np.outer(np.sin(np.pi * s), [0, 0, 0.05])
             for start in (np.zeros(3), np.array([0.05, -0.1, 0.0]))]  # fmt: skip
    assert story.estimate_geometry(paths, 3, config).timing is None  # the default: min-jerk
    config["geometry"]["demo_timing"] = True
    geometry = story.estimate_geometry(paths, 3, config)
    np.testing.assert_allclose(geometry.timing, late, atol=1e-12)  # lift is across the chord
    bod = story.body(3, 0.1, arm=False)
    cost = story.cost_for(bod, np.zeros(3), goal, geometry, config["features"])
    progress = [f for f in cost.features.features if f.name.startswith("progress")]
    assert len(progress) == 3
    for feature in progress:
        np.testing.assert_array_equal(feature.timing, geometry.timing)


def test_demo_timing_in_the_leave_one_task_out_is_the_other_tasks_mean_progress(story):
    config = story.load_config(None)
    s = np.linspace(0.0, 1.0, 31)
    early, late = np.sqrt(s), s**2
    ends = ((np.zeros(3), np.array([0.3, 0.1, 0.0])), (np.array([0.1, 0.0, 0.2]), -np.ones(3)))
    paths = [a + p[:, None] * (b - a) for p, (a, b) in zip((early, late), ends, strict=True)]
    for dim in (2, 3):
        assert story.general_geometry(dim, config, paths).timing is None  # the default: min-jerk
    config["geometry"]["demo_timing"] = True
    for dim in (2, 3):
        geometry = story.general_geometry(dim, config, paths)
        np.testing.assert_allclose(geometry.timing, (early + late) / 2, atol=1e-12)
        assert geometry.bumps == 0  # still no chord profiles
    assert story.general_geometry(3, config).timing is None  # no paths: min-jerk


@needs_letters
def test_the_letters_are_a_development_set(story, tmp_path):
    path = tmp_path / "letters.toml"
    path.write_text('tasks = ["letter_C", "letter_M"]\n')
    assert story.load_config(path)["tasks"] == ["letter_C", "letter_M"]
    path.write_text('tasks = ["letter_Z"]\n')
    with pytest.raises(ValidationError, match="unknown task 'letter_Z'.* letter_A .. letter_M"):
        story.load_config(path)
    task = story.prepare(story._task_file(DATA, "letter_C"), story.load_config(None))
    assert task.name == "letter_C" and task.dim == 2 and len(task.paths) == 14
    assert all(p.shape == (200, 3) and np.all(p[:, 2] == 0.0) for p in task.paths)
    np.testing.assert_allclose(task.durations, 1.99)  # 200 samples at 0.01 s


def test_each_demonstration_gets_the_features_of_its_own_ends(story):
    config = story.load_config(None)
    bod = story.body(2, config["dt"])
    geometry = story.Geometry(np.array([1.0, 0.0, 0.0]))
    a = np.column_stack((np.linspace(0, 0.2, 11), np.zeros(11), np.zeros(11)))
    b = np.column_stack((np.zeros(11), np.linspace(0, -0.3, 11), np.zeros(11)))
    demos = [bod.trajectory(a), bod.trajectory(b)]
    template = story.template(bod, geometry, config["features"], demos[0])
    for demo, path in zip(demos, (a, b), strict=True):
        problem = template.for_demonstration(demo)
        goal = problem.cost.features.features[problem.cost.names.index("goal")]
        np.testing.assert_allclose(goal.target, path[-1])
        np.testing.assert_array_equal(problem.x0, demo.xs[0])
        assert problem.cost.names == template.cost.names


@needs_data
def test_quick_story_learns_and_reports_every_method(quick, story):
    summary, _ = quick
    assert not summary["skipped"] and list(summary["protocols"]["demo"]) == ["2D_Lshape"]
    m = summary["protocols"]["demo"]["2D_Lshape"]
    assert len(m["held_out"]) == 3 and set(m["rmse"]) == set(story.METHODS)
    assert all(math.isfinite(v) and v > 0 for v in m["rmse"].values())
    assert m["plans_converged"] == m["plans"] == 3
    assert all(math.isfinite(w) and w >= 0 for f in m["fits"] for w in f["weights"].values())
    # Recorded paths without torques: the starts are exact, not refined (see run_fold).
    assert all("starts taken as exact" in f["message"] for f in m["fits"])
    for f in m["fits"]:  # each fit says why it stopped, in numbers
        assert f["why"].startswith(("converged", "max_iter")) and "last change in loss" in f["why"]
        # measured: misses 0.079-0.14 against spreads 0.066-0.12 (the plans miss their own
        # training demos by more than the demos' spread about their mean)
        assert 0 < f["train_miss"] < 1.0 and 0 < f["train_spread"] < 1.0
    assert m["rmse"]["learned"] < 0.8 * m["rmse"]["initial"]  # learning helps
    assert m["rmse"]["learned"] < 0.5 * m["rmse"]["line"]
    assert m["final"]["learned"] < 0.02  # GUI units: the plans end at the given goal
    bars = summary["bars"]["demo"]
    assert bars["sets"] == 1 and bars["median_gain_over_initial"] > 0.2


@needs_data
def test_quick_story_writes_its_metrics(quick):
    summary, out = quick
    written = json.loads((out / "metrics.json").read_text())
    assert (
        written["protocols"]["demo"]["2D_Lshape"]["rmse"]
        == (summary["protocols"]["demo"]["2D_Lshape"]["rmse"])
    )
    assert written["config"]["dt"] == 0.1 and written["seed"] == 0
    partial = json.loads((out / "partial.json").read_text())  # what an interrupted run keeps
    assert partial["protocols"]["demo"] == written["protocols"]["demo"]


@needs_data
@pytest.mark.slow
def test_the_arm_plans_a_held_out_3d_task(story, tmp_path):
    # same_motion = 0: the two via-point sets record one motion, yet one trains the other
    summary = _run(
        story, tmp_path,
        'tasks = ["3D_viapoint_1", "3D_viapoint_2"]\narm = true\nfolds = 1\nmax_train = 3\n'
        "task_demos = 2\nsame_motion = 0\n[learner]\nmax_iter = 4\n",
    )  # fmt: skip
    for protocol in ("demo", "task"):
        m = summary["protocols"][protocol]["3D_viapoint_1"]
        assert all(math.isfinite(v) for v in m["rmse"].values())
        assert m["rmse"]["learned"] < m["rmse"]["initial"]  # learning helps, on a new task too
        assert m["final"]["learned"] < 0.01  # m: the plans end at the given goal
    # On a held-out demo the learned plans beat the straight line (on every set of the full
    # run); on a held-out task they need not: in the full run the line wins on 3D_sink, and
    # here (4 learner iterations, 2 demos per training task) 116 mm against 126 mm.
    m = summary["protocols"]["demo"]["3D_viapoint_1"]
    assert m["rmse"]["learned"] < m["rmse"]["line"]


@needs_letters
@pytest.mark.slow
def test_the_ceilings_fit_the_held_out_demos(story, tmp_path):
    summary = _run(
        story, tmp_path,
        'tasks = ["letter_I"]\nprotocols = ["demo"]\nfolds = 2\noracle = true\njoint = true\n'
        "[learner]\nmax_iter = 15\ntol = 1e-6\n",
    )  # fmt: skip
    m = summary["protocols"]["demo"]["letter_I"]
    # measured: oracle 1037, joint 1372, learned 1511, best baseline (mean similar) 1535 (x 1000)
    assert m["rmse"][story.ORACLE] < 0.9 * m["rmse"][story.JOINT]  # fitted where it is scored
    assert m["rmse"][story.JOINT] < 0.95 * m["rmse"]["learned"]  # ... with the training demos
    assert m["best_baseline"] in story.BASELINES and len(m["rmse_per_demo"]["oracle"]) == 2


def test_story_skips_without_data(story, monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("IOC_SHARED_DATA", str(tmp_path / "absent"))
    assert story.main(["--quick"]) == {"skipped": True}
    assert "skipped" in capsys.readouterr().out


def test_tasks_recording_one_motion_are_recognised(story, rng):
    phase = np.linspace(0.0, 1.0, 41)[:, None]

    def task(name, direction, n):
        paths = tuple(
            phase * np.asarray(direction) + 0.01 * rng.standard_normal((41, 3)) for _ in range(n)
        )
        return story.Task(name, 3, paths, np.full(n, 4.0), 1.0, tuple(map(str, range(n))))

    a, b = task("a", [0.5, 0.0, 0.0], 4), task("b", [0.5, 0.0, 0.0], 3)
    c = task("c", [0.0, 0.5, 0.0], 3)  # same start, another goal
    assert story.same_motion(a, b, 2.0) and story.same_motion(b, a, 2.0)
    assert not story.same_motion(a, c, 2.0)
    assert not story.same_motion(a, b, 0.0)  # 0: never


def test_the_regularised_weights_end_at_the_fit_and_at_the_initial_weights(story, rng):
    initial, fitted = rng.uniform(0.01, 10.0, 6), rng.uniform(0.01, 10.0, 6)
    np.testing.assert_array_equal(story.shrunk(initial, fitted, 1.0), fitted)  # exactly
    np.testing.assert_array_equal(story.shrunk(initial, fitted, 0.0), initial)
    half = story.shrunk(initial, fitted, 0.5)
    np.testing.assert_allclose(np.log(half), (np.log(initial) + np.log(fitted)) / 2)
    history = [SimpleNamespace(weights=initial * (k + 1)) for k in range(4)]  # start + 3 steps
    fit = SimpleNamespace(weights=fitted, history=history)
    np.testing.assert_array_equal(story.regularised(fit, initial, (1.0, 0)), fitted)  # all
    np.testing.assert_array_equal(story.regularised(fit, initial, (1.0, 2)), 3 * initial)
    np.testing.assert_array_equal(story.regularised(fit, initial, (1.0, 9)), 4 * initial)  # last
    np.testing.assert_array_equal(story.regularised(fit, initial, (0.0, 2)), initial)


def test_inner_folds_hold_out_each_training_task_with_its_same_motion_ones(story, rng):
    phase = np.linspace(0.0, 1.0, 41)[:, None]

    def task(name, direction):
        paths = tuple(phase * np.asarray(direction) + 0.01 * rng.standard_normal((41, 3))
                      for _ in range(3))  # fmt: skip
        return story.Task(name, 3, paths, np.full(3, 4.0), 1.0, ("0", "1", "2"))

    a, b = task("a", [0.5, 0.0, 0.0]), task("b", [0.5, 0.0, 0.0])  # one motion
    c, d = task("c", [0.0, 0.5, 0.0]), task("d", [0.0, 0.0, 0.5])
    folds = story.inner_folds([a, b, c, d], 2.0)
    folds = {held.name: [t.name for t in train] for held, train in folds}
    assert folds == {"a": ["c", "d"], "b": ["c", "d"], "c": ["a", "b", "d"], "d": ["a", "b", "c"]}
    # two tasks of one motion have no inner fold: nothing is left to learn from
    assert story.inner_folds([a, b], 2.0) == []


@needs_data
@pytest.mark.slow
def test_the_regulariser_is_chosen_without_the_held_out_task(story):
    config = story.load_config(None)
    config.update(task_demos=2, learner={"max_iter": 3, "tol": 1e-4})
    config.update(task_shrink=[0.0, 1.0], task_stop=[1, 0])
    tasks = [story.prepare(story._task_file(DATA, n), config) for n in story.TASKS_2D[:3]]
    held, others = tasks[0], tasks[1:]
    result = story.leave_one_task_out(held, others, config, 0)["metrics"]
    transfer = result["transfer"]
    assert set(transfer["inner"]) == {o.name for o in others}  # the inner folds: training tasks
    assert (transfer["shrink"], transfer["stop"]) in story.transfers(config)
    # The held-out demos' interior scrambled (their ends kept): the same choice, the same fit.
    scrambled = tuple(np.vstack((p[:1], p[-2:0:-1], p[-1:])) for p in held.paths)  # reversed
    blind = dataclasses.replace(held, paths=scrambled)
    other = story.leave_one_task_out(blind, others, config, 0)["metrics"]
    assert other["transfer"] == transfer
    assert other["fits"][0]["weights"] == result["fits"][0]["weights"]
    assert other["rmse"]["learned"] != result["rmse"]["learned"]  # scored on what was scrambled
    # One candidate: no inner fold. (1, 0) is the fit as it is, (0, 0) the initial weights.
    for candidate, same in (((1.0, 0), "fitted"), ((0.0, 0), "initial")):
        config.update(task_shrink=[candidate[0]], task_stop=[candidate[1]])
        m = story.leave_one_task_out(held, others, config, 0)["metrics"]
        assert m["transfer"]["inner"] == {}
        assert m["rmse_per_demo"]["learned"] == m["rmse_per_demo"][same]
        assert m["fits"][0]["weights"] == result["fits"][0]["weights"]
