"""Two runs of one suite, side by side: where the cell time went, how often each configuration
compiled, and whether any score moved.

For the stores BEFORE and AFTER (results directories of the same suite, e.g. before and after a
change that should only make cells cheaper):

- cell time per phase (`time.<phase>_s` summed over ok cells) and the runs' wall times;
- worker compiles: (worker process, compile signature) pairs over the sampler and MAP cells, one
  per configuration at best (`runners.execute.compile_signature`);
- the largest relative difference of any metric of the cells both stores scored, leaving out
  the measured ones (units s, 1/s and MB: timings and memory).

    .venv/bin/python benchmarks/compare_runs.py /tmp/results-before results [--suite default]
"""

from __future__ import annotations

import argparse
from collections import Counter

from shapeuq.runners.cellview import cell_from_row
from shapeuq.runners.execute import compile_signature
from shapeuq.runners.store import Store

MEASURED_UNITS = ("s", "1/s", "MB")
COMPILED = ("numpyro", "pyro", "laplace", "map")  # methods whose fits compile or trace per configuration


def summary(path: str, suite: str) -> dict:
    with Store(path, create=False) as store:
        rows = [r for r in store.rows(suite=suite) if r["status"] == "ok"]
        measured = {c["name"] for c in store.columns() if c["unit"] in MEASURED_UNITS}
        runs = [r for r in store.runs(suite) if r["outcome"] == "complete"]
    phases: Counter = Counter()
    compiles = set()
    for row in rows:
        for name, val in row["diagnostics"].items():
            if name.startswith("time.") and isinstance(val, (int, float)):
                phases[name[5:-2]] += val
        if any(tag in row["method"] for tag in COMPILED):
            compiles.add((row["diagnostics"].get("worker_pid"), compile_signature(cell_from_row(row))))
    return {"rows": {r["key"]: r["metrics"] for r in rows}, "measured": measured, "phases": phases,
            "compiles": compiles, "wall_s": runs[-1]["wall_s"] if runs else float("nan")}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--suite", default="default")
    a = p.parse_args(argv)
    b, n = summary(a.before, a.suite), summary(a.after, a.suite)
    print(f"run wall: before {b['wall_s']:.0f} s, after {n['wall_s']:.0f} s ({n['wall_s'] / b['wall_s']:.2f}x)")
    print("| phase | before [cell-s] | after [cell-s] | after / before | share after |")
    print("|---|---|---|---|---|")
    for ph in sorted(n["phases"], key=lambda k: -n["phases"][k]):
        before = b["phases"].get(ph, 0.0)
        ratio = f"{n['phases'][ph] / before:.2f}" if before else "-"
        print(f"| {ph} | {before:.0f} | {n['phases'][ph]:.0f} | {ratio} | "
              f"{100 * n['phases'][ph] / n['phases']['total']:.0f} % |")
    for name, s in (("before", b), ("after", n)):
        configs = {sig for _, sig in s["compiles"]}
        print(f"worker compiles {name}: {len(s['compiles'])} for {len(configs)} configurations")
    common = sorted(set(b["rows"]) & set(n["rows"]))
    worst, where = 0.0, ""
    for key in common:
        mb, mn = b["rows"][key], n["rows"][key]
        for col in (set(mb) | set(mn)) - b["measured"] - n["measured"]:
            if col not in mb or col not in mn:
                worst, where = float("inf"), f"{col} of {key[:12]} is in one store only"
                continue
            diff = abs(mb[col] - mn[col]) / max(abs(mb[col]), 1e-12)
            if diff > worst:
                worst, where = diff, f"{col} of {key[:12]}"
    print(f"cells scored in both: {len(common)}; largest relative metric difference {worst:.1e}"
          + (f" ({where})" if where else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
