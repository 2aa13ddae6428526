"""docs/cohort.md's block of real-frame descriptors is what `python -m shapeuq.datasets.descriptors --markdown`
writes: stamped with the digest of the code that computes it, and (slow) equal to a fresh run of it."""

import pytest

from shapeuq.datasets import descriptors as d


def _doc_block() -> str:
    text = (d.ROOT / d.DOC).read_text()
    block = d.block_of(text)
    assert block is not None, f"{d.DOC} has no descriptors block; write it with `{d.COMMAND}`"
    return block


def test_block_was_written_by_the_current_code():
    stamp = f"descriptors code sha256 {d.code_sha()}"
    assert stamp in _doc_block(), (f"the descriptors block of {d.DOC} was written by other code than the current "
                                   f"{', '.join(d.CODE)}: regenerate it with `{d.COMMAND}`")


def test_splice_replaces_only_the_block():
    text = f"# page\n\nbefore\n\n{d.BEGIN}\nold\n{d.END}\n\nafter\n"
    new = f"{d.BEGIN}\nnew\n{d.END}"
    assert d.splice(text, new) == f"# page\n\nbefore\n\n{new}\n\nafter\n"
    assert d.block_of(d.splice("# page\n", new)) == new  # appended to a page without one


@pytest.mark.slow
def test_block_equals_what_the_command_writes():
    assert _doc_block() == d.doc_block(), f"{d.DOC} differs from what the code writes: run `{d.COMMAND}`"
