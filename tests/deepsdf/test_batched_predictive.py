"""The atlas's batched JAX evaluation (many latents x points) equals the torch network in float32."""

import numpy as np
import pytest

from shapeuq.methods.deepsdf.atlas import jax_chunk

pytest.importorskip("jax")


@pytest.fixture(scope="module")
def inputs(toy_atlas):
    rng = np.random.default_rng(3)
    pts = toy_atlas.center + toy_atlas.scale * rng.uniform(-0.7, 0.7, size=(1000, 3))
    z = toy_atlas.training_latents[rng.integers(0, len(toy_atlas.training_latents), 37)]
    return pts, z + 0.05 * rng.standard_normal(z.shape).astype(np.float32)


def close(a, b, atlas):
    # float32 rounding of a few layers' sums, in mm (outputs are scaled by the atlas scale)
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=2e-5 * atlas.scale)


@pytest.mark.parametrize("k", [1, 7, 1000])
def test_many_latents_match_torch(toy_atlas, inputs, k):
    pts, z = inputs
    torch_out = toy_atlas.sdf_mm_numpy(pts[:k], z, engine="torch")
    jax_out = toy_atlas.sdf_mm_numpy(pts[:k], z, engine="jax")
    assert jax_out.shape == torch_out.shape == (len(z), k, 4) and jax_out.dtype == np.float32
    close(jax_out, torch_out, toy_atlas)


def test_one_latent_and_small_batches_match_torch(toy_atlas, inputs):
    pts, z = inputs
    ref = toy_atlas.sdf_mm_numpy(pts, z[0], engine="torch")
    out = toy_atlas.sdf_mm_jax_batched(pts, z[0], rows=64)  # 16 batches, the last one padded
    assert out.shape == (len(pts), 4)
    close(out, ref, toy_atlas)
    again = toy_atlas.sdf_mm_jax_batched(pts, z[0], rows=64)
    np.testing.assert_array_equal(out, again)  # deterministic


def test_auto_engine_is_jax_and_empty_queries(toy_atlas, inputs):
    pts, z = inputs
    np.testing.assert_array_equal(toy_atlas.sdf_mm_numpy(pts[:5], z), toy_atlas.sdf_mm_numpy(pts[:5], z, engine="jax"))
    assert toy_atlas.sdf_mm_numpy(pts[:0], z, engine="jax").shape == (len(z), 0, 4)
    assert toy_atlas.sdf_mm_numpy(pts[:0], z[0], engine="jax").shape == (0, 4)
    with pytest.raises(ValueError, match="engine"):
        toy_atlas.sdf_mm_numpy(pts, z, engine="numba")
    with pytest.raises(ValueError, match="shape"):
        toy_atlas.sdf_mm_jax_batched(pts, z[:, :3])


def test_batch_size_is_a_bounded_power_of_two():
    assert jax_chunk(10**6, 100, rows=8192) == 64
    assert jax_chunk(10**6, 1, rows=8192) == 8192
    assert jax_chunk(5, 1, rows=8192) == 8  # small queries are not padded to a full batch
    assert jax_chunk(10**6, 10**5, rows=8192) == 1


def test_mesh_engines_give_the_same_mesh_to_float32_rounding(toy_atlas):
    z = toy_atlas.training_latents[0]
    meshes = {}
    for engine in ("torch", "jax"):
        toy_atlas.mesh_engine = engine
        try:
            meshes[engine] = toy_atlas.mesh(z, 0, resolution=32)
        finally:
            toy_atlas.mesh_engine = "auto"
    (vt, ft), (vj, fj) = meshes["torch"], meshes["jax"]
    np.testing.assert_array_equal(ft, fj)
    np.testing.assert_allclose(vj, vt, rtol=0, atol=1e-4 * toy_atlas.scale)
