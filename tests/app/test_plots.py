from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import robots
from ioc.align import align_demonstrations
from ioc.app import plots
from ioc.data import Demonstration, DemoSet
from ioc.errors import NonFiniteError, ShapeError
from ioc.learn import DirectLossMinimization
from ioc.types import Trajectory
from tests.align.test_em import make_demos
from tests.learn.arm import SOLVER, W_TRUE, clean_demos, perturbed_weights, template

pytest.importorskip("matplotlib")

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DT = 0.1  # two_link_arm_problem's step


@pytest.fixture(scope="module")
def fit():
    weights_init = perturbed_weights(np.random.default_rng(0))
    return DirectLossMinimization(SOLVER, max_iter=10).fit(
        clean_demos()[:2], template(), weights_init=weights_init
    )


@pytest.fixture(scope="module")
def arm():
    return robots.load("planar_arm", n_links=2)


@pytest.fixture(scope="module")
def aligned():
    demos, _ = make_demos(np.random.default_rng(1), K=3, noise=0.01)
    return align_demonstrations(demos, max_iter=3), demos


def check_png(path):
    """The file is a PNG the size of the figure and the only file in its folder."""
    from matplotlib.image import imread

    data = path.read_bytes()
    assert len(data) > 0 and data.startswith(PNG_SIGNATURE)
    assert imread(path).ndim == 3
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]  # no temp files left


def as_demonstration(name, trajectory):
    K = trajectory.xs.shape[0]
    return Demonstration(
        name, DT * np.arange(K), q=trajectory.xs[:, :2], v=trajectory.xs[:, 2:], u=trajectory.us
    )


def test_import_ioc_does_not_import_matplotlib():
    code = "import sys, ioc, ioc.app.plots; sys.exit('matplotlib' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_learning_curve_has_a_line_per_weight_and_per_true_weight(fit, tmp_path):
    path = tmp_path / "curve.png"
    fig = plots.learning_curve(fit.history, path, true_weights=W_TRUE, names=fit.cost.names)
    check_png(path)
    ax_loss, ax_w = fig.axes
    assert len(ax_loss.lines) == 1
    np.testing.assert_array_equal(ax_loss.lines[0].get_ydata(), [h.loss for h in fit.history])
    assert len(ax_w.lines) == 2 * W_TRUE.size
    assert [t.get_text() for t in ax_w.get_legend().get_texts()] == list(fit.cost.names)

    fig = plots.learning_curve(fit, path)  # a LearnResult, over the previous file
    check_png(path)
    assert len(fig.axes[1].lines) == W_TRUE.size


def test_weights_comparison_has_one_bar_per_weight_in_each_group(fit, tmp_path):
    path = tmp_path / "weights.png"
    fig = plots.weights_comparison(fit, W_TRUE, path)
    check_png(path)
    (ax,) = fig.axes
    learned, true = ax.containers
    assert len(learned) == len(true) == W_TRUE.size
    heights = np.array([bar.get_height() for bar in true])
    np.testing.assert_allclose(heights, W_TRUE / W_TRUE[-1])  # relative to the fixed weight
    assert [t.get_text() for t in ax.get_xticklabels()] == list(fit.cost.names)

    fig = plots.weights_comparison(2 * W_TRUE, W_TRUE, path, fixed=None)
    heights = [bar.get_height() for bar in fig.axes[0].containers[0]]
    np.testing.assert_allclose(heights, W_TRUE / np.linalg.norm(W_TRUE))
    fig = plots.weights_comparison(fit, W_TRUE, path, fixed="q1")
    assert fig.axes[0].containers[1][0].get_height() == pytest.approx(1.0)


