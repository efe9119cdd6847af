"""The ``ioc`` command line (DESIGN.md section 4).

    ioc solve CONFIG --out traj.npz
    ioc generate CONFIG --starts N --noise SIGMA --seed S --out demos.npz
    ioc fit CONFIG --demos demos.npz [--method NAME] [--option KEY=VALUE] --out fit.json
    ioc align --demos demos.npz --robot NAME|PATH.urdf --out intended.npz
    ioc convert pbdlib|ds_opt|csv|hdf5|rosbag FILE... [--robot NAME|PATH.urdf] --out demos.npz
    ioc view FILE... [--html out.html] [--robot PATH.urdf]
    ioc experiment CONFIG [--out FOLDER]
    ioc demo [--out FOLDER]

Exit statuses: 0 on success; 1 when a fit ran but its result is not to be trusted (a non-finite
loss or weight: ``fit.json`` is written with status ``numerical_error``); 2 with a one-line
``ioc: error: ...`` on bad input or a fault (a missing or unwritable file, an unknown robot,
feature, method or config key, a demo file of another robot, a lost worker), checked before any
computation where it can be; 130 on Ctrl-C (``ioc: interrupted; checkpoint kept in DIR`` or
``nothing written``).
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
import time
from pathlib import Path

from ioc.app import outcome, paths
from ioc.app.arguments import robot_argument, robot_arguments
from ioc.app.executors import executor
from ioc.app.outcome import CLIError, one_line
from ioc.app.progress import iterations
from ioc.files import write_json

# numpy and the rest of the library are imported by the commands that need them, so that
# `ioc --help` and argument errors answer without loading numpy, Pinocchio, numba or SciPy.

EXAMPLES = {
    "solve": "example: ioc solve demos/configs/arm_fit.toml --out plan.npz",
    "generate": "example: ioc generate demos/configs/arm_fit.toml --starts 4 --noise 0.01 "
    "--seed 0 --out demos.npz",
    "fit": "example: ioc fit demos/configs/arm_fit.toml --demos demos.npz --method dlm "
    "--out fit.json",
    "align": "example: ioc align demos/configs/align_letters.toml --demos C.npz --out "
    "intended.npz --plot alignment.png",
    "convert": "examples: ioc convert pbdlib ../shared/data/pbdlib_2Dletters/C.mat --out C.npz; "
    "ioc convert rosbag run.mcap --robot fit.toml --split-gap 1.0 --dt 0.05 --out demos.npz",
    "view": "example: ioc view demos.npz intended.npz --html replay.html",
    "experiment": "example: ioc experiment demos/configs/compare_learners.toml --out results",
    "demo": "example: ioc demo --out ioc-demo",
}


def main(argv: list[str] | None = None) -> int:
    """Runs the command line; returns the exit status (:mod:`ioc.app.outcome`)."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.error(f"a command is required, one of: {', '.join(EXAMPLES)}")
    return outcome.run(args.run, args)


