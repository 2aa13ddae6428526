"""Parameters declared once (default, allowed choices, range) and the one coercer that checks them.

A method's parameters are the fields of its frozen dataclass `Params`; a field declared with
`param(default, choices=..., minimum=..., ...)` carries its `Rule` in the field's metadata, and a
subclass that only changes a default (`units: str = "distance"`) keeps the rule of the base's field.
A scenario's parameters are its keyword defaults, with rules attached by `@constraints(name=Rule(...))`.
Both go through `coerce` (a suite's values: unknown keys, wrong types, values outside the rule) and
`check_values` (values built in code: the rules only), whose errors name the parameter, the value
and what is allowed. Cross-field rules stay in `Params.validate()`.
"""

from __future__ import annotations

import dataclasses
import inspect
import numbers
from dataclasses import dataclass
from typing import Any, Callable

RULE_KEY = "shapeuq.rule"
KEYED_KEY = "shapeuq.keyed"
KEYED = ("always", "non-default")  # when a field joins a cell key: always, or only when it differs from its default
MISSING = dataclasses.MISSING


class ParamError(ValueError):
    """A parameter value is refused; the message names the parameter, the value and what is allowed."""


@dataclass(frozen=True)
class Rule:
    """Allowed values of one parameter: `choices` (for a list value: each element) and bounds,
    inclusive (`minimum`, `maximum`) or strict (`above`, `below`); `doc` says what the parameter
    means and is added to the error. None is always allowed (an optional parameter left unset)."""

    choices: tuple | None = None
    minimum: float | None = None
    maximum: float | None = None
    above: float | None = None
    below: float | None = None
    doc: str = ""

    def problem(self, value: Any) -> str | None:
        """What is wrong with `value` ("must be ..., got ..."), or None if it is allowed."""
        if value is None:
            return None
        if self.choices is not None:
            allowed = ", ".join(map(str, self.choices))
            if isinstance(value, (list, tuple)):
                bad = [v for v in value if not _member(v, self.choices)]
                if bad:
                    return f"must list only values among {allowed}, got {bad[0]!r}"
            elif not _member(value, self.choices):
                return f"must be one of {allowed}, got {value!r}"
        bounds = [(op, b) for op, b in ((">=", self.minimum), (">", self.above), ("<=", self.maximum),
                                        ("<", self.below)) if b is not None]
        if not bounds:
            return None
        wanted = " and ".join(f"{op} {b}" for op, b in bounds)
        if not _is_number(value):
            return f"must be a number {wanted}, got {value!r}"
        if ((self.minimum is not None and value < self.minimum) or (self.above is not None and value <= self.above)
                or (self.maximum is not None and value > self.maximum)
                or (self.below is not None and value >= self.below)):
            return f"must be {wanted}, got {value!r}"
        return None


def param(default: Any, *, choices: tuple | None = None, minimum: float | None = None,
          maximum: float | None = None, above: float | None = None, below: float | None = None,
          doc: str = "", keyed: str = "always") -> Any:
    """A dataclass field with its default and its rule (see `Rule`). keyed="non-default": the field
    joins a cell's key only when it differs from its default (`key_values`), so adding it keeps the
    keys of cells that leave it unset."""
    if keyed not in KEYED:
        raise ValueError(f"param keyed={keyed!r}: choose one of {', '.join(KEYED)}")
    rule = Rule(choices=None if choices is None else tuple(choices), minimum=minimum, maximum=maximum,
                above=above, below=below, doc=doc)
    return dataclasses.field(default=default, metadata={RULE_KEY: rule, KEYED_KEY: keyed})


def key_values(params: Any) -> dict[str, Any]:
    """`dataclasses.asdict(params)` without the keyed="non-default" fields that equal their default."""
    values = dataclasses.asdict(params)
    for f in dataclasses.fields(params):
        marks = (g.metadata.get(KEYED_KEY) for base in type(params).__mro__ if dataclasses.is_dataclass(base)
                 for g in dataclasses.fields(base) if g.name == f.name)
        keyed = next((m for m in marks if m is not None), "always")  # a redeclared default keeps the base's mark
        if keyed == "non-default" and f.default is not MISSING and values[f.name] == f.default:
            del values[f.name]
    return values


def constraints(**rules: Rule) -> Callable:
    """Attach a `Rule` per keyword parameter to a function (`fn.constraints`), e.g. a scenario's."""
    for name, rule in rules.items():
        if not isinstance(rule, Rule):
            raise TypeError(f"constraint on {name!r} must be a Rule, got {type(rule).__name__}")

    def deco(fn):
        fn.constraints = rules
        return fn
    return deco