def test_demos_vs_plans_in_joint_and_task_space(fit, arm, tmp_path):
    demos = DemoSet(
        [as_demonstration(f"d{i}", t) for i, t in enumerate(clean_demos()[:2])],
        robot="planar_arm",
    )
    path = tmp_path / "plans.png"
    fig = plots.demos_vs_plans(demos, fit.plans, path, robot=arm)
    check_png(path)
    # joints, then the xy projection only: the planar arm never leaves z = 0 (no empty xz panel)
    assert len(fig.axes) == arm.model.nq + 1
    assert fig.axes[-1].get_title() == "tip: xy projection"
    assert all(len(ax.lines) == 2 * len(demos) for ax in fig.axes)
    assert fig.axes[0].get_title() == "joint1" and fig.axes[0].get_ylabel() == "rad"
    tip = fig.axes[-1].lines[0].get_xydata()[-1]  # the demo ends at q = (pi / 2, 0): tip (0, 2)
    np.testing.assert_allclose(tip, [0.0, 2.0], atol=0.05)
    assert fig.axes[0].lines[0].get_xdata()[-1] == pytest.approx(DT * len(clean_demos()[0]))
    demo_line, plan_line = fig.axes[0].lines[0], fig.axes[0].lines[len(demos)]
    assert plan_line.get_linestyle() == "--" and plan_line.get_zorder() > demo_line.get_zorder()
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["d0", "d1", "plan (dashed)"]


def test_demos_vs_plans_keeps_both_projections_of_a_spatial_arm(tmp_path):
    ur5 = robots.load("ur5")
    rng = np.random.default_rng(0)
    moves = []
    for _ in range(2):
        q = ur5.q0 + 0.3 * np.cumsum(rng.standard_normal((6, ur5.nq)), axis=0)
        moves.append(Trajectory(np.hstack((q, 0 * q)), np.zeros((5, ur5.nu))))
    fig = plots.demos_vs_plans(moves, moves, tmp_path / "ur5.png", robot=ur5, dt=0.1)
    titles = [ax.get_title() for ax in fig.axes[-2:]]
    assert titles == [f"{ur5.frame}: xy projection", f"{ur5.frame}: xz projection"]


def test_demos_vs_plans_without_robot_plots_joint_space_per_knot(fit, tmp_path):
    path = tmp_path / "plans.png"
    fig = plots.demos_vs_plans(list(clean_demos()[:2]), fit.plans, path)
    check_png(path)
    assert len(fig.axes) == 2
    assert fig.axes[0].get_xlabel() == "knot"
    assert all(len(ax.lines) == 4 for ax in fig.axes)


def test_alignment_draws_warped_demos_and_one_time_map_per_demo(aligned, tmp_path):
    result, demos = aligned
    path = tmp_path / "alignment.png"
    fig = plots.alignment(result, demos, path)
    check_png(path)
    n = result.intended.shape[1]
    assert len(fig.axes) == n + 2
    assert all(len(ax.lines) == 1 + len(demos) for ax in fig.axes[:n])
    pace = fig.axes[n + 1]  # expected step per phase segment, one staircase per demo
    probabilities = result.noise.step_probabilities
    expected = probabilities @ np.arange(probabilities.shape[-1])
    assert len(pace.patches) == len(demos)
    for patch, values in zip(pace.patches, expected, strict=True):
        np.testing.assert_allclose(patch.get_data().values, values)
    time_map = fig.axes[n]
    assert len(time_map.lines) == len(demos)
    for line, tau in zip(time_map.lines, result.alignments, strict=True):
        np.testing.assert_array_equal(line.get_xdata(), tau)
    warped = fig.axes[0].lines[1].get_xydata()
    np.testing.assert_array_equal(warped[:, 0], result.times[result.alignments[0]])
    title = fig.texts[0].get_text()
    assert "EM iterations" in title and result.status.name.lower() not in title
    assert fig.axes[0].get_xlabel() == "hidden time (samples)"  # array demos carry no times
    fig = plots.alignment(result, demos, path, debias=True, units="m")
    assert fig.axes[0].get_ylabel() == "position (m)"
    np.testing.assert_allclose(
        fig.axes[0].lines[1].get_ydata(), demos[0][:, 0] - result.drift[0][:, 0]
    )


