"""Fuzzing the TOML configuration loader with random, truncated and mistyped configurations.

Every input must end either in a :class:`~ioc.app.config.Config` or in a
:class:`~ioc.app.config.ConfigError` (an ``IOCError``) naming the key, never in another exception,
within the budget of ``budget.py``. The seeds are the shipped configurations of
``demos/configs`` (experiment and alignment files). Each test runs a subset by default and ten
times as many cases under ``-m slow``.
"""

from __future__ import annotations

import copy
import datetime
import math
import os
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ioc.app import config
from ioc.app.config import Config, ConfigError
from ioc.app.experiment import _settings
from ioc.errors import IOCError
from tests.fuzz.budget import SCALES, case


def fuzz(examples: int):
    """Hypothesis settings of a fuzz test: ``examples`` cases, the same ones every run."""
    return settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow],
    )


CONFIGS = Path(__file__).resolve().parents[2] / "demos" / "configs"
TEXT = (CONFIGS / "arm_fit.toml").read_text()
RAW = tomllib.loads(TEXT)
SEEDS = [tomllib.loads((CONFIGS / name).read_text())
         for name in ("arm_fit.toml", "compare_learners.toml")]  # fmt: skip
ALIGN_TEXT = (CONFIGS / "align_letters.toml").read_text()
TARGET = "config loader"


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_config")


def load_or_error(load, *args, **kwargs):
    """The Config, or the ConfigError raised, as one budgeted case; anything else fails."""
    with case(TARGET) as outcome:
        try:
            result = load(*args, **kwargs)
        except ConfigError as error:
            assert isinstance(error, IOCError) and str(error).strip()
            assert "\n" not in str(error).strip(), repr(str(error))
            outcome.refused()
            return error
        outcome.result()
        return result


def test_config_error_is_an_ioc_error():
    assert issubclass(ConfigError, IOCError) and issubclass(ConfigError, ValueError)
    assert isinstance(config.parse(copy.deepcopy(RAW)), Config)


@pytest.mark.parametrize("scale", SCALES)
def test_truncated_files_load_or_are_refused(folder, scale):
    @fuzz(40 * scale)
    @given(cut=st.integers(0, len(TEXT.encode()) - 1), align=st.booleans())
    def check(cut, align):
        path = folder / "truncated.toml"
        text = ALIGN_TEXT if align else TEXT
        path.write_bytes(text.encode()[: cut % len(text.encode())])
        load_or_error(config.load_align if align else config.load, path)

    check()


RANDOM = st.one_of(
    st.binary(max_size=300),
    st.text(max_size=300),
    st.binary(max_size=100).map(lambda b: TEXT.encode() + b),
    st.integers(1, 3000).map(lambda n: "x = " + "[" * n),
    st.integers(1, 3000).map(lambda n: "x = " + "[" * n + "]" * n),
    st.integers(1, 3000).map(lambda n: "x = " + "{a = " * n + "1" + "}" * n),
)


@pytest.mark.parametrize("scale", SCALES)
def test_random_text_and_bytes_are_refused(folder, scale):
    @fuzz(40 * scale)
    @given(raw=RANDOM)
    def check(raw):
        path = folder / "random.toml"
        path.write_bytes(raw if isinstance(raw, bytes) else raw.encode("utf-8", "surrogatepass"))
        assert isinstance(load_or_error(config.load, path), ConfigError | Config)

    check()


def test_special_files_are_refused_without_blocking(folder):
    """A FIFO as the config blocked forever; /dev/zero read without limit."""
    fifo = folder / "fifo.toml"
    os.mkfifo(fifo)
    for path in (fifo, "/dev/zero", "/dev/urandom"):
        assert isinstance(load_or_error(config.load, path), ConfigError)
        assert isinstance(load_or_error(config.load_align, path), ConfigError)


def test_invalid_utf8_and_folders_are_config_errors(folder):
    path = folder / "latin1.toml"
    path.write_bytes(TEXT.encode() + b"\n# caf\xe9\n")
    with pytest.raises(ConfigError, match="not UTF-8"):
        config.load(path)
    with pytest.raises(ConfigError, match="is a folder; expected a regular file"):
        config.load(folder)
    with pytest.raises(ConfigError, match="nested too deeply"):
        path.write_text("x = " + "[" * 5000 + "]" * 5000)
        config.load(path)


TOML_VALUES = st.recursive(
    st.one_of(
        st.booleans(),
        st.integers(-(2**63), 2**63 - 1),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=10),
        st.sampled_from(["ilqr", "dlm", "planar_arm", "nope", "control_effort", "jerk", "rk4"]),
        st.just(datetime.date(2024, 1, 1)),
        st.just(datetime.datetime(2024, 1, 1, 12, 0)),
    ),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=3)
    ),
    max_leaves=10,
)
SMALL = st.one_of(st.integers(-3, 5), st.floats(-3, 5), st.booleans(), st.text(max_size=4))


