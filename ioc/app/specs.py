"""Problems as small, picklable specifications that workers build and cache themselves.

A :class:`ProblemSpec` names a builder function by its import path and holds its keyword
options as plain JSON values; a ``robot`` registry name (and ``robot_options``) is loaded and
passed as the builder's first argument. Shipping the spec instead of the problem keeps each task
of a parallel fit a few hundred bytes, and every worker process builds the Pinocchio model and
data once: :meth:`ProblemSpec.build` caches per process and per thread (a problem's evaluators
hold mutable buffers, so threads never share one).

    spec = ProblemSpec("ioc.app.tasks:two_link_arm_problem", robot="planar_arm",
                       robot_options={"n_links": 2}, options={"x0": [0.2, -0.5, 0, 0]})
    spec = ProblemSpec.from_config(cfg.raw)     # the problem of a TOML configuration

Learners accept a spec wherever they accept a template problem; with an ``executor`` they need
one.
"""

from __future__ import annotations

import importlib
import json
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ioc.errors import IOCError

__all__ = ["ProblemSpec", "config_problem"]

_CACHE = threading.local()


class SpecError(IOCError, ValueError):
    """A problem specification is invalid or its builder failed."""


@dataclass(frozen=True)
class ProblemSpec:
    """A problem described by its builder and options (see the module docstring).

    Args:
        builder: ``"package.module:function"`` returning a ``Problem``.
        robot: Registry name (``robots.load``) passed as the builder's first argument, if any.
        robot_options: Keyword options of ``robots.load``.
        options: Keyword arguments of the builder: JSON values (arrays become lists).

    Raises:
        SpecError: If ``builder`` is not of the form ``module:function`` or an option is not a
            JSON value.
    """

    builder: str
    robot: str | None = None
    robot_options: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.builder, str) or self.builder.count(":") != 1:
            raise SpecError(f"builder must be 'package.module:function'; got {self.builder!r}")
        object.__setattr__(self, "robot_options", _plain(self.robot_options, "robot_options"))
        object.__setattr__(self, "options", _plain(self.options, "options"))

    @classmethod
    def from_config(cls, raw: dict) -> ProblemSpec:
        """The problem of a configuration, given as the dictionary ``tomllib`` returns."""
        return cls("ioc.app.specs:config_problem", options={"raw": raw})

    @property
    def key(self) -> str:
        """Canonical JSON of the spec: equal specs build equal problems."""
        return json.dumps(
            [self.builder, self.robot, self.robot_options, self.options], sort_keys=True
        )

    def build(self):
        """The problem, built once per process and thread.

        Raises:
            SpecError: If the builder cannot be imported or fails on the options.
        """
        cache = _CACHE.__dict__.setdefault("problems", {})
        key = self.key
        if key not in cache:
            cache[key] = self._build()
        return cache[key]

    def _build(self):
        module_name, name = self.builder.split(":")
        try:
            function = getattr(importlib.import_module(module_name), name)
        except (ImportError, AttributeError) as error:
            raise SpecError(f"builder {self.builder!r} cannot be imported: {error}") from None
        args = []
        if self.robot is not None:
            import robots

            args.append(robots.load(self.robot, **self.robot_options))
        try:
            return function(*args, **self.options)
        except (TypeError, ValueError) as error:
            raise SpecError(f"builder {self.builder!r} failed: {error}") from error

    def __repr__(self) -> str:
        robot = "" if self.robot is None else f", robot={self.robot!r}"
        return f"ProblemSpec({self.builder!r}{robot})"


def config_problem(raw: dict):
    """The problem of a configuration dictionary (the builder of :meth:`from_config`)."""
    from ioc.app import config

    return config.parse(raw).problem


def _plain(value: Any, where: str) -> Any:
    """``value`` with arrays as lists, checked to be a JSON value."""
    value = _lists(value)
    try:
        json.dumps(value)
    except (TypeError, ValueError) as error:
        raise SpecError(
            f"{where} must hold JSON values (numbers, strings, lists): {error}"
        ) from None
    return value


def _lists(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_lists(v) for v in value]
    return value
