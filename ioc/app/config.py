"""TOML experiment configurations (DESIGN.md section 4), validated into library objects.

    robot = "planar_arm"                 # registry name
    robot_options = { n_links = 2 }      # keyword options of robots.load (optional)
    # or any robot from a URDF (robots.from_urdf); paths are relative to this file:
    # robot = { urdf = "arm.urdf", package_dirs = ["meshes"], frame = "tool0",
    #           q0 = [0, 0, 0], locked_joints = ["finger"], free_flyer = false }
    dt = 0.1
    horizon = 35
    integrator = "explicit_euler"        # semi_implicit_euler (default), explicit_euler, rk4

    [x0]                                 # the start: q (nq,) and optionally v (nv,)
    q = [0.2, -0.5]

    [[features]]                         # one table per feature of the cost
    name = "state_regularization"        # a name of ioc.costs.registry
    label = "q1"                         # optional: the feature's name in results
    params = { reference = [1.5708, 0, 0, 0], weights = [1, 0, 0, 0] }
    weight = 2.0

    [solver]                             # method ilqr | ddp | fddp, warm_start static | zero,
                                         # and the solver's options
    [learner]                            # method (ioc.learn.registry: dlm, max_margin, maxent,
                                         # ...) and options of any learner (fixed, max_iter, ...)
    [align]                              # options of the alignment
    [output]                             # folder = "results"

Unknown keys are errors that name the key and the allowed ones.
"""

from __future__ import annotations

import inspect
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import robots
from ioc.app import resources
from ioc.costs import LinearCost, registry
from ioc.dynamics import RK4, ExplicitEuler, MultibodyDynamics, SemiImplicitEuler
from ioc.errors import IOCError, ValidationError
from ioc.files import read_regular
from ioc.learn import registry as learners
from ioc.solvers import DDP, FDDP, ILQR, Problem, quasi_static, zero_controls


class ConfigError(IOCError, ValueError):
    """A configuration file or value is invalid; the message names the key."""


TOP_KEYS = {
    "robot", "robot_options", "dt", "horizon", "integrator", "x0", "features", "solver",
    "learner", "align", "output", "generate", "experiment",
}  # fmt: skip
INTEGRATORS = {
    "semi_implicit_euler": SemiImplicitEuler,
    "explicit_euler": ExplicitEuler,
    "rk4": RK4,
}
SOLVERS = {"ilqr": ILQR, "ddp": DDP, "fddp": FDDP}
WARM_STARTS = {"static": quasi_static, "zero": zero_controls}
FEATURE_KEYS = {"name", "label", "params", "weight"}
MAX_ROBOT_OPTION = 1000
"""Largest integer robot option (such as ``n_links``): a size typed by mistake (10**9) would
otherwise build for hours or exhaust memory before any check could run."""


@dataclass(frozen=True)
class Config:
    """A validated configuration."""

    path: Path | None
    raw: dict
    """The TOML content as read."""
    robot: Any
    """The ``robots.RobotModel``."""
    problem: Problem
    """The problem with the configured weights."""
    solver: Any
    """The configured solver."""
    learner: dict = field(default_factory=dict)
    """Validated ``[learner]`` options."""
    output: dict = field(default_factory=dict)

    @property
    def weights(self) -> np.ndarray:
        """The configured (true) weights."""
        return self.problem.cost.weights


def load(path: str | Path) -> Config:
    """Reads and validates a TOML configuration file.

    The paths of a URDF ``robot`` table are resolved against the file's folder, in
    ``Config.raw`` too (so that the raw table builds the same problem anywhere).

    Raises:
        ConfigError: On a missing file, a TOML syntax error or an invalid key or value.
    """
    path = Path(path)
    return parse(_resolve_paths(_read(path), path.parent), path=path)


def load_robot(path: str | Path) -> Any:
    """The robot of a configuration file (its ``robot`` and ``robot_options``, nothing else).

    Raises:
        ConfigError: On a missing file, invalid TOML, no ``robot`` key or an invalid robot.
    """
    path = Path(path)
    raw = _resolve_paths(_read(path), path.parent)
    if "robot" not in raw:
        raise ConfigError(f"{path}: no 'robot' key")
    return build_robot(raw["robot"], _check_table(raw.get("robot_options", {}), "robot_options"))