@dataclass(frozen=True)
class Spec:
    """One parameter: its name, default (MISSING if required) and rule (None: any value of its type)."""

    name: str
    default: Any
    rule: Rule | None = None


def dataclass_specs(cls: type) -> list[Spec]:
    """The parameters of a dataclass, in field order; a field without a rule takes that of the same
    field in the nearest dataclass base that declares one."""
    out = []
    for f in dataclasses.fields(cls):
        rule = f.metadata.get(RULE_KEY)
        for base in cls.__mro__[1:]:
            if rule is not None:
                break
            if dataclasses.is_dataclass(base):
                rule = next((g.metadata.get(RULE_KEY) for g in dataclasses.fields(base) if g.name == f.name), None)
        default = f.default if f.default_factory is MISSING else f.default_factory()
        out.append(Spec(f.name, default, rule))
    return out


def function_specs(fn: Callable, skip: int) -> list[Spec]:
    """The keyword parameters of `fn` after its first `skip` arguments, with its `@constraints`."""
    rules = getattr(fn, "constraints", {})
    params = list(inspect.signature(fn).parameters.values())[skip:]
    return [Spec(p.name, MISSING if p.default is inspect.Parameter.empty else p.default, rules.get(p.name))
            for p in params if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)]


def coerce(specs: list[Spec], values: dict[str, Any], *, owner: str, kind: str, where: str = "") -> dict[str, Any]:
    """All parameters (defaults filled in) from `values`, typed like their defaults (an integral float
    for an int becomes an int, a number for a float a float, a list for a tuple a tuple).

    Refuses unknown keys, missing required ones, values of the wrong type and values outside their
    rule with a ParamError: "<where>: parameter 'x' of '<owner>' must be ..., got ...".
    """
    loc = f"{where}: " if where else ""
    names = [s.name for s in specs]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ParamError(f"{loc}unknown parameter(s) {', '.join(unknown)} for {kind} {owner!r}; "
                         f"allowed: {', '.join(names) or '(none)'}")
    out = {}
    for spec in specs:
        if spec.name not in values:
            if spec.default is MISSING:
                raise ParamError(f"{loc}parameter {spec.name!r} of {owner!r} is required")
            out[spec.name] = spec.default
            continue
        val, problem = _typed(spec.default, values[spec.name])
        if problem is None and spec.rule is not None:
            problem = spec.rule.problem(val)
        if problem is not None:
            raise _error(loc, spec, owner, problem)
        out[spec.name] = val
    return out


def check_values(specs: list[Spec], values: dict[str, Any], *, owner: str, where: str = "") -> None:
    """Check values built in code (no type coercion) against their rules; the errors of `coerce`."""
    loc = f"{where}: " if where else ""
    for spec in specs:
        problem = spec.rule.problem(values.get(spec.name)) if spec.rule is not None else None
        if problem is not None:
            raise _error(loc, spec, owner, problem)


def _error(loc: str, spec: Spec, owner: str, problem: str) -> ParamError:
    doc = f" ({spec.rule.doc})" if spec.rule is not None and spec.rule.doc else ""
    return ParamError(f"{loc}parameter {spec.name!r} of {owner!r} {problem}{doc}")


def _typed(default: Any, val: Any) -> tuple[Any, str | None]:
    """(`val` converted to the type of `default`, None) or (val, what is wrong). A None default or
    value is not typed."""
    if default is MISSING or default is None or val is None:
        return val, None
    if isinstance(default, bool):
        return (val, None) if isinstance(val, bool) else (val, f"must be true or false, got {val!r}")
    if isinstance(default, numbers.Real):
        if not _is_number(val):
            return val, f"must be {'an integer' if isinstance(default, numbers.Integral) else 'a number'}, got {val!r}"
        if isinstance(default, numbers.Integral):
            if not float(val).is_integer():
                return val, f"must be an integer, got {val!r}"
            return int(val), None
        return float(val), None
    if isinstance(default, str):
        return (val, None) if isinstance(val, str) else (val, f"must be a string, got {val!r}")
    if isinstance(default, (tuple, list)):
        if not isinstance(val, (tuple, list)):
            return val, f"must be a list, got {val!r}"
        return type(default)(val), None
    return val, None


def _is_number(val: Any) -> bool:
    return isinstance(val, numbers.Real) and not isinstance(val, bool)


def _member(val: Any, choices: tuple) -> bool:
    """`val in choices`, except that true/false never stand for 1/0."""
    return any(val == c and isinstance(val, bool) == isinstance(c, bool) for c in choices)
