"""The JAX twin of `SDFNet`: a pure function of the effective (Lipschitz-normalised) weights.

Used by the NumPyro samplers; it computes exactly what `SDFNet.forward` computes, in float32.
"""

from __future__ import annotations

import numpy as np


def to_jax_params(effective: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple]:
    """A pytree (list of (W_hat, b) jax arrays, float32) from `SDFNet.effective_params()`."""
    import jax.numpy as jnp

    return [(jnp.asarray(w, dtype=jnp.float32), jnp.asarray(b, dtype=jnp.float32)) for w, b in effective]


def jax_forward(params: list[tuple], x, z, coord_dim: int = 3):
    """S_theta(x_norm (K,3), z (D,) or (B,D)) -> (K, n_out) or (B, K, n_out); pure and jit-able."""
    import jax.numpy as jnp

    w0, b0 = params[0]
    hx = x @ w0[:, :coord_dim].T + b0
    hz = z @ w0[:, coord_dim:].T
    h = hx + hz if z.ndim == 1 else hx[None, :, :] + hz[:, None, :]
    h = jnp.tanh(h)
    for w, b in params[1:-1]:
        h = jnp.tanh(h @ w.T + b)
    w, b = params[-1]
    return h @ w.T + b