URDF_KEYS = {"urdf", "package_dirs", "frame", "q0", "locked_joints", "free_flyer"}
"""Keys of a ``robot = { urdf = ... }`` table: the arguments of ``robots.from_urdf``."""


def build_robot(value: Any, options: dict | None = None) -> Any:
    """The robot of a ``robot`` value: a registry name or a URDF table (module docstring).

    Args:
        value: The ``robot`` value of a configuration (paths already resolved).
        options: ``robot_options`` (registry robots only).

    Returns:
        The ``robots.RobotModel``.

    Raises:
        ConfigError: On an unknown robot, option or key, a value of the wrong type, or a URDF
            that cannot be loaded (missing file, bad XML, unknown frame or joint).
    """
    options = options or {}
    if isinstance(value, dict):
        if options:
            raise ConfigError(
                "robot_options apply to registry robots; a URDF robot takes its options in "
                f"the robot table ({', '.join(sorted(URDF_KEYS))})"
            )
        return _urdf_robot(value)
    name = _string(value, "robot")
    for key, option in options.items():
        if (
            isinstance(option, int)
            and not isinstance(option, bool)
            and abs(option) > MAX_ROBOT_OPTION
        ):
            raise ConfigError(
                f"robot_options {key}: {option} exceeds {MAX_ROBOT_OPTION}, the largest size a "
                "configuration may ask for"
            )
    if name.lower().endswith(".urdf"):
        raise ConfigError(f'robot: {name!r} is a file; write robot = {{ urdf = "{name}" }}')
    try:
        return robots.load(name, **options)
    except (ValueError, TypeError, OverflowError) as error:
        raise ConfigError(f"robot: {error}") from None


def _urdf_robot(table: dict) -> Any:
    _check_keys(table, URDF_KEYS, "the robot table")
    if "urdf" not in table:
        raise ConfigError(
            "the robot table needs 'urdf', the path of a URDF file (or write robot = \"name\" "
            "for a registry robot)"
        )
    options: dict[str, Any] = {}
    if "package_dirs" in table:
        options["package_dirs"] = _strings(table["package_dirs"], "robot package_dirs")
    if "locked_joints" in table:  # names, or a table of name = value (checked by from_urdf)
        value = table["locked_joints"]
        locked = value if isinstance(value, dict) else _strings(value, "robot locked_joints")
        options["locked_joints"] = locked
    if "frame" in table:
        options["frame"] = _string(table["frame"], "robot frame")
    if "q0" in table:
        options["q0"] = _vector(table["q0"], "robot q0")
    if "free_flyer" in table:
        if not isinstance(table["free_flyer"], bool):
            raise ConfigError(
                f"robot free_flyer: expected true or false; got {table['free_flyer']!r}"
            )
        options["free_flyer"] = table["free_flyer"]
    try:
        return robots.from_urdf(_string(table["urdf"], "robot urdf"), **options)
    except (ValueError, TypeError, OSError) as error:
        raise ConfigError(f"robot: {error}") from None


def _resolve_paths(raw: dict, base: Path) -> dict:
    """``raw`` with the paths of a URDF robot table made absolute from ``base``."""
    table = raw.get("robot")
    if not isinstance(table, dict):
        return raw
    table = dict(table)
    if isinstance(table.get("urdf"), str):
        table["urdf"] = str(base / Path(table["urdf"]).expanduser())
    if isinstance(table.get("package_dirs"), list):
        table["package_dirs"] = [
            str(base / Path(d).expanduser()) if isinstance(d, str) else d
            for d in table["package_dirs"]
        ]
    return {**raw, "robot": table}


ALIGN_TOP_KEYS = {"robot", "robot_options", "align"}
ALIGN_KEYS = {"max_iter", "window", "drift", "horizon", "tol", "dynamics", "priors"}
PRIOR_KEYS = {"start", "end", "std", "bias_std"}


