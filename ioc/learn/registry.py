"""Learners by name, with the options each accepts: the one table behind the configs, the CLI,
the experiments and the scripts.

    learner = create("dlm", solver, {"gradient": "blackbox", "max_iter": 40})
    names()                       # every registered name
    options("max_margin")         # {name: Option}

Options are plain values, as a TOML file gives them (strings choose strategies: ``gradient =
"perturbation"`` builds :class:`~ioc.learn.dlm.PerturbationGradient`). :func:`create` takes
the options meant for the chosen learner (``options``: an unknown one is an error naming the
allowed ones) and the options of a shared table written for any learner (``shared``, a config
file's ``[learner]``: the ones that do not apply to the chosen learner are ignored with a
warning, the ones that apply to none are errors). Adding a learner is one :func:`register` call
here (its name, factory and options).
"""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from ioc.errors import IOCError
from ioc.learn.baselines import BehaviouralCloning, DAgger
from ioc.learn.dlm import (
    BlackBox,
    DemoControls,
    DirectLossMinimization,
    ExactGradient,
    PerturbationGradient,
    PreviousPlan,
    Restart,
)
from ioc.learn.feature_matching import (
    MWAL,
    AbbeelNgMaxMargin,
    AbbeelNgProjection,
    FrankWolfeApprenticeship,
)
from ioc.learn.fit import trajectory_loss
from ioc.learn.inverse_kkt import InverseKKT
from ioc.learn.max_margin import (
    ConstraintGeneration,
    MaxMarginPlanning,
    Subgradient,
    bounded_trajectory_loss,
)
from ioc.learn.maxent import FittedTemperature, FixedTemperature, MaxEntIOC
from ioc.learn.multistart import MultiStart
from ioc.learn.scale import ScaleSearch

__all__ = ["LearnerOptionError", "Option", "create", "entry", "names", "options", "register"]


class LearnerOptionError(IOCError, ValueError):
    """An unknown learner, or an option that is unknown, misspelt or of the wrong type."""


@dataclass(frozen=True)
class Option:
    """One option of a learner, as a configuration gives it.

    Args:
        kind: ``int``, ``float``, ``bool``, ``str`` or ``"label"`` (a feature name or index).
        help: One line for error messages and ``--help``.
        choices: The allowed strings, for ``str`` options.
        minimum: The smallest allowed number (inclusive), or None.
        positive: Numbers must be > 0.
    """

    kind: Any
    help: str
    choices: tuple[str, ...] = ()
    minimum: float | None = None
    positive: bool = False

    def check(self, value: Any, where: str) -> Any:
        """The value, checked; raises :class:`LearnerOptionError` naming ``where``."""
        kind, number = self.kind, self.kind in (int, float)
        if kind == "label":
            ok = isinstance(value, str | int) and not isinstance(value, bool)
        elif kind is bool:
            ok = isinstance(value, bool)
        elif kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif kind is float:
            ok = isinstance(value, int | float) and not isinstance(value, bool)
        else:
            ok = isinstance(value, str) and (not self.choices or value in self.choices)
        if ok and number:
            ok = (self.minimum is None or value >= self.minimum) and (
                not self.positive or value > 0
            )
        if not ok:
            raise LearnerOptionError(f"{where}: expected {self.expected}; got {value!r}")
        return float(value) if kind is float else value

    @property
    def expected(self) -> str:
        """What the option takes, in words."""
        if self.kind == "label":
            return "a feature label or index"
        if self.kind is bool:
            return "true or false"
        if self.choices:
            return f"one of {list(self.choices)}"
        if self.kind not in (int, float):
            return "a string"
        text = "an integer" if self.kind is int else "a number"
        if self.minimum is not None:
            text += f" >= {self.minimum:g}"
        return text + (" > 0" if self.positive else "")


@dataclass(frozen=True)
class Entry:
    """A registered learner."""

    name: str
    factory: Callable[..., Any]
    """``factory(solver, **options)`` -> the learner."""
    options: Mapping[str, Option]
    summary: str
    policy: bool = False
    """A policy baseline (its result has no cost weights)."""
    presets: Mapping[str, Any] = field(default_factory=dict)
    """Options this name sets on the factory (a named variant of another learner)."""


