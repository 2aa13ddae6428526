"""Test-only fault injection: one method, `toy-fault`, that fails in the way its `fault` parameter names.

Runs on the toy dataset and scenario of `shapeuq_testplugin` (imported here, so `--plugin
shapeuq_faultplugin` brings both). Every attempt appends a line to the file `log` (when given), so a
test can count how often the harness ran a cell; `once=True` makes the fault happen on the first
attempt only (the file tells later attempts apart), e.g. a segfault that a retry survives.
`leak_maps` keeps that many extra memory mappings alive per fit, to drive worker recycling; `say`
prints a line to stdout (from Python and from C) before the fault; `artifact_kb` adds an
incompressible artifact of that size (to fill a disk).
"""

from __future__ import annotations

import ctypes
import mmap
import os
import resource
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapeuq_testplugin  # noqa: F401 - registers the toy dataset, scenario, metrics and experiment
from shapeuq_testplugin import ToyMean, ToyRecon

from shapeuq.core.registry import method
from shapeuq.core.types import Predictive

FAULTS = ("none", "raise", "hang", "abort", "segv", "kill", "memory", "nan", "short", "exit", "systemexit", "nanstd")
MEMORY_HEADROOM = 1 << 30  # the address space a "memory" fault may grow by before MemoryError
_LEAKED: list[mmap.mmap] = []


class ShortRecon(ToyRecon):
    """A predictive with one value fewer than the query points."""

    def _predictive(self, points, surface):
        full = super()._predictive(points, surface)
        return Predictive(mean=full.mean[:-1], std=full.std[:-1])


def _address_space() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmSize in /proc/self/status")


def allocate_until_memory_error() -> None:
    """Under a soft RLIMIT_AS of the current address space + 1 GiB, grab 64 MiB blocks until
    MemoryError (which propagates). The blocks are never written (np.empty), so they cost address
    space, not RAM, and the limit is restored before returning: neither the machine nor the
    worker's next cell is affected."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = _address_space() + MEMORY_HEADROOM
    resource.setrlimit(resource.RLIMIT_AS, (cap if hard == resource.RLIM_INFINITY else min(cap, hard), hard))
    blocks = []
    try:
        for _ in range(2 * MEMORY_HEADROOM // (64 << 20) + 4):  # bounded: the limit is hit well before
            blocks.append(np.empty(64 << 20, dtype=np.uint8))
        raise AssertionError("RLIMIT_AS did not stop the allocation")
    finally:
        blocks.clear()
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@method("toy-fault")
class ToyFault(ToyMean):
    """The toy sphere fit, preceded (or replaced) by the fault named in `fault`."""

    @dataclass(frozen=True)
    class Params:
        fault: str = "none"
        log: str = ""
        once: bool = False
        leak_maps: int = 0
        sleep_s: float = 0.0
        jitter: float = 0.1
        say: str = ""  # printed to stdout (Python's and C's) before the fault
        artifact_kb: int = 0  # an incompressible artifact of this size (fills a disk)

        def validate(self) -> None:
            if self.fault not in FAULTS:
                raise ValueError(f"fault must be one of {FAULTS}, got {self.fault!r}")

    def fit(self, observation, context):
        p = self.params
        first = True
        if p.log:
            first = not Path(p.log).exists()
            with open(p.log, "a") as fh:
                fh.write(f"{os.getpid()}\n")
        for _ in range(p.leak_maps):  # shared anonymous mappings never merge: one line of maps each
            _LEAKED.append(mmap.mmap(-1, mmap.PAGESIZE))
        fault = p.fault if first or not p.once else "none"
        if p.say:
            print(f"py:{p.say}", flush=True)
            ctypes.CDLL(None).printf(f"c:{p.say}\n".encode())
        if fault == "exit":
            sys.exit(3)
        if fault == "systemexit":
            raise SystemExit("toy-fault exits on purpose")
        if fault == "raise":
            raise RuntimeError("toy-fault raised on purpose")
        if fault == "hang":
            time.sleep(3600)
        if fault == "abort":
            os.abort()
        if fault == "segv":
            ctypes.string_at(0)
        if fault == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        if fault == "memory":
            allocate_until_memory_error()
        rec = super().fit(observation, context)
        if fault == "nan":
            return ToyRecon(rec.centre, float("nan"), 0.5)
        if fault == "short":
            return ShortRecon(rec.centre, rec.radius, rec.std)
        if fault == "nanstd":
            return ToyRecon(rec.centre, rec.radius, float("nan"))
        if p.artifact_kb:
            rec.artifacts["noise"] = context.rng(2).random(p.artifact_kb * 128)  # float64: 8 bytes each
        return rec