def load_align(path: str | Path) -> dict:
    """Reads an alignment configuration: ``robot``, ``robot_options`` and an ``[align]`` table.

        robot = "point_mass"
        [align]
        max_iter = 20          # EM alternations
        window = 30            # half-width of the time-index band (hidden steps)
        drift = 1e-4           # std of the bias random walk per hidden step (data units)
        horizon = 400          # hidden steps
        tol = 1e-7
        dynamics = false       # true: the extended smoother through the robot's dynamics
        [align.priors]
        start = [0.0, 0.0]     # known start / end positions (or states)
        end = [1.0, 2.0]
        std = 1e-3             # their noise std
        bias_std = 0.01        # prior std of the initial biases

    Returns:
        ``{"robot": name, URDF table (paths resolved) or None, "robot_options": {...},
        "options": keyword arguments of
        align_demonstrations (priors as an ioc.align.AlignPriors), "dynamics": bool}``.

    Raises:
        ConfigError: On a missing file, invalid TOML or an invalid key or value.
    """
    from ioc.align import AlignPriors

    path = Path(path)
    raw = _read(path)
    _check_keys(raw, ALIGN_TOP_KEYS, "the top level")
    table = _check_table(raw.get("align", {}), "[align]")
    _check_keys(table, ALIGN_KEYS, "[align]")
    options: dict[str, Any] = {}
    for key in ("max_iter", "window", "horizon"):
        if key in table:
            options[key] = _integer(table[key], f"[align] {key}", minimum=1)
    if "tol" in table:
        options["tol"] = _positive(table["tol"], "[align] tol")
    if "drift" in table:
        value = table["drift"]
        drift = (
            _vector(value, "[align] drift") if isinstance(value, list)
            else _number(value, "[align] drift")
        )  # fmt: skip
        if np.any(np.asarray(drift) < 0):
            raise ConfigError(f"[align] drift: expected standard deviations >= 0; got {value!r}")
        options["drift"] = drift
    dynamics = table.get("dynamics", False)
    if not isinstance(dynamics, bool):
        raise ConfigError(f"[align] dynamics: expected true or false, got {dynamics!r}")
    if "priors" in table:
        priors = _check_table(table["priors"], "[align.priors]")
        _check_keys(priors, PRIOR_KEYS, "[align.priors]")
        options["priors"] = AlignPriors(
            start=_vector(priors["start"], "[align.priors] start") if "start" in priors else None,
            end=_vector(priors["end"], "[align.priors] end") if "end" in priors else None,
            std=_positive(priors.get("std", 1e-3), "[align.priors] std"),
            bias_std=_positive(priors["bias_std"], "[align.priors] bias_std")
            if "bias_std" in priors
            else None,
        )
    robot_options = _check_table(raw.get("robot_options", {}), "robot_options")
    return {"robot": _resolve_paths(raw, path.parent).get("robot"),
            "robot_options": robot_options, "options": options,
            "dynamics": dynamics}  # fmt: skip


MAX_CONFIG_BYTES = 2**20
"""Largest configuration file read (the shipped ones are below 2 kB)."""


def _read(path: Path) -> dict:
    try:
        text = read_regular(path, MAX_CONFIG_BYTES, ConfigError).decode("utf-8")
        return tomllib.loads(text)
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except OSError as error:
        raise ConfigError(f"config file {str(path)!r} cannot be read ({error.strerror})") from None
    except UnicodeDecodeError as error:
        raise ConfigError(
            f"{path}: invalid TOML: not UTF-8 text ({error.reason} at byte {error.start})"
        ) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: invalid TOML: {error}") from None
    except RecursionError:
        raise ConfigError(f"{path}: invalid TOML: arrays or tables nested too deeply") from None