def _parser() -> argparse.ArgumentParser:
    parser = outcome.Parser(prog="ioc", description="Inverse optimal control on Pinocchio.")
    sub = parser.add_subparsers(dest="command")

    def command(name, help_, run):
        p = sub.add_parser(name, help=help_, description=help_, epilog=EXAMPLES[name])
        p.add_argument("--quiet", action="store_true", help="print nothing but errors")
        p.add_argument("--verbose", action="store_true", help="print per-iteration progress")
        p.set_defaults(run=run)
        return p

    p = command("solve", "Plan with the config's weights and write a one-demo set.", _solve)
    p.add_argument("config")
    p.add_argument("--out", required=True, help="output .npz demo set")

    p = command("generate", "Synthetic demonstrations from the config's (true) weights.", _generate)
    p.add_argument("config")
    p.add_argument("--starts", type=int, default=4, help="number of demonstrations")
    p.add_argument(
        "--spread", type=float, default=0.3, help="std of the start configurations (rad)"
    )
    p.add_argument("--noise", type=float, default=0.0, help="std of the noise on states, controls")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output .npz demo set")

    p = command("fit", "Learn the cost weights from demonstrations.", _fit)
    p.add_argument("config")
    p.add_argument("--demos", required=True, help="input .npz demo set")
    p.add_argument(
        "--method", type=_method, metavar="NAME",
        help="overrides [learner] method: a name of ioc.learn.registry (dlm, max_margin, ...)",
    )  # fmt: skip
    p.add_argument(
        "--option", action="append", default=[], metavar="KEY=VALUE",
        help="an option of the chosen learner (repeatable; an error if it does not apply)",
    )  # fmt: skip
    p.add_argument("--out", required=True, help="output fit.json")
    p.add_argument(
        "--checkpoint", metavar="DIR", help="write a checkpoint to DIR after every inner batch"
    )
    p.add_argument(
        "--resume", action="store_true", help="continue the checkpoint in --checkpoint DIR"
    )
    p.add_argument("--plot", metavar="PNG", help="write the learning curve (needs matplotlib)")
    _parallel_options(p)

    p = command("align", "Infer the intended trajectory of several demonstrations.", _align)
    p.add_argument("config", nargs="?", help="optional TOML with robot and an [align] table")
    p.add_argument("--demos", required=True, help="input .npz demo set (two or more demos)")
    p.add_argument(
        "--robot", help="registry name or PATH.urdf the demos must come from (or the config's)"
    )
    robot_arguments(p)
    p.add_argument("--max-iter", type=int, help="EM iterations (default the config's or 30)")
    p.add_argument("--plot", metavar="PNG", help="plot the alignment (needs matplotlib)")
    p.add_argument(
        "--out",
        required=True,
        help="output .npz with the demo 'intended'; time indices, drifts and the objective "
        "history go to the same name with .json",
    )

    p = command("convert", "Convert recorded demonstrations into an .npz demo set.", _convert)
    from ioc.app.convert import add_arguments  # argparse only: cheap

    add_arguments(p, robot_options=robot_arguments)

    p = command(
        "view", "Replay demo sets in MeshCat, live or as a self-contained HTML file.", _view
    )
    p.add_argument("files", nargs="+", help=".npz demo sets of one robot")
    p.add_argument("--html", help="write a standalone animated HTML file instead of serving")
    p.add_argument("--robot", help="PATH.urdf of the robot of URDF demo sets (else the sets')")
    robot_arguments(p)

    p = command("experiment", "Run a learners x noise x seeds grid: JSON, CSV, plots.", _experiment)
    p.add_argument("config")
    p.add_argument("--out", help="results folder; the config's [output] folder by default")
    p.add_argument(
        "--resume", action="store_true", help="skip the cells the results folder already holds"
    )
    _parallel_options(p)

    p = command("demo", "The quickstart: generate noisy demos, learn, report.", _demo)
    p.add_argument("--out", default="ioc-demo", help="output folder (plot, replay, fit.json)")
    p.add_argument("--seed", type=int, default=0)
    return parser


def _method(name: str) -> str:
    """A ``--method`` value, checked against the learners when given (not to build the help)."""
    from ioc.learn import registry

    if name not in registry.names():
        raise argparse.ArgumentTypeError(
            f"invalid choice: {name!r} (choose from {', '.join(map(repr, registry.names()))})"
        )
    return name


def _parallel_options(p: argparse.ArgumentParser) -> None:
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--workers", type=int, metavar="N", help="run the inner solves on N local processes"
    )
    group.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run them on a Dask cluster (e.g. tcp://10.0.0.1:8786; needs the dist extra)",
    )


def _executor(args):
    """The executor of --workers / --scheduler (:mod:`ioc.app.executors`); None for serial."""
    return executor(args.workers, args.scheduler)


def _say(args, *lines):
    if not args.quiet:
        for line in lines:
            print(line)


