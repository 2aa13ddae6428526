"""Every generated page is fresh or says which run it came from.

A page records the sha256 of the code that wrote it ("written by code sha256 <12 hex>"); when it
does, that digest must be the current code's, or the page is older than the code that writes it
and must be regenerated (the message says how). A page without a digest (written before digests
were recorded) must at least state the run it came from (its date), and a figure quoted in the
README from such a run says so where it is quoted. On a fresh clone the digests compare equal:
they cover only the tracked sources named below, never timestamps or caches.
"""

import re
from pathlib import Path

import pytest

from shapeuq.core.digest import code_digest

ROOT = Path(__file__).resolve().parents[2]
BOARD = ("publisher/", "experiments/")
REPUBLISH = "`make bench` then `make publish` (shapeuq run default; shapeuq publish --into-repo)"
# page -> (the code that writes it, how to regenerate it)
PAGES = {
    **{p.relative_to(ROOT).as_posix(): (BOARD, REPUBLISH)
       for p in sorted((ROOT / "leaderboard").glob("*.md")) if p.name not in ("perf.md", "dense-metric.md")},
    "leaderboard/index.html": (BOARD, REPUBLISH),
    "README.md": (BOARD, REPUBLISH),  # its findings block
    "leaderboard/perf.md": (("benchmarks/bench_samplers.py",), "python benchmarks/bench_samplers.py (about 25 min)"),
    "leaderboard/dense-metric.md": (("benchmarks/bench_dense_metric.py",),
                                    "python benchmarks/bench_dense_metric.py --jobs 2 --write leaderboard/dense-metric.md"),
    "docs/cohort.md": (("datasets/cohort_report.py", "datasets/stats.py"), "python -m shapeuq.datasets.cohort_report"),
}
DIGEST = re.compile(r"written by code sha256 ([0-9a-f]{12})", re.IGNORECASE)
RUN = re.compile(r"\b20\d\d-\d\d-\d\d\b")


def test_the_digest_covers_the_writers_sources(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "a.py").write_text("x = 1\n")
    before = code_digest(tmp_path, ("pkg/",))
    assert code_digest(tmp_path, ("pkg/",)) == before and len(before) == 64
    (tmp_path / "pkg" / "a.py").write_text("x = 2\n")
    assert code_digest(tmp_path, ("pkg/",)) != before
    (tmp_path / "pkg" / "notes.txt").write_text("not code")
    assert code_digest(tmp_path, ("pkg/",)) == code_digest(tmp_path, ("pkg/a.py",))


@pytest.mark.parametrize("page", sorted(PAGES))
def test_generated_page_is_fresh_or_states_its_run(page):
    path = ROOT / page
    if not path.is_file():
        pytest.skip(f"{page} is not generated in this checkout")
    writer, regenerate = PAGES[page]
    text = path.read_text()
    if page == "README.md":
        begin, end = text.find("<!-- findings:begin"), text.find("<!-- findings:end -->")
        text = text[begin:end]
    recorded = set(DIGEST.findall(text))
    if recorded:
        current = code_digest(ROOT, writer)[:12]
        assert recorded == {current}, (
            f"{page} was written by code {', '.join(sorted(recorded))} of {', '.join(writer)}, which has changed "
            f"since (now {current}): regenerate it with {regenerate}")
    else:
        assert RUN.search(text), (f"{page} records neither the digest of the code that wrote it nor the date of "
                                  f"its run; regenerate it with {regenerate}")
