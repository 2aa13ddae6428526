"""The README's add-a-method section, typed in literally: its code as my_methods.py and its suite as
my_suite.toml run and publish without an edit."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from shapeuq.runners.store import Store

README = Path(__file__).resolve().parents[2] / "README.md"


def section_blocks(language):
    section = README.read_text().split("## Adding a method", 1)[1].split("\n## ", 1)[0]
    return re.findall(rf"```{language}\n(.*?)```", section, re.S)


@pytest.mark.slow  # two real cells on a synthetic heart: about 20 s on 2 cores
def test_the_readme_method_and_suite_run_as_written(tmp_path):
    code = section_blocks("python")[0]
    suite = next(b for b in section_blocks("toml") if "[experiments." in b)
    (tmp_path / "my_methods.py").write_text(code)
    (tmp_path / "my_suite.toml").write_text(suite)
    for command in (["run", "my_suite.toml", "--plugin", "my_methods", "--quiet"],  # as a user types them,
                    ["publish", "--suite", "my-suite", "--no-figures", "--plugin", "my_methods"]):  # in a fresh process
        done = subprocess.run([sys.executable, "-m", "shapeuq.cli", *command], cwd=tmp_path, capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, done.stderr
    with Store(tmp_path / "results", create=False) as store:
        rows = store.rows(suite="my-suite")
    assert {r["method_label"] for r in rows} == {"sphere-fit", "sphere-fit (inflated)"}
    assert all(r["status"] == "ok" and r["metrics"]["cd_mm"] > 0 for r in rows)
    assert (tmp_path / "results" / "leaderboard" / "index.html").is_file()  # where the README says
    assert "sphere-fit (inflated)" in (tmp_path / "results" / "leaderboard" / "reconstruction.md").read_text()


def test_the_readme_suite_loads_and_names_its_pieces(discovered):
    """The fast half: the suite block parses and names a dataset, a label and a scenario."""
    suite = next(b for b in section_blocks("toml") if "[experiments." in b)
    assert 'dataset = "synthetic"' in suite and "label = " in suite and "scenario = " in suite
    assert "tests/runners/test_readme_suite.py" in README.read_text()
