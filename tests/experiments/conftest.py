"""One run of the smoke suite (every experiment, every method) shared by the experiment tests, and
the validation commands (`fit-misfit`, `calibrate`) run on a copy of the tiny atlas."""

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


@pytest.fixture(scope="session")
def on_tiny_copy(tmp_path_factory):
    """run(main, *args): the folder of a fresh copy of the tiny atlas on which the validation command
    `main` (`fit_misfit.main`, `calibrate.main`) ran with `args`, one scenario (60 surface points) and
    2 jobs, its results in results/ there; the command must succeed."""
    import shutil

    from shapeuq.experiments import fit_misfit
    from shapeuq.methods.deepsdf.atlas import CHECKPOINT_DIR

    def run(main, *args: str) -> Path:
        root = tmp_path_factory.mktemp("tiny-copy")
        for ext in (".safetensors", ".json"):
            shutil.copy(CHECKPOINT_DIR / f"tiny{ext}", root / f"tiny{ext}")
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(fit_misfit, "SCENARIOS", (("surface_points", "n = 60"),))
            rc = main(["--atlas", str(root / "tiny.safetensors"), *args, "--jobs", "2",
                       "--results", str(root / "results"), "--quiet"])
        assert rc == 0
        return root

    return run
