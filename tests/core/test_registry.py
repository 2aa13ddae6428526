"""core.registry: duplicates name both places, unknown names suggest close ones, metric specs."""

import pytest

from shapeuq.core.registry import MetricSpec, Registry, RegistryError, missing_requirements


def test_duplicate_names_both_places():
    reg = Registry("widget")

    @reg("a")
    class A:
        name = ""

    assert A.name == "a" and reg.get("a") is A
    with pytest.raises(RegistryError) as err:
        reg.add("a", object(), where="other.py:3")
    assert "duplicate widget name 'a'" in str(err.value)
    assert __file__ in str(err.value) and "other.py:3" in str(err.value)
    reg.add("a", A)  # the same definition again (a re-import) is fine
    assert len(reg) == 1


def test_unknown_name_suggests_and_lists():
    reg = Registry("method")
    for name in ("nuts-pyro", "nuts-numpyro", "laplace"):
        reg.add(name, name, where=name)
    with pytest.raises(RegistryError) as err:
        reg.get("nuts-pyr")
    assert "Did you mean 'nuts-pyro'" in str(err.value)
    assert "Known: laplace, nuts-numpyro, nuts-pyro" in str(err.value)
    with pytest.raises(RegistryError, match="non-empty strings"):
        reg.add("", 1)
    assert list(reg) == ["laplace", "nuts-numpyro", "nuts-pyro"] and "laplace" in reg
    reg.remove("laplace")
    assert "laplace" not in reg


def test_metric_spec_header_and_direction():
    assert MetricSpec("chamfer", "mm", "lower").header == "chamfer [mm] ↓"
    assert MetricSpec("ess", "", "higher").header == "ess ↑"
    assert MetricSpec("ac", "", "target:0").header == "ac →0"
    with pytest.raises(ValueError, match="direction must be"):
        MetricSpec("x", "", "up")


def test_missing_requirements():
    assert missing_requirements(("json", "shapeuq_surely_missing_mod", "os.path")) == ["shapeuq_surely_missing_mod"]
