"""Suite validation (errors name file, key and allowed values), expansion, cell keys and seeds."""

import dataclasses

import pytest
from harness_helpers import TOY_SUITE, toy_suite

from shapeuq.core.registry import METHODS
from shapeuq.runners.suite import SuiteError, load_suite, suite_names


def test_toy_suite_expands_to_grid(discovered):
    suite = load_suite(str(TOY_SUITE))
    labels = {c.method_label for c in suite.cells}
    assert "toy-mean-sweep[jitter=0.0]" in labels and "toy-mean-sweep[jitter=1.0]" in labels
    assert len(suite.cells) == 12 * 2  # 12 method variants x 2 test shapes x 1 scenario x 1 repetition
    sweep = [c for c in suite.cells if c.method_label == "toy-mean-sweep[jitter=1.0]"][0]
    assert sweep.params == {"jitter": 1.0, "sleep_s": 0.0}
    assert sweep.scenario_params == {"n": 6, "sigma": 0.5}
    assert sweep.metrics == ("toy-error", "toy-uncovered")
    assert sweep.modules[-1] == "shapeuq_testplugin"


def test_keys_are_stable_and_depend_on_definition(discovered, tmp_path, monkeypatch):
    a = load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"'], reps=2)))
    b = load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"'], reps=2)))
    assert [c.key for c in a.cells] == [c.key for c in b.cells]
    assert len({c.key for c in a.cells}) == 4
    # the timeout is not part of the definition; the method's code version is
    c = load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"'], reps=2, timeout_s=99)))
    assert [x.key for x in c.cells] == [x.key for x in a.cells]
    monkeypatch.setattr(METHODS.get("toy-mean"), "version", "2")
    d = load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"'], reps=2)))
    assert not {x.key for x in d.cells} & {x.key for x in a.cells}


def test_observation_seed_shared_across_methods_method_seed_not(discovered, tmp_path):
    suite = load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"', 'method = "toy-truth"'])))
    mean, truth = ([c for c in suite.cells if c.method == m and c.shape == "s0"][0] for m in ("toy-mean", "toy-truth"))
    assert mean.observation_rng().integers(1 << 62) == truth.observation_rng().integers(1 << 62)
    assert mean.method_seed() != truth.method_seed()
    assert mean.method_seed() == dataclasses.replace(mean).method_seed()
    other_rep = dataclasses.replace(mean, repetition=1)
    assert other_rep.observation_rng().integers(1 << 62) != mean.observation_rng().integers(1 << 62)


def refused(path, *parts: str) -> None:
    """load_suite(path) raises a SuiteError whose message names the file and contains every part."""
    with pytest.raises(SuiteError) as err:
        load_suite(str(path))
    msg = str(err.value)
    assert str(path) in msg, msg
    for part in parts:
        assert part in msg, msg


def refused_edit(tmp_path, old: str, new: str, *parts: str) -> None:
    """The toy suite (one method) with its first `old` replaced by `new` is refused naming every part."""
    path = toy_suite(tmp_path, ['method = "toy-mean"'])
    path.write_text(path.read_text().replace(old, new, 1))
    refused(path, *parts)


@pytest.mark.parametrize("old,new,message", [
    ("seed = 3", "seed = 3\nbogus = 1", "top level: unknown key(s) bogus; allowed: name, description"),
    ("seed = 3", "seed = -1", "seed: must be an integer >= 0"),
    ("timeout_s", "timeout = 3\ntimeout_s", "[defaults]: unknown key(s) timeout; allowed: timeout_s"),
    ('dataset = "toy"', 'dataset = "toys"', "dataset: unknown dataset 'toys'; allowed: "),
])
def test_top_level_errors(discovered, tmp_path, old, new, message):
    refused_edit(tmp_path, old, new, message)


@pytest.mark.parametrize("entry,message", [
    ('method = "toy-meen"', "unknown method 'toy-meen'; allowed: "),
    ('method = "toy-mean"\nparams = { jiter = 1 }', "unknown parameter(s) jiter for method 'toy-mean'; allowed: jitter, sleep_s"),
    ('method = "toy-mean"\nparams = { jitter = "big" }', "parameter 'jitter' of 'toy-mean' must be a number"),
    ('method = "toy-mean"\nsweep = { jitter = 1 }', "sweep.jitter: must be a non-empty list"),
    ('method = "toy-mean"\ncolour = "red"', "unknown key(s) colour; allowed: method, label, params, sweep, timeout_s"),
    ('label = "x"', "needs a 'method' key"),
])
def test_method_entry_errors(discovered, tmp_path, entry, message):
    refused(toy_suite(tmp_path, [entry]), message, "[experiments.toy].methods[0]")


