"""Worker memory mappings over many NumPyro cells: N small NUTS cells on one worker, real runner.

The scenario of the two `make bench` cells that died with SIGSEGV: one long-lived worker runs
NumPyro fit after fit, its memory mappings (/proc/self/maps lines) grow with every fit, and at the
kernel's vm.max_map_count XLA's compile fails ("LLVM compilation error: Cannot allocate memory") and
its error path segfaults. This script runs `--cells` NumPyro cells (nuts-numpyro unless `--method`;
tiny atlas, one test heart, surface_points, small chains; each repetition a new observation of the
same size) through
`runners.execute.run_plan` with jobs=1 and a temporary store, and prints each cell's mapping count
as the worker reported it, the growth per fit, the maximum, the recycles and the crashed cells.

    .venv/bin/python benchmarks/repro_worker_maps.py --cells 12
    .venv/bin/python benchmarks/repro_worker_maps.py --cells 64 --max-maps 1000000000   # never recycle

Counts are meaningful on a busy machine; timings are not.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import tempfile
import time
from pathlib import Path

SUITE = """name = "repro-maps"
description = "worker memory mappings over many NumPyro cells"
seed = 0
atlas = "tiny"

[defaults]
timeout_s = {timeout_s}
repetitions = {cells}
dataset = "synthetic"
shapes = ["test-0"]

[experiments.{experiment}]

[[experiments.{experiment}.methods]]
method = "{method}"
params = {{ chains = {chains}, warmup = {warmup}, samples = {samples}, n_predictive = 8, prior = "data"{extra} }}

[[experiments.{experiment}.scenarios]]
scenario = "surface_points"
params = {{ n = {n} }}
"""


class Records(logging.Handler):
    """Keeps the runner's log messages (recycles and retries)."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cells", type=int, default=64, help="NumPyro cells to run on the one worker (default 64)")
    p.add_argument("--method", default="nuts-numpyro", choices=("nuts-numpyro", "hmc-numpyro", "nuts-numpyro-warm"),
                   help="the NumPyro method (default nuts-numpyro)")
    p.add_argument("--n", type=int, default=40, help="observed points per cell (default 40)")
    p.add_argument("--chains", type=int, default=2)
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--samples", type=int, default=20)
    p.add_argument("--experiment", default="cost", help="experiment whose metrics score the cells (default cost)")
    p.add_argument("--max-maps", type=int, default=None,
                   help="recycle limit in mappings (default: the runner's, half of vm.max_map_count)")
    p.add_argument("--timeout-s", type=float, default=600)
    p.add_argument("--keep", type=Path, default=None, help="write the suite and store here instead of a temp dir")
    args = p.parse_args(argv)

    from shapeuq.runners.execute import run_plan
    from shapeuq.runners.discovery import discover
    from shapeuq.runners.store import Store
    from shapeuq.runners.suite import load_suite
    from shapeuq.runners.worker import max_map_count, recycle_limit

    discover()
    root = args.keep or Path(tempfile.mkdtemp(prefix="repro-maps-"))
    root.mkdir(parents=True, exist_ok=True)
    path = root / "repro-maps.toml"
    extra = {"nuts-numpyro": ", max_tree_depth = 4", "hmc-numpyro": "",
             "nuts-numpyro-warm": ", max_tree_depth = 4, map_steps = 20"}[args.method]
    path.write_text(SUITE.format(cells=args.cells, n=args.n, chains=args.chains, warmup=args.warmup,
                                 samples=args.samples, experiment=args.experiment, timeout_s=args.timeout_s,
                                 method=args.method, extra=extra))
    cells = load_suite(str(path)).cells
    handler = Records()
    log = logging.getLogger("shapeuq.runners.execute")
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    t0 = time.monotonic()
    with Store(root / "results") as store:
        counts = run_plan(cells, store, suite="repro-maps", jobs=1, quiet=True, fresh=True, max_maps=args.max_maps)
        rows = sorted(store.rows(suite="repro-maps"), key=lambda r: r["started_at"] or "")
    wall = time.monotonic() - t0

    limit = recycle_limit(args.max_maps)
    print(f"{len(rows)} cells on one worker, vm.max_map_count {max_map_count()}, recycle limit {limit}, "
          f"{wall:.0f} s wall (store: {root / 'results'})")
    print(f"{'cell':>4} {'status':>7} {'pid':>8} {'worker cell':>11} {'maps':>7} {'runtime s':>9}  note")
    growth = []
    previous: dict[int, int] = {}
    for i, r in enumerate(rows):
        d = r["diagnostics"]
        pid, maps = d.get("worker_pid"), d.get("worker_maps")
        if pid in previous and maps is not None:
            growth.append(maps - previous[pid])
        if pid is not None and maps is not None:
            previous[pid] = maps
        note = d.get("retried", "") if r["status"] == "ok" else (r["error"] or "").strip().splitlines()[-1][:100]
        runtime = f"{r['runtime_s']:.1f}" if r["runtime_s"] is not None else "-"
        print(f"{i:>4} {r['status']:>7} {pid or '-':>8} {d.get('worker_cell', '-'):>11} {maps or '-':>7} "
              f"{runtime:>9}  {note}")
    maps = [r["diagnostics"]["worker_maps"] for r in rows if r["diagnostics"].get("worker_maps")]
    recycles = sum(m.startswith("recycling worker") for m in handler.messages)
    crashed = [r for r in rows if "died" in (r["error"] or "") or "retried" in r["diagnostics"]]
    print(f"max maps {max(maps) if maps else '-'}; growth per fit on the same worker: "
          + (f"median {statistics.median(growth):.0f}, first {growth[0]}, last {growth[-1]}" if growth else "-"))
    print(f"recycles {recycles}; crashed cells {len(crashed)} "
          f"({sum(r['status'] == 'ok' for r in crashed)} ok after a retry); statuses {counts}")
    return 0 if not crashed and counts["ok"] == len(cells) else 1


if __name__ == "__main__":
    sys.exit(main())
