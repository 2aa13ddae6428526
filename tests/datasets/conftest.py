"""Shared fixtures: one heart built from scratch into a private cache, once per session."""

from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="session")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("shapeuq-cache"))


@pytest.fixture(scope="session")
def heart(cache):
    """test-0 of cohort seed 0, built (not loaded) in a temporary cache."""
    from shapeuq.datasets import cohort

    old = os.environ.get("SHAPEUQ_CACHE")
    os.environ["SHAPEUQ_CACHE"] = cache
    try:
        return cohort.get_shape("test-0", seed=0)
    finally:
        if old is None:
            del os.environ["SHAPEUQ_CACHE"]
        else:
            os.environ["SHAPEUQ_CACHE"] = old


@pytest.fixture
def private_cache(cache, monkeypatch):
    monkeypatch.setenv("SHAPEUQ_CACHE", cache)
    return cache


@pytest.fixture(scope="session")
def bf():
    """The brute-force reference module beside this file (tests use --import-mode=importlib)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_datasets_bruteforce", os.path.join(os.path.dirname(__file__),
                                                                                       "bruteforce.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