def test_per_method_timeout_overrides_the_experiment(discovered, tmp_path):
    suite = load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"\ntimeout_s = 30', 'method = "toy-truth"'])))
    assert {c.method: c.timeout_s for c in suite.cells} == {"toy-mean": 30.0, "toy-truth": 4.0}
    with pytest.raises(SuiteError, match=r"methods\[0\].timeout_s: must be a positive number"):
        load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"\ntimeout_s = 0'])))


def test_duplicate_labels_and_empty_experiment(discovered, tmp_path):
    with pytest.raises(SuiteError, match="method label.* toy-mean used twice"):
        load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"', 'method = "toy-mean"\nparams = {jitter = 2}'])))
    with pytest.raises(SuiteError, match="lists no methods"):
        load_suite(str(toy_suite(tmp_path, [])))


@pytest.mark.parametrize("shapes,message", [
    ('"validation"', "unknown split 'validation'; give one of train, test, all"),
    ('["s0", "zz"]', "unknown shape id(s) zz in dataset 'toy'; allowed: t0, t1, s0, s1"),
    ("3", "must be a split"),
])
def test_shape_errors(discovered, tmp_path, shapes, message):
    with pytest.raises(SuiteError) as err:
        load_suite(str(toy_suite(tmp_path, ['method = "toy-mean"'], shapes=shapes)))
    assert message in str(err.value) and "shapes" in str(err.value)


def test_scenario_and_experiment_errors(discovered, tmp_path):
    points = 'scenario = "toy-points"'
    refused_edit(tmp_path, points, points + '\nparams = { m = 3 }',
                 "unknown parameter(s) m for scenario 'toy-points'; allowed: n, sigma")
    refused_edit(tmp_path, points, points + '\nparams = { n = "six" }',
                 "params: parameter 'n' of 'toy-points' must be an integer")
    refused_edit(tmp_path, "repetitions = 1", "repetitions = 0", "repetitions: must be an integer >= 1")
    refused_edit(tmp_path, "timeout_s = 4", 'timeout_s = "long"', "timeout_s: must be a positive number")
    path = toy_suite(tmp_path, ['method = "toy-mean"'])
    text = path.read_text()
    path.write_text(text.replace("[experiments.toy]", "[experiments.toyy]").replace("experiments.toy.", "experiments.toyy."))
    with pytest.raises(SuiteError, match="unknown experiment 'toyy'; allowed: .*toy"):
        load_suite(str(path))
    path.write_text(text + "[\n")
    refused(path, "not valid TOML")


def test_unknown_suite_name_lists_the_known_ones(discovered):
    with pytest.raises(SuiteError, match="unknown suite 'nope'; choose one of"):
        load_suite("nope")


def test_select_filters_and_rejects_unknown(discovered):
    suite = load_suite(str(TOY_SUITE))
    assert {c.method for c in suite.select(methods=["toy-truth"])} == {"toy-truth"}
    assert {c.method_label for c in suite.select(methods=["toy-mean-sweep[jitter=0.0]"])} == {"toy-mean-sweep[jitter=0.0]"}
    with pytest.raises(SuiteError, match="--methods nope"):
        suite.select(methods=["nope"])
    with pytest.raises(SuiteError, match="--only nope: not in suite 'toy'; its experiments are toy"):
        suite.select(only=["nope"])


@pytest.mark.parametrize("name", ["smoke", "default", "paper"])
def test_shipped_suites_validate(discovered, name):
    assert name in suite_names()
    suite = load_suite(name)
    assert suite.name == name
    assert not [c for c in suite.cells if c.method.startswith("toy-")]


def test_reconstruction_runs_every_builtin_metric_but_no_plugin_metric(discovered):
    from shapeuq.core.registry import EXPERIMENTS, METRIC_FUNCTIONS

    names = EXPERIMENTS.get("reconstruction").metric_names()
    assert "toy-error" not in names and "toy-error" in METRIC_FUNCTIONS
    assert set(names) == {n for n in METRIC_FUNCTIONS.names()
                          if METRIC_FUNCTIONS.get(n).__module__.startswith("shapeuq.metrics")}


# --- the key covers everything that produced a row ------------------------------------------------
def _keys(path):
    return [c.key for c in load_suite(str(path)).cells]