def _solve(args, outputs) -> None:
    paths.check_input(args.config, "config")
    paths.check_output(args.out, "--out")
    paths.check_distinct({"config": args.config, "--out": args.out})
    import numpy as np

    from ioc.app import config as config_module
    from ioc.app.generate import generate

    cfg = config_module.load(args.config)
    result = cfg.solver.solve(cfg.problem)
    _say(args, f"{result!r}: {result.message}")
    if not np.all(np.isfinite(result.xs)):
        raise CLIError(f"the solve failed: {result.message}")
    starts = result.xs[:1]
    demos = generate(cfg.problem, starts, cfg.weights, solver=cfg.solver, robot=cfg.robot.name)
    demos.save(args.out)
    outputs.wrote(args.out)
    _say(args, f"wrote {args.out}")


MAX_STARTS = 100_000
"""Most demonstrations ``ioc generate`` makes at once."""


def _generate(args, outputs) -> None:
    import math

    if not 1 <= args.starts <= MAX_STARTS:
        raise CLIError(f"--starts must be from 1 to {MAX_STARTS}; got {args.starts}")
    for name in ("spread", "noise"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value >= 0):
            raise CLIError(f"--{name} must be a finite number >= 0; got {value}")
    paths.check_input(args.config, "config")
    paths.check_output(args.out, "--out")
    paths.check_distinct({"config": args.config, "--out": args.out})
    import numpy as np

    from ioc.app import config as config_module
    from ioc.app.generate import generate, random_starts

    cfg = config_module.load(args.config)
    rng = np.random.default_rng(args.seed)
    starts = random_starts(cfg.problem, args.starts, args.spread, rng)
    demos = generate(
        cfg.problem, starts, cfg.weights, solver=cfg.solver, robot=cfg.robot.name,
        noise=args.noise, rng=rng,
    )  # fmt: skip
    demos.save(args.out)
    outputs.wrote(args.out)
    _say(args, f"wrote {len(demos)} demonstrations to {args.out}")


def _learner(cfg, method: str | None, options: dict, verbose: bool):
    """The learner of the config (or ``--method``); options of ``[learner]`` that do not apply
    to it are ignored with one warning line each.
    """
    import warnings

    from ioc.app import config as config_module

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        name, learner = config_module.build_learner(cfg, method, options, verbose=2 * verbose)
    for warning in caught:
        print(f"ioc: warning: {warning.message}", file=sys.stderr)
    return name, learner


def _progress(args, description: str, figure: str):
    """``with`` the callback that shows a learner's or EM's iterations (None: quiet, verbose)."""
    return iterations(description, figure, enabled=not (args.quiet or args.verbose))


def _fit(args, outputs) -> int:
    paths.check_input(args.config, "config")
    paths.check_input(args.demos, "--demos")
    paths.check_output(args.out, "--out")
    if args.plot is not None:
        paths.check_output(args.plot, "--plot", suffix=".png")
    if args.resume and args.checkpoint is None:
        raise CLIError("--resume needs --checkpoint DIR")
    if args.checkpoint is not None:
        paths.check_checkpoint(args.checkpoint, _MANIFEST, resume=args.resume, what="--checkpoint")
        outputs.checkpoint = (args.checkpoint, _MANIFEST)
    paths.check_distinct({"config": args.config, "--demos": args.demos, "--out": args.out,
                          "--plot": args.plot, "--checkpoint": args.checkpoint})  # fmt: skip
    options = dict(_option(o, "--option") for o in args.option)
    import numpy as np

    from ioc.app import config as config_module
    from ioc.app.specs import ProblemSpec
    from ioc.data import DemoSet
    from ioc.learn import Runner
    from ioc.status import Status

    cfg = config_module.load(args.config)
    demos = DemoSet.load(args.demos).check_robot(cfg.robot)
    dt = cfg.problem.dynamics.dt
    if demos.dt is not None and not np.isclose(demos.dt, dt):
        demos = DemoSet([d.resample(dt, cfg.robot.model) for d in demos], robot=demos.robot)
    name, learner = _learner(cfg, args.method, options, args.verbose)
    start = time.perf_counter()
    with _executor(args) as pool, _progress(args, "fit", "loss") as callback:
        template = cfg.problem if pool is None else ProblemSpec.from_config(cfg.raw)
        runner = Runner(pool, args.checkpoint, resume=args.resume)
        fit = learner.fit(demos, template, callback=callback, runner=runner)
    report = fit.to_dict()
    report["method"] = name
    report["timing"]["wall"] = time.perf_counter() - start
    write_json(args.out, report)
    outputs.wrote(args.out)
    _say(args, f"{fit!r}", f"wrote {args.out}")
    if args.plot:
        _learning_curve(args, fit)
        outputs.wrote(args.plot)
    if fit.status is Status.NUMERICAL_ERROR:
        print(f"ioc: error: the fit is not to be trusted: {one_line(fit.message)}; "
              f"{args.out} has status numerical_error", file=sys.stderr)  # fmt: skip
        return 1
    return 0


