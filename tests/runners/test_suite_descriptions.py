"""The shipped suites' descriptions say what the suites hold: the experiments they name and, for the
smoke suite, the methods it leaves out."""

import re

from shapeuq.core.registry import METHODS
from shapeuq.runners.suite import SUITES_DIR, load_suite


def parts(text):
    """'a, b and c' -> ['a', 'b', 'c']."""
    return [p.strip() for p in re.split(r",| and ", text) if p.strip()]


def test_the_default_suite_names_its_experiments(discovered):
    suite = load_suite("default")
    listed = re.search(r"^(\w+) experiments \(([^)]*)\)", suite.description)
    experiments = list(dict.fromkeys(c.experiment for c in suite.cells))
    assert parts(listed.group(2)) == experiments
    assert listed.group(1) == ["one", "two", "three", "four", "five", "six", "seven", "eight", "nine",
                               "ten"][len(experiments) - 1]
    assert suite.description in (SUITES_DIR / "default.toml").read_text().splitlines()[0]  # the comment says the same


def test_the_smoke_suite_names_what_it_leaves_out(discovered):
    smoke, default = load_suite("smoke"), load_suite("default")
    found = re.search(r"the experiments of the default suite but (\w+) \(([^)]*)\), with every method but (.+?), once",
                      smoke.description)
    experiments = list(dict.fromkeys(c.experiment for c in smoke.cells))
    assert parts(found.group(2)) == experiments
    assert set(experiments) | {found.group(1)} == {c.experiment for c in default.cells}
    methods = {c.method for c in smoke.cells}
    shipped = {m for m in METHODS.names() if METHODS.get(m).__module__.startswith("shapeuq.")}
    assert set(parts(found.group(3))) == shipped - methods


def test_the_control_suite_has_replicates_for_power_and_rows_it_must_reject(discovered):
    from collections import Counter

    control = load_suite("control")
    assert {c.experiment for c in control.cells} == {"wellspecified"}
    per_row = Counter(c.method_label for c in control.cells)
    assert min(per_row.values()) >= 100 and len(set(per_row.values())) == 1  # every row on the same replicates
    spreads = {c.params.get("spread", 1.0) for c in control.cells if c.method == "nuts-numpyro-warm"}
    assert spreads == {1.0, 0.8, 1.25}
    assert "laplace" in {c.method for c in control.cells}  # the paper's equal-weight mixture, which it must reject