def test_experiment_errors_shows_every_seed_and_the_median_per_noise_level(tmp_path):
    rows = [
        {"learner": name, "noise": noise, "seed": seed,
         "weight_error_percent": 10 * (1 + seed) * (1 + 100 * noise)}
        for name in ("dlm", "max_margin")
        for noise in (0.0, 0.01)
        for seed in (0, 1)
    ]  # fmt: skip
    rows.append({"learner": "dlm", "noise": 0.0, "seed": 2, "weight_error_percent": None})
    path = tmp_path / "errors.png"
    fig = plots.experiment_errors(rows, path)
    check_png(path)
    ax = fig.axes[0]
    assert ax.get_title() and ax.get_yscale() == "log"
    assert len(ax.collections) == 4 and all(len(c.get_offsets()) == 2 for c in ax.collections)
    assert len(ax.lines) == 4  # a median bar per learner and noise level, no lines across levels
    np.testing.assert_allclose(ax.lines[0].get_ydata(), [15.0, 15.0])  # dlm, noise 0: 10 and 20
    np.testing.assert_allclose(ax.lines[2].get_ydata(), [30.0, 30.0])  # dlm, noise 0.01


def test_bad_inputs_raise_clear_errors_and_write_nothing(fit, arm, aligned, tmp_path):
    path = tmp_path / "out.png"
    result, demos = aligned
    cases = [
        (lambda: plots.learning_curve([], path), ValueError, "history is empty"),
        (lambda: plots.learning_curve([1.0], path), TypeError, "expected a LearnIterationInfo"),
        (
            lambda: plots.learning_curve(fit, path, true_weights=[1, 2]),
            ShapeError,
            r"true_weights has shape \(2,\); expected \(5,\)",
        ),
        (
            lambda: plots.learning_curve(fit, path, names=["a"]),
            ShapeError,
            "names has 1 entries; expected n_features = 5",
        ),
        (lambda: plots.learning_curve(fit, tmp_path / "x.pdf"), ValueError, "expected '.png'"),
        (
            lambda: plots.learning_curve(fit, tmp_path / "missing" / "x.png"),
            ValueError,
            "does not exist",
        ),
        (
            lambda: plots.weights_comparison(W_TRUE, W_TRUE[:3], path),
            ShapeError,
            r"true has shape \(3,\); expected \(5,\)",
        ),
        (
            lambda: plots.weights_comparison([np.nan, 1.0], [1.0, 1.0], path),
            NonFiniteError,
            "learned has non-finite",
        ),
        (
            lambda: plots.weights_comparison([1.0, 0.0], [1.0, 1.0], path),
            ValueError,
            "learned has a zero weight",
        ),
        (lambda: plots.weights_comparison(fit, W_TRUE, path, fixed="z"), ValueError, "'z'"),
        (lambda: plots.weights_comparison(fit, W_TRUE, path, fixed=7), ValueError, "out of range"),
        (
            lambda: plots.demos_vs_plans(clean_demos()[:2], fit.plans[:1], path),
            ValueError,
            r"plans has 1 entries; expected one per demonstration \(2\)",
        ),
        (lambda: plots.demos_vs_plans([], [], path), ValueError, "demos is empty"),
        (
            lambda: plots.demos_vs_plans([np.zeros((3, 4))], fit.plans[:1], path),
            TypeError,
            "demos.0. is a ndarray; expected a Demonstration or Trajectory",
        ),
        (
            lambda: plots.demos_vs_plans(
                clean_demos()[:2], fit.plans, path, robot=robots.load("ur5")
            ),
            ShapeError,
            r"demos\[0\] has xs of shape \(36, 4\); expected .* = \(36, 12\)",
        ),
        (
            lambda: plots.demos_vs_plans(clean_demos()[:2], fit.plans, path, robot=arm, frame="x"),
            ValueError,
            "frame 'x' is not a frame of robot 'planar_arm'",
        ),
        (
            lambda: plots.demos_vs_plans(clean_demos()[:2], fit.plans, path, frame="tip"),
            ValueError,
            "without robot",
        ),
        (lambda: plots.alignment(fit, demos, path), TypeError, "expected an AlignResult"),
        (
            lambda: plots.alignment(result, demos[:2], path),
            ValueError,
            "demos has 2 demonstrations; expected the 3",
        ),
        (
            lambda: plots.alignment(result, [d[:, :1] for d in demos], path),
            ShapeError,
            r"demos\[0\] has positions of shape \(\d+, 1\); expected \(N_k, n\) = \(\d+, 2\)",
        ),
        (lambda: plots.experiment_errors([{"noise": 0}], path), ValueError, "lacks the keys"),
    ]
    for call, error, match in cases:
        with pytest.raises(error, match=match):
            call()
    assert list(tmp_path.iterdir()) == []
