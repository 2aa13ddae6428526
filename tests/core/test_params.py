"""core.params: declared rules, the one coercer, and its errors for a method and a scenario parameter."""

from dataclasses import dataclass

import pytest

from shapeuq.core.params import ParamError, Rule, coerce, constraints, dataclass_specs, function_specs, param
from shapeuq.core.types import Method


class Tool(Method):
    name = "tool"

    @dataclass(frozen=True)
    class Params:
        mode: str = param("fast", choices=("fast", "exact"), doc="how it solves")
        steps: int = param(10, minimum=1)
        rate: float = param(0.5, above=0.0, below=1.0)
        scale: float | None = param(None, above=0.0)
        dims: tuple = (1, 2)

    def fit(self, observation, context):
        raise RuntimeError


class ExactTool(Tool):
    @dataclass(frozen=True)
    class Params(Tool.Params):
        mode: str = "exact"  # a new default keeps the base's rule


@pytest.mark.parametrize("values,message", [
    ({"mode": "slow"}, "parameter 'mode' of 'tool' must be one of fast, exact, got 'slow' (how it solves)"),
    ({"steps": 0}, "parameter 'steps' of 'tool' must be >= 1, got 0"),
    ({"rate": 1.0}, "parameter 'rate' of 'tool' must be > 0.0 and < 1.0, got 1.0"),
    ({"scale": -2}, "parameter 'scale' of 'tool' must be > 0.0, got -2"),
    ({"steps": 2.5}, "parameter 'steps' of 'tool' must be an integer, got 2.5"),
    ({"dims": 3}, "parameter 'dims' of 'tool' must be a list, got 3"),
    ({"mod": "fast"}, "unknown parameter(s) mod for method 'tool'; allowed: mode, steps, rate, scale, dims"),
])
def test_method_param_errors_name_parameter_value_and_allowed(values, message):
    with pytest.raises(ParamError) as err:
        Tool.make_params(values, where="suite.toml")
    assert str(err.value) == f"suite.toml: {message}"


def test_values_are_typed_like_defaults_and_rules_inherited():
    p = Tool.make_params({"steps": 3.0, "dims": [3, 4], "scale": 2})
    assert p == Tool.Params(steps=3, dims=(3, 4), scale=2.0) and isinstance(p.steps, int)
    assert ExactTool.make_params({}).mode == "exact"
    with pytest.raises(ParamError, match="must be one of fast, exact, got 'slow'"):
        ExactTool.make_params({"mode": "slow"})
    assert [s.rule for s in dataclass_specs(ExactTool.Params)] == [s.rule for s in dataclass_specs(Tool.Params)]


def test_params_built_in_code_are_checked_when_the_method_is_made():
    with pytest.raises(ParamError, match="parameter 'steps' of 'tool' must be >= 1, got 0"):
        Tool(Tool.Params(steps=0))


@constraints(level=Rule(minimum=1, maximum=5), kinds=Rule(choices=(0, 1, "a")))
def _scenario(shape, rng, level: int = 1, kinds: list = [0], noisy: bool = False):  # noqa: B006
    return None


@pytest.mark.parametrize("values,message", [
    ({"level": 6}, "parameter 'level' of 'toy' must be >= 1 and <= 5, got 6"),
    ({"level": "two"}, "parameter 'level' of 'toy' must be an integer, got 'two'"),
    ({"kinds": [1, True]}, "parameter 'kinds' of 'toy' must list only values among 0, 1, a, got True"),
    ({"noisy": 1}, "parameter 'noisy' of 'toy' must be true or false, got 1"),
    ({"colour": 1}, "unknown parameter(s) colour for scenario 'toy'; allowed: level, kinds, noisy"),
])
def test_scenario_param_errors(values, message):
    with pytest.raises(ParamError) as err:
        coerce(function_specs(_scenario, skip=2), values, owner="toy", kind="scenario")
    assert str(err.value) == message


def test_scenario_defaults_filled_in():
    out = coerce(function_specs(_scenario, skip=2), {"level": 2.0}, owner="toy", kind="scenario")
    assert out == {"level": 2, "kinds": [0], "noisy": False} and isinstance(out["level"], int)


def test_constraints_take_rules_only():
    with pytest.raises(TypeError, match="must be a Rule"):
        constraints(level={"min": 1})