def test_key_covers_metric_names_and_options(discovered, tmp_path, monkeypatch):
    from shapeuq.core.registry import EXPERIMENTS

    path = toy_suite(tmp_path, ['method = "toy-mean"'])
    base = _keys(path)
    assert _keys(path) == base  # unchanged: reused
    cell = load_suite(str(path)).cells[0]
    assert cell.definition()["metrics"] == {"toy-error": {"scale": 2.0}, "toy-uncovered": {}}
    exp = EXPERIMENTS.get("toy")
    monkeypatch.setitem(exp.metric_options, "toy-error", {"scale": 3.0})
    option = _keys(path)
    assert not set(option) & set(base)
    monkeypatch.setitem(exp.metric_options, "toy-error", {"scale": 2.0})
    assert _keys(path) == base
    # a default of the metric function counts like an option the experiment sets
    monkeypatch.setitem(exp.metric_options, "toy-error", {"scale": 1.0})
    explicit = _keys(path)
    monkeypatch.delitem(exp.metric_options, "toy-error")  # toy_error's own default: scale = 1.0
    assert _keys(path) == explicit != base
    monkeypatch.setitem(EXPERIMENTS._items, "toy", dataclasses.replace(exp, metrics=("toy-error",),
                                                                        metric_options={"toy-error": {"scale": 2.0}}))
    assert not set(_keys(path)) & set(base)


def test_key_covers_atlas_content_and_dataset_version(discovered, tmp_path, monkeypatch):
    import shutil

    from shapeuq.core.registry import DATASETS
    from shapeuq.methods.deepsdf.atlas import CHECKPOINT_DIR

    atlas = tmp_path / "mine.safetensors"
    shutil.copy(CHECKPOINT_DIR / "tiny.safetensors", atlas)
    path = toy_suite(tmp_path, ['method = "toy-mean"'], extra=f'atlas = "{atlas}"')
    base = _keys(path)
    assert _keys(path) == base
    cell = load_suite(str(path)).cells[0]
    assert cell.atlas == str(atlas) and len(cell.atlas_sha256) == 64
    shutil.copy(CHECKPOINT_DIR / "default.safetensors", atlas)  # another atlas at the same path
    replaced = _keys(path)
    assert not set(replaced) & set(base)
    assert load_suite(str(path)).cells[0].atlas_sha256 != cell.atlas_sha256
    assert cell.dataset_version == "unversioned"  # the toy dataset has no `version`
    monkeypatch.setattr(DATASETS.get("toy"), "version", "2", raising=False)
    assert not set(_keys(path)) & set(replaced)
    assert load_suite(str(path)).cells[0].dataset_version == "2"


def test_shipped_dataset_has_a_version_in_the_key(discovered):
    from shapeuq.datasets.cohort import COHORT_VERSION

    cell = load_suite("smoke").cells[0]
    assert cell.definition()["dataset_version"] == COHORT_VERSION
    assert len(cell.definition()["atlas_sha256"]) == 64


def test_unknown_atlas_is_refused_at_load(discovered, tmp_path):
    path = toy_suite(tmp_path, ['method = "toy-mean"'], extra='atlas = "defualt"')
    refused(path, "atlas: unknown atlas 'defualt'", "allowed: tiny, default, paper")


@pytest.mark.parametrize("scenario,params,message", [
    ("surface_points", 'normals = "orcale"',
     "params: parameter 'normals' of 'surface_points' must be one of none, oracle, estimated, got 'orcale'"),
    ("surface_points", "n = -3", "parameter 'n' of 'surface_points' must be >= 1, got -3"),
    ("surface_points", "sigma = -0.5", "parameter 'sigma' of 'surface_points' must be >= 0.0, got -0.5"),
    ("surface_points", 'surfaces = ["lv_endo", 7]',
     "parameter 'surfaces' of 'surface_points' must list only values among 0, 1, 2, 3, lv_endo, lv_epi, rv_endo, rv_epi, got 7"),
    ("lv_only", "normal_noise_deg = -1", "parameter 'normal_noise_deg' of 'lv_only' must be >= 0.0"),
    ("sparsity", "level = 6", "parameter 'level' of 'sparsity' must be >= 1 and <= 5, got 6"),
])
def test_scenario_values_are_refused_at_load(discovered, tmp_path, scenario, params, message):
    refused_edit(tmp_path, 'scenario = "toy-points"', f'scenario = "{scenario}"\nparams = {{ {params} }}',
                 message, "scenarios[0]")


def test_scenario_sweep_values_are_checked_and_valid_ones_pass(discovered, tmp_path):
    refused_edit(tmp_path, 'scenario = "toy-points"', 'scenario = "surface_points"\nsweep = { sigma = [0.5, -1.0] }',
                 "parameter 'sigma' of 'surface_points' must be >= 0.0, got -1.0")
    path = toy_suite(tmp_path, ['method = "toy-mean"'])
    path.write_text(path.read_text().replace('scenario = "toy-points"', 'scenario = "surface_points"\n'
                                 'params = { n = 50, sigma = 1.0, normals = "oracle", surfaces = ["lv_endo", 1] }'))
    assert load_suite(str(path)).cells[0].scenario_params["normals"] == "oracle"