def parse(raw: dict, *, path: Path | None = None) -> Config:
    """Validates a configuration given as a dictionary (as ``tomllib`` returns it).

    Raises:
        ConfigError: On a missing or unknown key or a value of the wrong type or range; the
            message names the key, what it expects and what it got.
    """
    _check_keys(raw, TOP_KEYS, "the top level")
    for key in ("robot", "dt", "horizon", "features"):
        if key not in raw:
            raise ConfigError(f"missing key {key!r} at the top level")
    for key in ("robot_options", "x0", "solver", "learner", "align", "output", "generate",
                "experiment"):  # fmt: skip
        if key in raw:
            _check_table(raw[key], f"[{key}]" if key != "robot_options" else key)
    robot = build_robot(raw["robot"], raw.get("robot_options", {}))
    integrator_name = _string(raw.get("integrator", "semi_implicit_euler"), "integrator")
    if integrator_name not in INTEGRATORS:
        raise ConfigError(
            f"integrator: unknown {integrator_name!r}; allowed: {sorted(INTEGRATORS)}"
        )
    dt = _number(raw["dt"], "dt")
    if not dt > 0:
        raise ConfigError(f"dt: expected a positive number of seconds; got {raw['dt']!r}")
    horizon = raw["horizon"]
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ConfigError(f"horizon: expected a positive integer (steps); got {horizon!r}")
    _check_memory(robot, horizon)
    try:
        dynamics = MultibodyDynamics.from_robot(
            robot, dt, integrator=INTEGRATORS[integrator_name]()
        )
    except ValueError as error:
        raise ConfigError(f"dt: {error}") from None
    x0 = _start(raw.get("x0", {}), robot)
    features, weights = [], []
    if not isinstance(raw["features"], list) or not raw["features"]:
        raise ConfigError("features: expected a non-empty list of [[features]] tables")
    for i, spec in enumerate(raw["features"]):
        where = f"features[{i}]"
        _check_keys(spec, FEATURE_KEYS, where)
        if "name" not in spec or "weight" not in spec:
            raise ConfigError(f"{where}: needs 'name' and 'weight'")
        name = _string(spec["name"], f"{where} name")
        label = _string(spec.get("label", name), f"{where} label")
        params = dict(_check_table(spec.get("params", {}), f"{where} params"))
        params.setdefault("name", label)
        try:
            features.append(registry.build(name, robot=robot, dynamics=dynamics, **params))
        except (ValueError, TypeError, IndexError, KeyError, OverflowError) as error:
            raise ConfigError(f"{where} ({name!r}): {error}") from None
        weights.append(_number(spec["weight"], f"{where} weight"))
    try:
        cost = LinearCost(features, weights)
        problem = Problem(dynamics, cost, x0, horizon)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    solver = _solver(raw.get("solver", {}))
    learner = _learner(raw.get("learner", {}))
    return Config(path, raw, robot, problem, solver, learner, dict(raw.get("output", {})))


def _learner(spec: dict) -> dict:
    """The ``[learner]`` table: ``method`` (a registry name) and options of any learner, the
    chosen learner's checked here (the others when a learner that takes them is chosen).
    """
    _check_keys(spec, {"method"} | learners.all_options(), "[learner]")
    learner = dict(spec)
    method = _string(learner.get("method", "dlm"), "[learner] method")
    if method not in learners.names():
        raise ConfigError(
            f"[learner] method: unknown {method!r}; allowed: {list(learners.names())}"
        )
    accepted = learners.options(method)
    for key, value in learner.items():
        if key in accepted:
            try:
                accepted[key].check(value, f"[learner] {key}")
            except learners.LearnerOptionError as error:
                raise ConfigError(str(error)) from None
    return learner


def build_learner(cfg: Config, method: str | None = None, options: dict | None = None, *,
                  verbose: int = 0):  # fmt: skip
    """The configured learner, or learner ``method`` with the ``[learner]`` options that apply.

    Args:
        cfg: The configuration.
        method: A registry name overriding ``[learner] method``.
        options: Options given explicitly for this learner (each must apply to it).
        verbose: The learner's verbosity.

    Returns:
        ``(name, learner)``. Options of the ``[learner]`` table that do not apply to the chosen
        learner are ignored with a ``UserWarning`` naming them.

    Raises:
        ConfigError: On an unknown learner or an explicit option it does not take.
    """
    shared = dict(cfg.learner)
    name = method or shared.get("method", "dlm")
    shared.pop("method", None)
    try:
        return name, learners.create(name, cfg.solver, options, shared=shared, verbose=verbose)
    except learners.LearnerOptionError as error:
        raise ConfigError(str(error)) from None


