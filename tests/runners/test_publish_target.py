"""`shapeuq publish` writes beside the results store unless asked for the checkout (`--into-repo`)."""

import pytest
from harness_helpers import toy_suite

import shapeuq.cli as cli
from shapeuq.cli import main
from shapeuq.publisher.findings import FINDINGS_BEGIN, FINDINGS_END


def test_publish_writes_into_the_results_folder_and_into_the_repo_only_when_asked(discovered, tmp_path, monkeypatch):
    results = tmp_path / "results"
    args = ["--plugin", "shapeuq_testplugin", "--results", str(results)]
    assert main(["run", str(toy_suite(tmp_path, ['method = "toy-mean"'])), "--quiet", "--jobs", "1", *args]) == 0
    checkout = tmp_path / "checkout"
    (checkout / "leaderboard").mkdir(parents=True)
    readme = checkout / "README.md"
    readme.write_text(f"# project\n{FINDINGS_BEGIN}\nold\n{FINDINGS_END}\n")
    monkeypatch.setattr(cli, "CHECKOUT", checkout)
    monkeypatch.chdir(checkout)  # a user's run from inside the checkout leaves it as it is
    assert main(["publish", "--no-figures", *args]) == 0
    assert (results / "leaderboard" / "toy.csv").is_file() and (results / "leaderboard" / "index.html").is_file()
    assert not (checkout / "leaderboard" / "toy.csv").exists() and "old" in readme.read_text()
    assert main(["publish", "--no-figures", "--into-repo", *args]) == 0  # the maintainer's step
    assert (checkout / "leaderboard" / "toy.csv").is_file() and "old" not in readme.read_text()
    assert main(["publish", "--into-repo", "--out", str(tmp_path / "x"), *args]) == 2


def test_make_bench_publishes_beside_the_store_and_make_publish_into_the_repo():
    from pathlib import Path

    text = (Path(cli.__file__).parent / "Makefile").read_text()
    bench = text.split("\nbench:")[1].split("\n\n")[0]
    publish = text.split("\npublish:")[1].split("\n\n")[0]
    assert "shapeuq run default" in bench and "publish --suite default" in bench and "--into-repo" not in bench
    assert "--into-repo" in publish and "shapeuq run" not in publish
