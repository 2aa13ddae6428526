"""Test-only pieces for the harness tests (never part of the shipped registry).

A tiny dataset of octahedra, a point scenario, one metric function, one experiment, and
methods that succeed, raise, hang, abort, segfault, get SIGKILLed, return NaN or inf, sleep, miss a dependency or need normals.
Imported by name (`--plugin shapeuq_testplugin`); tests/runners/conftest.py puts it on the path.
"""

from __future__ import annotations

import ctypes
import os
import signal
import time
from dataclasses import dataclass

import numpy as np

from shapeuq.core.registry import MetricSpec, dataset, method, metric, scenario
from shapeuq.core.types import Method, ObservationError, Observation, Predictive, Reconstruction
from shapeuq.datasets.shape import Shape
from shapeuq.experiments.base import Experiment, Presentation, register

OCTA_V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
OCTA_F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])


class ToyDataset:
    """Octahedra of radius 10, 20, ... mm (ids t0, t1 for training; s0, s1 for testing)."""

    splits = {"train": ["t0", "t1"], "test": ["s0", "s1"]}

    def ids(self, split: str) -> list[str]:
        return self.splits["train"] + self.splits["test"] if split == "all" else list(self.splits[split])

    def load(self, shape_id: str) -> Shape:
        radius = 10.0 * (1 + self.ids("all").index(shape_id))
        verts = [OCTA_V * radius * f for f in (1.0, 1.2, 1.4, 1.6)]
        return Shape(id=shape_id, vertices=verts, faces=[OCTA_F] * 4, params={"radius": radius})


dataset("toy")(ToyDataset())


@scenario("toy-points")
def toy_points(shape: Shape, rng: np.random.Generator, n: int = 6, sigma: float = 0.5) -> Observation:
    """n noisy vertices of the lv_endo surface (surface index 0)."""
    idx = rng.integers(0, len(shape.vertices[0]), size=n)
    pts = shape.vertices[0][idx] + rng.normal(0, sigma, size=(n, 3))
    return Observation(points=pts, surface=np.zeros(n, int), sdf=np.zeros(n), shape_id=shape.id,
                       scenario="toy-points", params={"n": n, "sigma": sigma})


@metric("toy-error", columns=[MetricSpec("toy_abs", "mm", "lower", "mean |predicted sdf| at the points"),
                              MetricSpec("toy_std", "mm", "info", "mean predictive std")])
def toy_error(shape, observation, reconstruction, scale: float = 1.0):
    pred = reconstruction.predictive(observation.points, 0)
    return {"toy_abs": scale * float(np.mean(np.abs(pred.mean))), "toy_std": float(np.mean(pred.std))}


@metric("toy-uncovered", columns=[MetricSpec("toy_rv", "mm", "lower", "needs the rv_endo surface")])
def toy_uncovered(shape, observation, reconstruction):
    pred = reconstruction.predictive(observation.points, 2)  # ObservationError when not covered
    return {"toy_rv": float(np.mean(np.abs(pred.mean)))}


def toy_figure(rows, out_dir, experiment, load):
    """A plugin's own figure: toy_abs per method (what the leaderboard draws for the toy experiment)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vals = [(r["method_label"], r["metrics"]["toy_abs"]) for r in rows if "toy_abs" in r["metrics"]]
    if not vals:
        return None
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.bar(range(len(vals)), [v for _, v in vals])
    path = out_dir / f"{experiment}_abs.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def toy_finding(rows):
    """A plugin's own findings line: is every toy cell's error below 20 mm?"""
    from shapeuq.publisher.findings import Finding

    errs = [r["metrics"]["toy_abs"] for r in rows if r["experiment"] == "toy" and "toy_abs" in r["metrics"]]
    verdict = "agrees" if errs and max(errs) < 20 else "disagrees"
    return Finding("toy", "toy errors stay below 20 mm", verdict, f"{len(errs)} cells, max {max(errs, default=0):.2f} mm.")


register(Experiment("toy", "harness tests", metrics=("toy-error", "toy-uncovered"),
                    metric_options={"toy-error": {"scale": 2.0}},
                    show=Presentation("Toy experiment (a plugin's own page)", ("toy_abs", "toy_std", "runtime_s"),
                                      "toy_abs", ("toy_abs: twice the mean |predicted SDF| at the points.",),
                                      figures=(toy_figure,), findings=(toy_finding,))))


class ToyRecon(Reconstruction):
    def __init__(self, centre, radius, std):
        super().__init__(covers=(0,))
        self.centre, self.radius, self.std = centre, radius, std

    def _predictive(self, points, surface):
        mean = np.linalg.norm(points - self.centre, axis=1) - self.radius
        return Predictive(mean=mean, std=np.full(len(points), self.std))

    def _mesh(self, surface, resolution):
        return OCTA_V * self.radius + self.centre, OCTA_F


@method("toy-mean")
class ToyMean(Method):
    """Sphere through the points, with a seeded random jitter of the radius (tests determinism)."""

    @dataclass(frozen=True)
    class Params:
        jitter: float = 0.1
        sleep_s: float = 0.0

    def fit(self, observation, context):
        if self.params.sleep_s:
            time.sleep(self.params.sleep_s)
        centre = observation.points.mean(axis=0)
        radius = np.linalg.norm(observation.points - centre, axis=1).mean()
        radius += self.params.jitter * context.rng().normal()
        rec = ToyRecon(centre, radius, 0.5)
        rec.diagnostics["radius"] = float(radius)
        rec.artifacts["latent_samples"] = context.rng(1).normal(size=(2, 3, 4)).astype(np.float32)
        return rec


@method("toy-raise")
class ToyRaise(ToyMean):
    def fit(self, observation, context):
        raise RuntimeError("toy-raise always fails")


@method("toy-hang")
class ToyHang(ToyMean):
    def fit(self, observation, context):
        time.sleep(3600)


@method("toy-abort")
class ToyAbort(ToyMean):
    def fit(self, observation, context):
        os.abort()


@method("toy-segv")
class ToySegv(ToyMean):
    def fit(self, observation, context):
        ctypes.string_at(0)  # reads address 0: SIGSEGV


@method("toy-oom")
class ToyOOM(ToyMean):
    def fit(self, observation, context):
        os.kill(os.getpid(), signal.SIGKILL)  # what the kernel's OOM killer does


@method("toy-nan")
class ToyNaN(ToyMean):
    def fit(self, observation, context):
        return ToyRecon(observation.points.mean(axis=0), float("nan"), 0.5)


@method("toy-inf")
class ToyInf(ToyMean):
    """A finite mean with an infinite predictive std (e.g. a diverged variance)."""

    def fit(self, observation, context):
        return ToyRecon(observation.points.mean(axis=0), 10.0, float("inf"))


@method("toy-missing-dep")
class ToyMissingDep(ToyMean):
    requires = ("shapeuq_no_such_module_xyz",)


@method("toy-normals")
class ToyNormals(ToyMean):
    needs = frozenset({"normals"})


@method("toy-truth")
class ToyTruth(ToyMean):
    """A reference row: knows the true shape."""

    needs = frozenset({"truth"})
    reference = True

    def fit(self, observation, context):
        return ToyRecon(np.zeros(3), float(context.truth.params["radius"]), 0.1)
