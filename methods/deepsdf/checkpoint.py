"""Framework-neutral atlas checkpoints: one safetensors file (raw weights, c_i, training latents)
whose header carries the JSON metadata (architecture, normalisation, cohort, training config,
final losses); a readable copy of that JSON is written beside it (`<name>.json`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from shapeuq.methods.deepsdf.network import Architecture, SDFNet

FORMAT = "shapeuq-deepsdf-atlas/1"
META_KEY = "shapeuq_atlas"


def net_tensors(net: SDFNet) -> dict[str, np.ndarray]:
    """Raw (trainable) tensors of the network, by name, as float32 numpy arrays."""
    return {k: v.detach().cpu().numpy().astype(np.float32).copy() for k, v in net.state_dict().items()}


def save_checkpoint(path: str | Path, net: SDFNet, latents: np.ndarray, meta: dict[str, Any],
                    extra: dict[str, np.ndarray] | None = None) -> Path:
    """Write net + latents (+ extra arrays, e.g. optimizer state) to `path` (.safetensors)."""
    from safetensors.numpy import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {f"net.{k}": v for k, v in net_tensors(net).items()}
    tensors["training_latents"] = np.ascontiguousarray(latents, dtype=np.float32)
    for k, v in (extra or {}).items():
        tensors[f"extra.{k}"] = np.array(v, order="C")  # keeps 0-d arrays 0-d
    full = {"format": FORMAT, "architecture": net.arch.to_dict(), **meta}
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata={META_KEY: json.dumps(full, sort_keys=True)})
    tmp.replace(path)  # atomic: an interrupted save never leaves a broken checkpoint
    path.with_suffix(".json").write_text(json.dumps(full, indent=2, sort_keys=True) + "\n")
    return path


def load_checkpoint(path: str | Path) -> tuple[SDFNet, np.ndarray, dict[str, Any], dict[str, np.ndarray]]:
    """(net, training latents (N, D), metadata, extra arrays) from a checkpoint written above."""
    from safetensors import safe_open

    path = Path(path)
    with safe_open(str(path), framework="numpy") as f:
        header = f.metadata() or {}
        if META_KEY not in header:
            raise ValueError(f"{path} is not a shapeuq atlas checkpoint (no {META_KEY!r} metadata); "
                             "write atlases with shapeuq.methods.deepsdf.train")
        meta = json.loads(header[META_KEY])
        if meta.get("format") != FORMAT:
            raise ValueError(f"{path} has checkpoint format {meta.get('format')!r}, this code reads {FORMAT!r}")
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    net = SDFNet(Architecture(**meta["architecture"]))
    state = {k[4:]: torch.from_numpy(v.copy()) for k, v in tensors.items() if k.startswith("net.")}
    net.load_state_dict(state)
    extra = {k[6:]: v for k, v in tensors.items() if k.startswith("extra.")}
    return net, tensors["training_latents"], meta, extra