def _start(spec: dict, robot) -> np.ndarray:
    _check_keys(spec, {"q", "v"}, "[x0]")
    q = _vector(spec["q"], "[x0] q") if "q" in spec else np.array(robot.q0, dtype=float)
    v = _vector(spec["v"], "[x0] v") if "v" in spec else np.zeros(robot.nv)
    if q.shape != (robot.nq,) or v.shape != (robot.nv,):
        raise ConfigError(
            f"[x0]: q has shape {q.shape} and v {v.shape}; expected ({robot.nq},) and ({robot.nv},)"
        )
    return np.concatenate((q, v))


def _check_memory(robot, horizon: int) -> None:
    """Refuses a robot or horizon whose problem would not fit in memory (before building it)."""
    nv, nu = robot.model.nv, robot.nu
    try:
        resources.check_fits(
            f"robot {robot.name!r} with nv = {nv} (Pinocchio data grows as nv^3)",
            resources.DATA_COPIES * resources.pinocchio_data_bytes(nv),
        )
        resources.check_fits(
            f"horizon = {horizon} (steps) with nv = {nv}, nu = {nu}",
            resources.solve_bytes(horizon, 2 * nv, nu),
        )
    except ValidationError as error:
        raise ConfigError(str(error)) from None


def _solver(spec: dict):
    spec = dict(spec)
    method = _string(spec.pop("method", "ilqr"), "[solver] method")
    if method not in SOLVERS:
        raise ConfigError(f"[solver] method: unknown {method!r}; allowed: {sorted(SOLVERS)}")
    _check_keys(spec, {"method", "warm_start", *_solver_options(SOLVERS[method])}, "[solver]")
    warm_start = _string(spec.pop("warm_start", "static"), "[solver] warm_start")
    if warm_start not in WARM_STARTS:
        raise ConfigError(
            f"[solver] warm_start: unknown {warm_start!r}; allowed: {sorted(WARM_STARTS)}"
        )
    spec["initial_controls"] = WARM_STARTS[warm_start]
    try:
        return SOLVERS[method](**spec)
    except (TypeError, ValueError, OverflowError) as error:
        raise ConfigError(f"[solver]: {error}") from None


def _solver_options(cls: type) -> list[str]:
    """The keyword options of a solver class and its bases (but the warm start's function)."""
    options = []
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        for name, parameter in inspect.signature(init).parameters.items():
            if parameter.kind is inspect.Parameter.KEYWORD_ONLY and name != "initial_controls":
                options.append(name)
    return options


def _check_keys(table: Any, allowed: set[str], where: str) -> None:
    _check_table(table, where)
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]!r} in {where}; allowed: {sorted(allowed)}")


def _check_table(value: Any, where: str) -> dict:
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: expected a table, got {type(value).__name__} {value!r}")
    return value


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where}: expected a string, got {type(value).__name__} {value!r}")
    return value


def _number(value: Any, where: str) -> float:
    """A finite int or float (not a bool) as a float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise ConfigError(f"{where}: expected a finite number, got {value!r}")
    return number


def _positive(value: Any, where: str) -> float:
    """A finite number > 0 (a standard deviation, a tolerance)."""
    number = _number(value, where)
    if not number > 0:
        raise ConfigError(f"{where}: expected a number > 0; got {value!r}")
    return number


def _integer(value: Any, where: str, *, minimum: int) -> int:
    """An int (not a bool) of at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{where}: expected an integer >= {minimum}; got {value!r}")
    return value


def _strings(value: Any, where: str) -> list[str]:
    """A list of strings."""
    if not isinstance(value, list) or not all(isinstance(item, str) for item in value):
        raise ConfigError(f"{where}: expected a list of strings; got {value!r}")
    return value


def _vector(value: Any, where: str) -> np.ndarray:
    """A list of finite numbers as a 1-D float array."""
    if not isinstance(value, list):
        raise ConfigError(
            f"{where}: expected a list of numbers, got {type(value).__name__} {value!r}"
        )
    return np.array([_number(item, f"{where}[{i}]") for i, item in enumerate(value)], dtype=float)
