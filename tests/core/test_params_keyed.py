"""A parameter declared keyed="non-default" joins a cell key only when it differs from its default."""

import dataclasses

import pytest

from shapeuq.core.params import key_values, param


@dataclasses.dataclass(frozen=True)
class Base:
    steps: int = param(10, minimum=1)
    bound: float = param(10.0, above=0.0, keyed="non-default")


@dataclasses.dataclass(frozen=True)
class Child(Base):
    bound: float = 20.0  # a redeclared default keeps the base's mark


def test_non_default_field_is_left_out_at_its_default_only():
    assert key_values(Base()) == {"steps": 10}
    assert key_values(Base(steps=3)) == {"steps": 3}
    assert key_values(Base(bound=40.0)) == {"steps": 10, "bound": 40.0}


def test_subclass_default_is_the_default_that_counts():
    assert key_values(Child()) == {"steps": 10}
    assert key_values(Child(bound=10.0)) == {"steps": 10, "bound": 10.0}


def test_unknown_mark_is_refused():
    with pytest.raises(ValueError, match="keyed='sometimes'"):
        param(1, keyed="sometimes")


def test_suite_key_ignores_zeta2_max_at_its_default_and_keys_a_wider_bound():
    from shapeuq.methods.laplace import LaplaceParams

    at_default = key_values(LaplaceParams())
    assert "zeta2_max" not in at_default
    assert at_default == {k: v for k, v in dataclasses.asdict(LaplaceParams()).items() if k not in ("zeta2_max", "spread")}
    assert key_values(LaplaceParams(zeta2_max=40.0))["zeta2_max"] == 40.0