_ENTRIES: dict[str, Entry] = {}


def register(name: str, factory: Callable[..., Any], options: Mapping[str, Option], summary: str,
             *, policy: bool = False, presets: Mapping[str, Any] | None = None) -> None:  # fmt: skip
    """Adds a learner to the table.

    Args:
        name: Registry name.
        factory: ``factory(solver, **options)`` building the learner from plain values.
        options: The options it accepts.
        summary: One line on what it is.
        policy: Whether it learns a policy instead of weights.
        presets: Options the name fixes (for named variants).
    """
    _ENTRIES[name] = Entry(name, factory, MappingProxyType(dict(options)), summary, policy,
                           MappingProxyType(dict(presets or {})))  # fmt: skip


def names() -> tuple[str, ...]:
    """Every registered learner, in registration order."""
    return tuple(_ENTRIES)


def entry(name: str) -> Entry:
    """The learner ``name``.

    Raises:
        LearnerOptionError: If no learner has that name; the message lists them.
    """
    if name not in _ENTRIES:
        raise LearnerOptionError(f"unknown learner {name!r}; known learners: {', '.join(names())}")
    return _ENTRIES[name]


def options(name: str) -> Mapping[str, Option]:
    """The options learner ``name`` accepts."""
    return entry(name).options


def all_options() -> frozenset[str]:
    """Every option of any learner (the keys a shared ``[learner]`` table may hold)."""
    return frozenset(k for e in _ENTRIES.values() for k in e.options)


def create(name: str, solver, options: Mapping[str, Any] | None = None, *,
           shared: Mapping[str, Any] | None = None, verbose: int = 0, where: str = "[learner]"):  # fmt: skip
    """Builds a learner by name.

    Args:
        name: Registry name (:func:`names`).
        solver: The inner solver.
        options: Options given for this learner: each must be one of its options.
        shared: Options of a table written for any learner (a config's ``[learner]``): those
            that do not apply to this learner are ignored with a warning; ``options`` win.
        verbose: The learner's verbosity, where it has one.
        where: How messages name the options' origin.

    Returns:
        The learner.

    Raises:
        LearnerOptionError: On an unknown name, an option this learner does not take (given
            explicitly) or that no learner takes, or a value of the wrong type or range.
    """
    e = entry(name)
    chosen: dict[str, Any] = {}
    for key, value in (shared or {}).items():
        if key in e.options:
            chosen[key] = value
        elif key in all_options():
            warnings.warn(
                f"{where} option {key!r} does not apply to learner {name!r}; ignored "
                f"(it takes {sorted(e.options)})", stacklevel=2,
            )  # fmt: skip
        else:
            raise LearnerOptionError(
                f"unknown option {key!r} in {where}; learners take {sorted(all_options())}"
            )
    for key, value in (options or {}).items():
        if key not in e.options:
            raise LearnerOptionError(
                f"learner {name!r} has no option {key!r}; it takes {sorted(e.options)}"
            )
        chosen[key] = value
    values = dict(e.presets)
    values.update({k: e.options[k].check(v, f"{where} {k}") for k, v in chosen.items()})
    if verbose and "verbose" not in values and _takes_verbose(e.factory):
        values["verbose"] = int(verbose)
    try:
        return e.factory(solver, **values)
    except (TypeError, ValueError) as error:
        raise LearnerOptionError(f"learner {name!r}: {error}") from None


@functools.cache
def _takes_verbose(factory) -> bool:
    return "verbose" in inspect.signature(factory).parameters


# -- the learners ------------------------------------------------------------------------------

FIXED = Option("label", "the weight held at its initial value (fixes the scale)")
MAX_ITER = Option(int, "outer iterations", minimum=1)
TOL = Option(float, "tolerance of the outer optimiser", minimum=0)
LOSSES = {"auto": None, "states": trajectory_loss, "bounded": bounded_trajectory_loss}
LOSS = Option(str, "the imitation loss: states and controls (auto), states, bounded",
              choices=tuple(LOSSES))