_MANIFEST = "manifest.json"
"""The file that marks a fit checkpoint (``ioc.checkpoint.MANIFEST``, not imported for it)."""


def _learning_curve(args, fit) -> None:
    from ioc.app import plots

    if fit.weights is None:
        raise CLIError(f"--plot: {fit.method} learns a policy; it has no learning curve")
    try:
        plots.learning_curve(fit, args.plot)
    except ImportError as error:
        raise CLIError(str(error)) from None
    _say(args, f"wrote {args.plot}")


def _align(args, outputs) -> None:
    sidecar = str(Path(args.out).with_suffix(".json"))
    if args.config is not None:
        paths.check_input(args.config, "config")
    paths.check_input(args.demos, "--demos")
    paths.check_output(args.out, "--out")
    if sidecar == args.out:
        raise CLIError(
            f"--out {args.out}: the result is an .npz demo set and its time indices go to the "
            f"same name with .json; name it {Path(args.out).with_suffix('.npz')}"
        )
    if args.plot is not None:
        paths.check_output(args.plot, "--plot", suffix=".png")
    paths.check_distinct({"config": args.config, "--demos": args.demos, "--out": args.out,
                          "--out's .json": sidecar, "--plot": args.plot})  # fmt: skip
    if args.max_iter is not None and args.max_iter < 0:
        raise CLIError(f"--max-iter must be >= 0; got {args.max_iter}")
    from ioc.align import align_demonstrations
    from ioc.app import config as config_module
    from ioc.data import Demonstration, DemoSet

    spec = {"robot": None, "robot_options": {}, "options": {}, "dynamics": False}
    if args.config is not None:
        spec = config_module.load_align(args.config)
    if args.robot is not None and args.robot != spec["robot"]:
        robot = robot_argument(args.robot, args.robot_option)
    elif spec["robot"] is not None:
        robot = config_module.build_robot(spec["robot"], spec["robot_options"])
    else:
        raise CLIError("no robot: pass --robot NAME|PATH.urdf or set robot in the config")
    name = robot.name
    demos = DemoSet.load(args.demos).check_robot(robot)
    options = dict(spec["options"])
    if args.max_iter is not None:
        options["max_iter"] = args.max_iter
    # the library's default when neither the command line nor the config sets it
    default = inspect.signature(align_demonstrations).parameters["max_iter"].default
    options.setdefault("max_iter", default)
    if spec["dynamics"]:
        from ioc.dynamics import MultibodyDynamics

        options["dynamics"] = MultibodyDynamics.from_robot(robot, _median_dt(demos))
    elif robot.nq != robot.nv:
        raise CLIError(
            f"robot {name!r} has nq = {robot.nq} != nv = {robot.nv}; set dynamics = true in the "
            "[align] table to align on its state space"
        )
    with _progress(args, "align (EM)", "objective") as callback:
        result = align_demonstrations(list(demos), callback=callback, **options)
    intended = Demonstration("intended", result.times, q=result.intended, v=result.velocities)
    DemoSet([intended], robot=robot.name).save(args.out)
    outputs.wrote(args.out)
    write_json(
        sidecar,
        {
            "status": result.status.name.lower(),
            "message": result.message,
            "time_indices": {
                d.name: a.tolist() for d, a in zip(demos, result.alignments, strict=True)
            },
            "drift": {d.name: b.tolist() for d, b in zip(demos, result.drift, strict=True)},
            "objective": [h.objective for h in result.history],
        },
    )
    outputs.wrote(sidecar)
    _say(args, f"{result!r}", f"wrote {args.out} and {sidecar}")
    if args.plot:
        from ioc.app import plots

        units = demos.units.get("q") if isinstance(demos.units, dict) else demos.units
        try:
            plots.alignment(result, list(demos), args.plot, units=units)
        except ImportError as error:
            raise CLIError(str(error)) from None
        outputs.wrote(args.plot)
        _say(args, f"wrote {args.plot}")


