"""TOML experiment configurations (DESIGN.md section 4), validated into library objects.

    robot = "planar_arm"                 # registry name
    robot_options = { n_links = 2 }      # keyword options of robots.load (optional)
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

    [solver]                             # method ilqr | ddp | fddp and its options
    [learner]                            # method dlm | max_margin, gradient, fixed, ...
    [align]                              # options of the alignment
    [output]                             # folder = "results"

Unknown keys are errors that name the key and the allowed ones.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import robots
from ioc.costs import LinearCost, registry
from ioc.dynamics import RK4, ExplicitEuler, MultibodyDynamics, SemiImplicitEuler
from ioc.solvers import DDP, FDDP, ILQR, Problem


class ConfigError(ValueError):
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
FEATURE_KEYS = {"name", "label", "params", "weight"}
LEARNER_KEYS = {"method", "gradient", "fixed", "max_iter", "tol", "margin", "reg", "loss"}
LEARNERS = ("dlm", "max_margin")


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

    Raises:
        ConfigError: On a missing file, a TOML syntax error or an invalid key or value.
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: invalid TOML: {error}") from None
    return parse(raw, path=path)


def parse(raw: dict, *, path: Path | None = None) -> Config:
    """Validates a configuration given as a dictionary (as ``tomllib`` returns it)."""
    _check_keys(raw, TOP_KEYS, "the top level")
    for key in ("robot", "dt", "horizon", "features"):
        if key not in raw:
            raise ConfigError(f"missing key {key!r} at the top level")
    options = raw.get("robot_options", {})
    try:
        robot = robots.load(raw["robot"], **options)
    except (ValueError, TypeError) as error:
        raise ConfigError(f"robot: {error}") from None
    integrator_name = raw.get("integrator", "semi_implicit_euler")
    if integrator_name not in INTEGRATORS:
        raise ConfigError(
            f"integrator: unknown {integrator_name!r}; allowed: {sorted(INTEGRATORS)}"
        )
    try:
        dynamics = MultibodyDynamics.from_robot(
            robot, float(raw["dt"]), integrator=INTEGRATORS[integrator_name]()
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
        params = dict(spec.get("params", {}))
        params.setdefault("name", spec.get("label", spec["name"]))
        try:
            features.append(registry.build(spec["name"], robot=robot, dynamics=dynamics, **params))
        except (ValueError, TypeError) as error:
            raise ConfigError(f"{where}: {error}") from None
        weights.append(float(spec["weight"]))
    try:
        cost = LinearCost(features, weights)
        problem = Problem(dynamics, cost, x0, int(raw["horizon"]))
    except ValueError as error:
        raise ConfigError(str(error)) from None
    solver = _solver(raw.get("solver", {}))
    learner = dict(raw.get("learner", {}))
    _check_keys(learner, LEARNER_KEYS, "[learner]")
    if learner.get("method", "dlm") not in LEARNERS:
        raise ConfigError(
            f"[learner] method: unknown {learner['method']!r}; allowed: {list(LEARNERS)}"
        )
    return Config(path, raw, robot, problem, solver, learner, dict(raw.get("output", {})))


def _start(spec: dict, robot) -> np.ndarray:
    _check_keys(spec, {"q", "v"}, "[x0]")
    q = np.array(spec.get("q", robot.q0), dtype=float)
    v = np.array(spec.get("v", np.zeros(robot.nv)), dtype=float)
    if q.shape != (robot.nq,) or v.shape != (robot.nv,):
        raise ConfigError(
            f"[x0]: q has shape {q.shape} and v {v.shape}; expected ({robot.nq},) and ({robot.nv},)"
        )
    return np.concatenate((q, v))


def _solver(spec: dict):
    spec = dict(spec)
    method = spec.pop("method", "ilqr")
    if method not in SOLVERS:
        raise ConfigError(f"[solver] method: unknown {method!r}; allowed: {sorted(SOLVERS)}")
    try:
        return SOLVERS[method](**spec)
    except TypeError as error:
        raise ConfigError(f"[solver]: {error}") from None


def _check_keys(table: Any, allowed: set[str], where: str) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]!r} in {where}; allowed: {sorted(allowed)}")