MISS_STARTS = 3
"""DLM's random starts (:class:`~ioc.learn.multistart.MultiStart` with ``on_miss``), tried one
after another while the fit's plans miss the demonstrations far above their noise."""


def _dlm(solver, *, gradient: str = "exact", epsilon: float = 1e-4, sigma: float = 0.3,
         population: int | None = None, seed: int = 0, warm_start: str = "demo",
         loss: str = "auto", init: str = "inverse_kkt", multi_start: int = 1,
         restarts: int = Restart().candidates, miss_starts: int = MISS_STARTS,
         **options):  # fmt: skip
    routes = {
        "exact": ExactGradient,
        "perturbation": lambda: PerturbationGradient(epsilon),
        "blackbox": lambda: BlackBox(sigma, population, seed),
    }
    learner = DirectLossMinimization(
        solver, gradient=routes[gradient](), loss=LOSSES[loss], init=INITS[init](solver),
        warm_start=PreviousPlan() if warm_start == "previous" else DemoControls(),
        restart=Restart(candidates=restarts) if restarts else None, **options,
    )  # fmt: skip
    if multi_start == 1 and miss_starts:
        return MultiStart(learner, starts=1 + miss_starts, on_miss=True)
    return _multi(learner, multi_start)


def _multi(learner, starts: int):
    return learner if starts == 1 else MultiStart(learner, starts=starts)


INITS = {"inverse_kkt": lambda solver: InverseKKT(), "dlm": DirectLossMinimization,
         "none": lambda solver: None}  # fmt: skip
"""The estimates a fit may start from, built with the fit's solver: inverse KKT (no inner
solve), DLM's (``ioc fit --method dlm`` without its random starts; a MaxEnt init only, DLM
would start from itself) or none (``weights_init``)."""
INIT = Option(str, "the estimate a fit may start from",
              choices=tuple(k for k in INITS if k != "dlm"))  # fmt: skip
MULTI_START = Option(int, "fits from random starts, the lowest objective kept", minimum=1)


DLM_OPTIONS = {
    "fixed": FIXED, "max_iter": MAX_ITER, "tol": TOL, "loss": LOSS,
    "gradient": Option(str, "gradient route", choices=("exact", "perturbation", "blackbox")),
    "epsilon": Option(float, "loss multiplier of the perturbation route", positive=True),
    "sigma": Option(float, "initial CMA-ES step on the log-weights", positive=True),
    "population": Option(int, "CMA-ES population", minimum=2),
    "seed": Option(int, "CMA-ES seed"),
    "refine_starts": Option(bool, "also estimate each demonstration's start"),
    "warm_start": Option(str, "initial controls of the inner solves",
                         choices=("demo", "previous")),
    "nonnegative": Option(bool, "keep the weights positive (log-weights)"),
    "init": INIT, "multi_start": MULTI_START,
    "screen": Option(int, "evaluations of the short run from each candidate start (0: none)",
                     minimum=0),
    "restarts": Option(int, "other starts tried when the plans end far above the noise "
                       "(0: none)", minimum=0),
    "miss_starts": Option(int, "fits from random starts, one after another while the plans "
                          "end far above the noise (0: none)", minimum=0),
}  # fmt: skip
register("dlm", _dlm, DLM_OPTIONS, "direct loss minimization (Doerr et al. 2015)")
register("dlm_starts", _dlm, DLM_OPTIONS, "DLM that also estimates the demonstrations' starts",
         presets={"refine_starts": True})  # fmt: skip
register("dlm_blackbox", _dlm, DLM_OPTIONS, "DLM by CMA-ES on the log-weights",
         presets={"gradient": "blackbox", "max_iter": 40})  # fmt: skip