def _median_dt(demos) -> float:
    import numpy as np

    return float(np.median(np.concatenate([np.diff(d.t) for d in demos])))


def _convert(args, outputs) -> None:
    from ioc.app.convert import convert

    for file in args.files:  # files, or folders (a ROS 2 bag)
        if not Path(file).exists():
            raise CLIError(f"file {file!r} does not exist")
    paths.check_output(args.out, "--out")
    paths.check_distinct({**{f"input {file}": file for file in args.files}, "--out": args.out})
    robot = None if args.robot is None else robot_argument(args.robot, args.robot_option)
    demos = convert(args, robot)
    demos.save(args.out)
    outputs.wrote(args.out)
    dt = f", dt = {demos.dt:g} s" if demos.dt else ""
    _say(args, f"wrote {len(demos)} demonstrations ({demos.robot}{dt}) to {args.out}; "
               f"{demos.source}")  # fmt: skip


def _view(args, outputs) -> None:
    for name in args.files:
        paths.check_input(name, "file")
    if args.html is not None:
        paths.check_output(args.html, "--html")
        paths.check_distinct({**{f"file {name}": name for name in args.files}, "--html": args.html})
    import numpy as np

    import robots
    from ioc.data import DemoSet

    try:
        from ioc.viz import replay
    except ImportError as error:
        raise CLIError(str(error)) from None
    sets = [DemoSet.load(name) for name in args.files]
    names = {s.robot for s in sets}
    if len(names) != 1:
        raise CLIError(f"the files come from different robots {sorted(names)}; view one at a time")
    name = names.pop()
    if args.robot is None and name.startswith(robots.urdf.NAME_PREFIX):
        raise CLIError(f"the demos are for the URDF robot {name!r}: pass --robot PATH.urdf")
    robot = robot_argument(args.robot or name, args.robot_option)
    demos = [d.check_robot(robot) for d in sets]
    trajectories = [d.q for s in demos for d in s]
    dt = float(np.median([_median_dt(s) for s in demos]))
    if args.html is not None:
        shown = replay(robot, trajectories, dt=dt, html=args.html)
        outputs.wrote(args.html)
        _say(args, f"wrote {args.html} ({shown.frames} frames, {shown.duration:.2f} s)")
        return
    with replay(robot, trajectories, dt=dt, open_server=True) as shown:
        _say(args, f"open {shown.url} (Ctrl-C to stop)")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass


