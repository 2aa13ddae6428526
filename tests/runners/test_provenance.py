"""One git revision for runs and pages: '+dirty' when tracked files have local changes."""

import shutil
import subprocess

import pytest

from shapeuq.publisher import publish
from shapeuq.runners.execute import git_revision


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_git_revision_marks_local_changes(tmp_path):
    def git(*args):
        return subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True, text=True).stdout.strip()

    git("init", "-q")
    (tmp_path / "a.txt").write_text("one\n")
    git("add", "a.txt")
    git("-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-qm", "one")
    head = git("rev-parse", "--short=12", "HEAD")
    assert git_revision(tmp_path) == head
    (tmp_path / "untracked.txt").write_text("ignored\n")
    assert git_revision(tmp_path) == head  # untracked files do not make a checkout dirty
    (tmp_path / "a.txt").write_text("two\n")
    assert git_revision(tmp_path) == head + "+dirty"
    assert git_revision(tmp_path / "no-such-dir") == "unknown"


def test_pages_and_runs_use_the_same_revision():
    assert publish.git_revision is git_revision
