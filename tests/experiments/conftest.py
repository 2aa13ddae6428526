"""One run of the smoke suite (every experiment, every method) shared by the experiment tests."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def smoke_results(tmp_path_factory) -> Path:
    """Results directory of `shapeuq run smoke` (computed once per test session)."""
    from shapeuq.cli import main

    results = tmp_path_factory.mktemp("smoke") / "results"
    assert main(["run", "smoke", "--jobs", "2", "--quiet", "--results", str(results)]) == 0
    return results


@pytest.fixture(scope="session")
def smoke_board(smoke_results, tmp_path_factory) -> Path:
    """The leaderboard published from the smoke run."""
    from shapeuq.cli import main

    board = tmp_path_factory.mktemp("board")
    assert main(["publish", "--results", str(smoke_results), "--out", str(board)]) == 0
    return board
