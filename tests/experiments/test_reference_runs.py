"""Reference runs of a suite's posteriors on the tiny atlas: one per distinct posterior, cached by key."""

import numpy as np
import pytest

SUITE = '''name = "refs-tiny"
description = "reference-run machinery on the tiny atlas"
seed = 0
atlas = "tiny"

[defaults]
timeout_s = 600
repetitions = 1
dataset = "synthetic"
shapes = ["test-0", "test-1"]

[experiments.samplers]

[[experiments.samplers.methods]]
method = "laplace"
params = { n_maps = 2, map_steps = 20, samples = 40, n_predictive = 8, prior = "data", likelihood = "sum" }

[[experiments.samplers.methods]]
method = "nuts-numpyro"
label = "nuts (mean likelihood)"
params = { chains = 2, warmup = 10, samples = 10, n_predictive = 8, prior = "data", likelihood = "mean" }

[[experiments.samplers.methods]]
method = "spsr"
params = { grid = 16 }

[[experiments.samplers.scenarios]]
scenario = "surface_points"
params = { n = 60, normals = "oracle" }
'''

# a cheap stand-in for the long NUTS run: the machinery (keys, cache, gate) is what is tested
CHEAP = {"n_maps": 2, "map_steps": 20, "samples": 60}


@pytest.fixture(scope="module")
def suite_cells(tmp_path_factory):
    from shapeuq.runners.discovery import discover
    from shapeuq.runners.suite import load_suite

    discover()
    path = tmp_path_factory.mktemp("refs") / "refs.toml"
    path.write_text(SUITE)
    return load_suite(str(path)).cells


def test_one_reference_per_distinct_posterior(suite_cells):
    from shapeuq.experiments.reference_runs import posterior_of, reference_cells

    assert posterior_of(next(c for c in suite_cells if c.method == "spsr")) is None
    picked = reference_cells(suite_cells, "samplers", shapes=1)
    # laplace (sum) and nuts (mean) on test-0: two posteriors; spsr samples none
    assert sorted(d["likelihood"] for _, d, _ in picked) == ["mean", "sum"]
    assert {c.shape for _, _, c in picked} == {"test-0"}
    assert all(d["zeta2"] == 1.0 and d["prior"] == "data" for _, d, _ in picked)
    both = reference_cells(suite_cells, "samplers", shapes=2)
    assert len(both) == 4 and len({k for k, _, _ in both}) == 4  # another heart: another observation


def test_build_caches_and_gates_references(suite_cells, tmp_path):
    from shapeuq.experiments.reference_runs import accuracy, build_references, reference_cells
    from shapeuq.metrics.reference import ReferenceCache
    from shapeuq.runners.cell import observe

    cache = ReferenceCache(tmp_path / "refs")
    dry = build_references(suite_cells, cache, shapes=1, dry_run=True, log=lambda m: None)
    assert [e["status"] for e in dry] == ["missing", "missing"]
    built = build_references(suite_cells, cache, shapes=1, method="laplace", params=CHEAP, log=lambda m: None)
    # i.i.d. draws in one chain cannot pass the gate (no R-hat): stored, marked unconverged
    assert all(e["status"].startswith("built, unconverged: R-hat unavailable") for e in built)
    again = build_references(suite_cells, cache, shapes=1, method="laplace", params=CHEAP, log=lambda m: None)
    assert [e["status"] for e in again] == ["cached", "cached"]
    key, definition, cell = reference_cells(suite_cells, "samplers", shapes=1)[0]
    draws, info = cache.load(key, definition)
    assert draws.shape == (1, 60, 16) and info["converged"] is False and info["params"]["likelihood"] == definition["likelihood"]
    with pytest.raises(ValueError, match="unconverged"):
        accuracy(cell, observe(cell)[1], np.asarray(draws)[0], cache)


class _ArrayStore:
    """The two things the accuracy table reads from a results store: its folder and its arrays."""

    def __init__(self, root, arrays):
        self.root, self._arrays = root, arrays

    def load_array(self, digest):
        return self._arrays[digest]


def test_accuracy_table_accepts_the_right_row_and_rejects_a_narrow_one(suite_cells, tmp_path):
    from shapeuq.core.status import Status
    from shapeuq.experiments.reference_runs import accuracy_markdown, accuracy_rows, cell_reference_key
    from shapeuq.metrics.reference import ReferenceCache
    from shapeuq.runners.cell import observe

    cell = next(c for c in suite_cells if c.method == "laplace" and c.shape == "test-0")
    key, definition = cell_reference_key(cell, observe(cell)[1])
    rng = np.random.default_rng(0)
    scale = np.linspace(0.5, 2.0, 16)
    ReferenceCache(tmp_path / "references").save(key, definition, rng.normal(size=(8, 500, 16)) * scale,
                                                 {"converged": True, "rhat_max": 1.002, "ess_bulk_min": 3000.0,
                                                  "ess_tail_min": 2500.0,
                                                  "params": {"chains": 8, "warmup": 150, "samples": 500}})
    arrays = {"good": rng.normal(size=(4, 300, 16)) * scale, "narrow": 0.6 * rng.normal(size=(4, 300, 16)) * scale}
    rows = [{"experiment": "samplers", "status": Status.OK, "suite": cell.suite, "key": cell.key, "reference": False,
             "definition": cell.definition(), "scenario_label": cell.scenario_label, "method_label": name,
             "shape": "test-0", "artifacts": {"latent_samples": name}} for name in arrays]
    entries = {e["label"]: e for e in accuracy_rows(rows, _ArrayStore(tmp_path, arrays), "samplers")}
    assert entries["good"]["energy_p"] > 0.05 and 0.85 < entries["good"]["std_ratio_min"]
    assert entries["narrow"]["energy_p"] < 0.01 and entries["narrow"]["std_ratio_max"] < 0.7
    assert entries["reference: second half of its chains"]["energy_p"] > 0.05
    assert entries["reference: second half of its chains, spread x 0.8"]["energy_p"] < 0.01
    table = "\n".join(accuracy_markdown(list(entries.values()), "samplers"))
    assert "| narrow | 1 |" in table and table.count("| 1/1 |") == 3  # narrow, x 0.8, x 1.25
    assert "(1 posterior;" in table and "8 x (150 + 500)" in table and "ESS 2500" in table
