"""Where an atlas's data-prior file lives and its digest: what `Atlas.data_prior` reads and what a cell's
key records, apart from the fitting in `prior_fit.py` (which loads atlases)."""

from __future__ import annotations

from pathlib import Path

from shapeuq.core.digest import file_sha256


def prior_path(atlas_path: str | Path) -> Path:
    """`<checkpoint stem>.prior.json` beside the checkpoint."""
    p = Path(atlas_path)
    return p.with_name(p.stem + ".prior.json")


def prior_digests(atlas_path: str | Path) -> dict[str, str]:
    """{"prior_sha256": digest of the prior file beside the checkpoint, or "missing"}: the data prior
    (and every draw from it) depends on that file, so it joins the key of each cell that reads it."""
    file = prior_path(atlas_path)
    return {"prior_sha256": file_sha256(file) if file.is_file() else "missing"}