def _max_margin(solver, *, algorithm: str = "subgradient", step: float = 0.1,
                tol: float = 1e-6, qp_plugin: str | None = None,
                **options) -> MaxMarginPlanning:  # fmt: skip
    method = Subgradient(step) if algorithm == "subgradient" else ConstraintGeneration(tol, qp_plugin)
    return MaxMarginPlanning(solver, method=method, **options)


register(
    "max_margin", _max_margin,
    {"margin": Option(float, "loss multiplier of the margin", positive=True),
     "reg": Option(float, "weight of |w|^2 / 2", positive=True), "max_iter": MAX_ITER,
     "algorithm": Option(str, "outer method", choices=("subgradient", "constraint_generation")),
     "step": Option(float, "subgradient step fraction", positive=True),
     "tol": TOL, "qp_plugin": Option(str, "CasADi conic plugin")},
    "maximum margin planning (Ratliff et al. 2006)",
)  # fmt: skip


def _maxent(solver, *, temperature: str = "fit", init: str = "inverse_kkt",
            multi_start: int = 1, **options):  # fmt: skip
    strategy = FittedTemperature() if temperature == "fit" else FixedTemperature()
    learner = MaxEntIOC(solver, temperature=strategy, init=INITS[init](solver), **options)
    return _multi(learner, multi_start)


MAXENT_OPTIONS = {
    "fixed": FIXED, "max_iter": MAX_ITER, "tol": TOL,
    "temperature": Option(str, "the likelihood's scale", choices=("fit", "fixed")),
    "nonnegative": Option(bool, "keep the weights positive (log-weights)"),
    "init": Option(str, "the estimate a fit may start from", choices=tuple(INITS)),
    "multi_start": MULTI_START,
}  # fmt: skip
register("maxent", _maxent, MAXENT_OPTIONS,
         "maximum entropy IOC, Laplace approximation (Levine & Koltun 2012)")  # fmt: skip
register("maxent_dlm", _maxent, MAXENT_OPTIONS, "MaxEnt that may start from DLM's estimate",
         presets={"init": "dlm"})  # fmt: skip
register(
    "inverse_kkt", InverseKKT,
    {"fixed": FIXED, "nonnegative": Option(bool, "keep the weights >= 0")},
    "one QP on the demonstrations' optimality conditions (Englert et al. 2017)",
)  # fmt: skip
_MATCHING = {
    "fixed": FIXED, "max_iter": MAX_ITER,
    "epsilon": Option(float, "stop at this distance to the expert's features", minimum=0),
    "floor": Option(float, "smallest planner weight relative to the largest", positive=True),
}  # fmt: skip
register("projection", AbbeelNgProjection, _MATCHING,
         "feature matching, projection method (Abbeel & Ng 2004)")  # fmt: skip
register("feature_max_margin", AbbeelNgMaxMargin, _MATCHING,
         "feature matching, max-margin method (Abbeel & Ng 2004)")  # fmt: skip
register("mwal", MWAL, {**_MATCHING, "bound": Option(float, "advantage scale", positive=True)},
         "multiplicative weights apprenticeship learning (Syed & Schapire 2007)")  # fmt: skip
register(
    "frank_wolfe", FrankWolfeApprenticeship,
    {**_MATCHING, "away_steps": Option(bool, "away-step Frank-Wolfe")},
    "Frank-Wolfe apprenticeship learning (Zahavy et al. 2020)",
)  # fmt: skip
_RIDGE = {"ridge": Option(float, "relative ridge on the gains", positive=True)}
register("bc", lambda solver, **options: BehaviouralCloning(**options), _RIDGE,
         "behavioural cloning of an affine policy (baseline)", policy=True)  # fmt: skip
register("dagger", DAgger, {**_RIDGE, "iterations": Option(int, "rounds", minimum=0)},
         "DAgger with the planner under the template's weights as expert (baseline)",
         policy=True)  # fmt: skip
register("scale_search", ScaleSearch,
         {"fixed": FIXED, "max_iter": MAX_ITER,
          "bracket": Option(float, "the scale's range, [1 / bracket, bracket]", minimum=1)},
         "the one multiple of the initial weights that best reproduces the demos (baseline)")  # fmt: skip
