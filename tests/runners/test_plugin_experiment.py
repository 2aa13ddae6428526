"""A plugin experiment gets its own page, figure and findings line from its Presentation alone."""

import pytest


@pytest.fixture(scope="module")
def toy_board(tmp_path_factory):
    from shapeuq.cli import main

    root = tmp_path_factory.mktemp("toyboard")
    (root / "toy.toml").write_text('''name = "toy-board"
description = "a plugin experiment on the leaderboard"
seed = 7
[defaults]
timeout_s = 30
dataset = "toy"
shapes = "test"
[experiments.toy]
[[experiments.toy.methods]]
method = "toy-mean"
[[experiments.toy.methods]]
method = "toy-truth"
[[experiments.toy.scenarios]]
scenario = "toy-points"
params = { n = 6 }
''')
    args = ["--plugin", "shapeuq_testplugin", "--results", str(root / "results")]
    assert main(["run", str(root / "toy.toml"), "--jobs", "1", "--quiet", *args]) == 0
    assert main(["publish", "--out", str(root / "board"), "--no-readme", "--no-surface-maps", *args]) == 0
    return root / "board"


def test_plugin_experiment_has_its_page_figure_and_finding(toy_board):
    page = (toy_board / "toy.md").read_text()
    assert page.startswith("# Toy experiment (a plugin's own page)")
    assert "toy_abs: twice the mean |predicted SDF| at the points." in page
    assert (toy_board / "figures" / "toy_abs.png").stat().st_size > 1000
    assert "![toy_abs](figures/toy_abs.png)" in page
    from shapeuq.publisher.publish import publisher_digest

    assert f"written by code sha256 {publisher_digest()[:12]}" in page  # what tests/leaderboard/test_fresh.py compares
    readme = (toy_board / "README.md").read_text()
    # the toy suite has 2 hearts, fewer than a verdict needs: the line says so and what the check reads
    assert "**toy** — toy errors stay below 20 mm: **not enough hearts (n=2)**" in readme
    assert "the check reads 'agrees': 4 cells" in readme
    assert "Toy experiment (a plugin" in (toy_board / "index.html").read_text()