def _option(text: str, flag: str) -> tuple[str, object]:
    """``KEY=VALUE`` as a key and a JSON value (or the text, when it is not JSON)."""
    import json

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise CLIError(f"{flag} expects KEY=VALUE; got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def _experiment(args, outputs) -> None:
    paths.check_input(args.config, "config")
    if args.out is not None:
        paths.check_checkpoint(args.out, _CELLS, resume=args.resume, what="--out")
    from ioc.app import config as config_module
    from ioc.app.experiment import run_experiment, summary

    cfg = config_module.load(args.config)
    folder = args.out or cfg.output.get("folder")
    if not folder:
        raise CLIError("no output folder: pass --out or set [output] folder in the config")
    if args.out is None:
        paths.check_checkpoint(folder, _CELLS, resume=args.resume, what="[output] folder")
    outputs.checkpoint = (folder, _CELLS)
    with _executor(args) as pool:
        result = run_experiment(
            cfg, folder, progress=not args.quiet, executor=pool, resume=args.resume
        )
    _say(args, *summary(list(result.rows)))
    _say(args, f"wrote {folder}/results.json, results.csv, config.json and errors.png")


_CELLS = "cells.json"
"""The file of an experiment's finished cells (``ioc.app.experiment.CELLS``, not imported)."""


DEMO_SETTINGS = {"starts": 4, "held_out": 2, "spread": 0.7, "perturbation": 0.45, "demos": None}
"""The quickstart's cell: four demonstrations and two held-out starts around the arm's start."""


def _demo(args, outputs) -> None:
    paths.check_folder(args.out, "--out")
    import robots
    from ioc.app.config import Config
    from ioc.app.experiment import cell_data, fit_cell
    from ioc.app.tasks import two_link_arm_problem
    from ioc.data import DemoSet
    from ioc.solvers import ILQR

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = robots.load("planar_arm", n_links=2)
    template = two_link_arm_problem(robot, [0.2, -0.5, 0, 0])
    cfg = Config(None, {}, robot, template, ILQR(max_iter=200, tol=1e-12), {"fixed": "control"})
    data = cell_data(cfg, DEMO_SETTINGS, 0.01, args.seed)
    fit, row = fit_cell(cfg, data, "dlm", template.cost.names.index("control"))
    demos = DemoSet(data.demos, robot="planar_arm", dt=template.dynamics.dt)
    demos.save(out / "demos.npz")
    w_true, names = cfg.weights, template.cost.names
    report = fit.to_dict()
    report.update(true_weights=dict(zip(names, map(float, w_true), strict=True)),
                  weight_error_percent=row["weight_error_percent"],
                  held_out_rmse=row["held_out_rmse"])  # fmt: skip
    write_json(out / "fit.json", report)
    rows = [
        f"  {n:<8} {t:8.4f} {v:10.4f}" for n, t, v in zip(names, w_true, fit.weights, strict=True)
    ]
    _say(
        args,
        "two-link arm, 4 demonstrations with noise 0.01, DLM (exact gradients)",
        f"  {'feature':<8} {'true':>8} {'learned':>10}",
        *rows,
        f"  relative weight error {row['weight_error_percent']:.3f}% in {row['time_s']:.2f} s "
        f"(+ {row['plan_time_s']:.2f} s of final plans; {fit.inner_solves} inner solves)",
        f"  held-out plans: RMSE to the true-weight plans {row['held_out_rmse']:.2e}",
        f"  wrote {out / 'demos.npz'} and {out / 'fit.json'}",
    )
    try:
        from ioc.app import plots

        plots.learning_curve(fit, out / "learning.png", true_weights=w_true)
        plots.weights_comparison(fit, w_true, out / "weights.png", names=names)
        plots.demos_vs_plans(demos, list(fit.plans), out / "plans.png", robot=robot)
        _say(args, f"  wrote {out / 'learning.png'}, weights.png and plans.png")
    except ImportError:
        _say(args, '  (no plots: pip install -e ".[plot]" in the source checkout)')
    try:
        from ioc.viz import replay

        trajectories = [d.q for d in demos] + [p.xs for p in fit.plans]
        replay(robot, trajectories, dt=template.dynamics.dt, html=out / "replay.html")
        _say(args, f"  wrote {out / 'replay.html'} (demonstrations and learned plans)")
    except ImportError:
        _say(args, '  (no 3-D replay: pip install -e ".[viz]" in the source checkout)')


def console_main() -> None:
    """The ``ioc`` program: :func:`main`, then the process's exit with its status.

    After Ctrl-C (status 130, its line printed, the checkpoint and every file complete: they
    are written atomically) the process ends at once, without the interpreter's finalization:
    a library interrupted in the middle of a call must not change the status. On CPython 3.11
    an interrupt that surfaced inside an extension's nested evaluation is taken as unhandled
    and the process then kills itself with SIGINT at exit (status -2, once in six runs here),
    and a segmentation fault in the finalization followed an interrupt once in a loaded run.
    """
    status = main()
    if status == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(status)


if __name__ == "__main__":
    console_main()
