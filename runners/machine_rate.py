"""The machine's measured rate, recorded with every run so that wall times on two machines compare.

`shapeuq run` times float32 matrix products (numpy, n x n, for `seconds`) once at its start, in a
child process with the workers' thread pinning (`worker.THREAD_ENV`: one BLAS thread, the threads a
cell runs on), and stores the rate in GFLOP/s with the run's provenance (`runs.gflops`); the
published provenance shows it beside the wall times. An n x n product is n^3 multiply-adds, 2 n^3
floating-point operations (`matmul_flops`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

MATMUL_N = 512  # 0.27 GFLOP a product: a few milliseconds to a few tenths of a second on one core
RATE_SECONDS = 2.0  # how long the measurement runs
RATE_SECONDS_ENV = "SHAPEUQ_RATE_SECONDS"  # overrides RATE_SECONDS (e.g. shorter in tests); 0 skips it


def matmul_flops(n: int) -> int:
    """Floating-point operations of an (n x n) @ (n x n) product: n^2 entries, each n multiplies and n adds."""
    return 2 * int(n) ** 3


def time_matmul(n: int = MATMUL_N, seconds: float = RATE_SECONDS) -> dict[str, float]:
    """Repeat a float32 n x n product for about `seconds` (at least 3 products, the first a warm-up
    not counted) in this process, on the threads its BLAS has; the rate of the products timed."""
    rng = __import__("numpy").random.default_rng(0)
    a = rng.standard_normal((n, n), dtype="float32")
    b = rng.standard_normal((n, n), dtype="float32")
    a @ b  # warm-up: first-call allocation and BLAS initialisation
    products, elapsed = 0, 0.0
    while products < 2 or elapsed < seconds:
        t0 = time.perf_counter()
        a @ b
        elapsed += time.perf_counter() - t0
        products += 1
    flops = products * matmul_flops(n)
    return {"gflops": flops / elapsed / 1e9, "n": n, "products": products, "flops": flops, "seconds": elapsed}


def rate_seconds() -> float:
    """The measurement's duration: `SHAPEUQ_RATE_SECONDS` when set, else RATE_SECONDS (at most 3 s)."""
    text = os.environ.get(RATE_SECONDS_ENV)
    if text is None:
        return RATE_SECONDS
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{RATE_SECONDS_ENV}={text!r} is not a number of seconds; set e.g. 2 (0 skips "
                         "the machine-rate measurement)") from None
    if not 0 <= value <= 3:
        raise ValueError(f"{RATE_SECONDS_ENV}={text!r} is outside 0..3 s; the measurement takes a few seconds")
    return value


def measure(n: int = MATMUL_N, seconds: float | None = None) -> dict[str, float] | None:
    """`time_matmul` in a child process with the workers' environment (one thread); None when the
    duration is 0 or the child fails (a run is not refused for want of a rate)."""
    from shapeuq.runners.worker import worker_env

    seconds = rate_seconds() if seconds is None else seconds
    if seconds <= 0:
        return None
    code = ("import json; from shapeuq.runners.machine_rate import time_matmul; "
            f"print(json.dumps(time_matmul({int(n)}, {float(seconds)!r})))")
    try:
        out = subprocess.run([sys.executable, "-c", code], env=worker_env(), capture_output=True, text=True,
                             timeout=60 + 10 * seconds, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])
    except (subprocess.SubprocessError, OSError, ValueError, IndexError):
        return None