def paths(raw):
    """Every (table, key) pair of a parsed configuration, for the mutations to pick from."""
    out = []

    def walk(table):
        for key, value in table.items():
            out.append((table, key))
            if isinstance(value, dict):
                walk(value)
            elif isinstance(value, list):
                for item in value:
                    if isinstance(item, dict):
                        walk(item)

    walk(raw)
    return out


@st.composite
def mutated(draw):
    """A shipped configuration with one to three wrong types, missing or extra keys."""
    raw = copy.deepcopy(draw(st.sampled_from(SEEDS)))
    for _ in range(draw(st.integers(1, 3))):
        table, key = draw(st.sampled_from(paths(raw)))
        action = draw(st.sampled_from(["value", "drop", "extra", "number"]))
        if action == "value":
            # robot_options go to the robot's builder as they are: keep their sizes small.
            within_options = table is raw.get("robot_options")
            table[key] = draw(SMALL if within_options else TOML_VALUES)
        elif action == "drop":
            table.pop(key)
        elif action == "extra":
            table[draw(st.sampled_from(["speed", "nam", "weights", "q", "method", "x"]))] = 1
        else:
            table[key] = draw(
                st.sampled_from([0, -1, 1, 0.0, -0.5, math.nan, math.inf, 2**63 - 1, True])
            )
    return raw


@pytest.mark.parametrize("scale", SCALES)
def test_mistyped_configurations_are_refused_naming_the_key(scale):
    @fuzz(80 * scale)
    @given(raw=mutated())
    def check(raw):
        result = load_or_error(config.parse, raw)
        if isinstance(result, Config) and "experiment" in raw:  # the [experiment] table too
            try:
                _settings(result)
            except ConfigError:
                pass

    check()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"dt": "0.1"}, r"dt: expected a number, got str '0.1'"),
        ({"dt": [0.1]}, r"dt: expected a number, got list"),
        ({"dt": math.nan}, r"dt: expected a finite number, got nan"),
        ({"dt": True}, r"dt: expected a number, got bool"),
        ({"horizon": 3.5}, r"horizon: expected a positive integer \(steps\); got 3.5"),
        ({"horizon": "35"}, r"horizon: expected a positive integer"),
        ({"robot": 5}, r"robot: expected a string, got int 5"),
        ({"robot_options": [1]}, r"robot_options: expected a table, got list"),
        ({"integrator": ["rk4"]}, r"integrator: expected a string, got list"),
        ({"x0": {"q": "0.2"}}, r"\[x0\] q: expected a list of numbers, got str"),
        ({"x0": {"q": [0.2, math.inf]}}, r"\[x0\] q\[1\]: expected a finite number, got inf"),
        ({"x0": {"q": [0.2, "a"]}}, r"\[x0\] q\[1\]: expected a number, got str"),
        ({"solver": {"tol": "tight"}}, r"\[solver\]: "),
        ({"solver": "ilqr"}, r"\[solver\]: expected a table, got str"),
        ({"solver": {"method": 1}}, r"\[solver\] method: expected a string, got int"),
        ({"learner": {"max_iter": "many"}}, r"\[learner\] max_iter: expected an integer >= 1"),
        ({"learner": {"tol": -1}}, r"\[learner\] tol: expected a number >= 0"),
        ({"learner": {"fixed": True}}, r"\[learner\] fixed: expected a feature label or index"),
        ({"learner": {"method": ["dlm"]}}, r"\[learner\] method: expected a string, got list"),
        ({"output": 3}, r"\[output\]: expected a table, got int"),
        ({"features": {}}, r"features: expected a non-empty list"),
    ],
)
def test_wrong_types_name_the_key(change, match):
    with pytest.raises(ConfigError, match=match):
        config.parse({**copy.deepcopy(RAW), **change})


@pytest.mark.parametrize(
    ("feature", "match"),
    [
        ({"name": 3, "weight": 1.0}, r"features\[0\] name: expected a string, got int"),
        ({"name": "jerk", "weight": 1.0}, r"features\[0\] \('jerk'\): unknown feature 'jerk'"),
        ({"name": "control_effort", "weight": "1"}, r"features\[0\] weight: expected a number"),
        ({"name": "control_effort", "weight": 1.0, "params": 2}, r"features\[0\] params: expected"),
        ({"name": "control_effort", "weight": 1.0, "label": 2}, r"features\[0\] label: expected"),
        ({"name": "control_effort"}, r"features\[0\]: needs 'name' and 'weight'"),
        ({"name": "control_effort", "weight": 1.0, "gain": 2}, r"unknown key 'gain' in features"),
    ],
)
def test_wrong_features_name_the_feature(feature, match):
    with pytest.raises(ConfigError, match=match):
        config.parse({**copy.deepcopy(RAW), "features": [feature]})


def test_huge_robot_sizes_are_refused_before_building():
    raw = copy.deepcopy(RAW)
    raw["robot_options"]["n_links"] = 2**63 - 1
    with pytest.raises(ConfigError, match="robot_options n_links: 9223372036854775807 exceeds"):
        config.parse(raw)
