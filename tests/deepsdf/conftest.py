"""Shared fixtures: a small atlas trained in seconds on the analytic toy cohort (four spheres), a copy
of the shipped tiny atlas (files written beside it stay in the test's folder) and the cell keys of a
suite on that copy."""

import dataclasses
import shutil
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))

from toy import toy_samples  # noqa: E402

from shapeuq.methods.deepsdf.atlas import CHECKPOINT_DIR, load_atlas  # noqa: E402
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


@pytest.fixture
def tiny_atlas_copy(tmp_path):
    """(the atlas, its checkpoint path) of a copy of the shipped tiny atlas in the test's folder."""
    for ext in (".safetensors", ".json"):
        shutil.copy(CHECKPOINT_DIR / f"tiny{ext}", tmp_path / f"tiny{ext}")
    ckpt = tmp_path / "tiny.safetensors"
    return load_atlas(ckpt), ckpt


KEYS_SUITE = '''name = "s"
description = "cell keys"
seed = 0
atlas = "{ckpt}"
[defaults]
dataset = "synthetic"
shapes = ["test-0"]
[experiments.samplers]
{methods}
[[experiments.samplers.scenarios]]
scenario = "surface_points"
'''


@pytest.fixture
def cell_keys(tmp_path, tiny_atlas_copy):
    """keys(*methods): {label: (key, inputs)} of the cells of a one-heart `samplers` suite on the tiny
    atlas copy whose methods are the given `[[experiments.samplers.methods]]` bodies (TOML); the suite
    loads afresh at each call, so the keys follow the files written beside the atlas in between."""
    from shapeuq.runners.discovery import discover
    from shapeuq.runners.suite import load_suite

    discover()
    path = tmp_path / "keys.toml"

    def keys(*methods: str) -> dict:
        body = "".join(f"[[experiments.samplers.methods]]\n{m}\n" for m in methods)
        path.write_text(KEYS_SUITE.format(ckpt=tiny_atlas_copy[1], methods=body))
        return {c.method_label: (c.key, c.inputs) for c in load_suite(str(path)).cells}

    return keys
