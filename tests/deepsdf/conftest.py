"""Shared fixtures: a small atlas trained in seconds on the analytic toy cohort (four spheres)."""

import dataclasses
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))

from toy import toy_samples  # noqa: E402

from shapeuq.methods.deepsdf.atlas import load_atlas  # noqa: E402
from shapeuq.methods.deepsdf.train import PROFILES, train  # noqa: E402

torch.set_num_threads(1)  # small networks: threads only add overhead on a shared machine
TOY_CONFIG = dataclasses.replace(PROFILES["tiny"], epochs=80, max_shapes=6)


@pytest.fixture(scope="session")
def toy_atlas_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("atlas") / "toy.safetensors"
    return train(TOY_CONFIG, toy_samples(6, n=2048), out, seed=0, progress=False, log=lambda m: None)


@pytest.fixture(scope="session")
def toy_atlas(toy_atlas_path):
    return load_atlas(toy_atlas_path)
