"""The `shapeuq` command line: list, run, estimate, status, export, publish, show, and the commands
its layers own (train-atlas, build-cohort, fit-misfit, calibrate).

The top of the import graph: it imports the runners and the publisher, and nothing imports it
(`tests/core/test_layers.py`). `python -m shapeuq.cli ARGS` is the same as `shapeuq ARGS`.

Every command accepts `--plugin MODULE` (repeatable) to import extra methods, datasets,
scenarios or metrics registered by that module; entry points of group `shapeuq.methods`
are loaded automatically. Logs go to stderr, results to the store and to files.
"""

from __future__ import annotations

import argparse
import inspect
import json
import signal
import sys
from pathlib import Path
from typing import Any

from shapeuq.core.registry import RegistryError
from shapeuq.core.status import Status
from shapeuq.core.whole_number import whole_number

DEFAULT_RESULTS = "results"
CHECKOUT = Path(__file__).resolve().parent  # the repository root is the package (`publish --into-repo`)
LIST_KINDS = ("methods", "datasets", "scenarios", "metrics", "experiments", "suites")
# Commands that live with their layer: name -> (module, help); `shapeuq NAME ARGS` calls module.main(ARGS).
EXTERNAL_COMMANDS = {
    "train-atlas": ("shapeuq.methods.deepsdf.train", "train the DeepSDF shape atlas (see --help)"),
    "build-cohort": ("shapeuq.datasets.cohort", "build (or find in the cache) the synthetic cohort (see --help)"),
    "fit-misfit": ("shapeuq.experiments.fit_misfit", "fit the misfit-aware predictive on the val hearts (see --help)"),
    "calibrate": ("shapeuq.experiments.calibrate", "calibrate Laplace's predictive on the val hearts: conformal, "
                  "inflation, temperature (see --help)"),
}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr)


def _discover(args: argparse.Namespace):
    from shapeuq.runners.discovery import discover

    return discover(tuple(args.plugin or ()))


def cmd_list(args: argparse.Namespace) -> int:
    """list registered methods, datasets, ... or suites

    List what is registered (unavailable methods with the reason).
    """
    _log(f"loading {args.kind}...")  # the imports below take seconds: say so at once
    if args.kind == "suites":
        from shapeuq.runners.suite import SUITES_DIR, suite_names, tomllib

        for name in suite_names():
            desc = tomllib.loads((SUITES_DIR / f"{name}.toml").read_text()).get("description", "")
            print(f"{name:<24} {desc}")
        return 0
    from shapeuq.runners import listing

    found = listing.load(tuple(args.plugin or ()))  # cached: the registries' modules import in seconds
    for name, status, detail in found["kinds"][args.kind]:
        print(f"{name:<28} {status:<12} {detail}")
    other = {m: r for m, r in found["failed_modules"].items() if ".methods." not in m or args.kind != "methods"}
    if other:
        _log(f"note: {len(other)} module(s) could not be imported, their entries are missing:")
        for mod, reason in sorted(other.items()):
            _log(f"  {mod}: {reason}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """run a suite (resumes; skips cells already ok)

    Run the cells of a suite that are not yet ok in the results store.
    """
    if not args.quiet:
        _log(f"loading suite {args.suite} and its methods...")  # the imports below take seconds: say so at once
    from shapeuq.runners import machine_rate
    from shapeuq.runners.execute import exit_code, metric_columns, run_plan
    from shapeuq.runners.store import Store
    from shapeuq.runners.suite import load_suite

    _discover(args)
    suite = load_suite(args.suite)
    cells = suite.select(only=_split(args.only), methods=_split(args.methods))
    if args.scheduler and args.executor != "dask":
        raise ValueError("--scheduler needs --executor dask")
    if not cells:
        raise ValueError(f"suite {suite.name!r} ({suite.path}) has no cells to run; add an "
                         "[experiments.<name>] table with methods and scenarios")
    signal.signal(signal.SIGTERM, _interrupt)  # e.g. SLURM at the end of a job: stop like Ctrl-C
    rate = machine_rate.measure()  # once per run, on one thread like every worker: stored with its provenance
    if rate and not args.quiet:
        _log(f"machine rate: {rate['gflops']:.1f} GFLOP/s (float32 matmul, one thread)")
    with Store(args.results) as store, store.lock():
        # the whole suite is the plan (cells that left it or were superseded leave status/export/publish)
        store.plan(suite.name, suite.cells, metric_columns(suite.cells), complete=True)
        try:
            counts = run_plan(cells, store, suite=suite.name, executor=args.executor, jobs=args.jobs,
                              scheduler=args.scheduler, fresh=args.fresh, quiet=args.quiet, planned=True,
                              gflops=rate["gflops"] if rate else None)
        except KeyboardInterrupt:
            _log(f"interrupted: finished cells are in {store.path}; run the same command again to resume")
            return 130
    computed = sum(counts.values())
    summary = ", ".join(f"{k} {v}" for k, v in counts.items() if v)
    _log(f"{suite.name}: {len(cells)} cells, {len(cells) - computed} already ok, computed {computed}"
         + (f" ({summary})" if summary else "") + f"; results in {Path(args.results) / 'results.sqlite'}")
    if exit_code(counts):
        _log(f"{counts[Status.FAILED] + counts[Status.TIMEOUT]} cell(s) failed or timed out (exit status "
             f"{exit_code(counts)}); `shapeuq status --failed --results {args.results}` lists them")
    return exit_code(counts)


def cmd_estimate(args: argparse.Namespace) -> int:
    """estimate a suite's cost from measured cell times

    Estimate the core-hours and wall time of a suite from the per-cell (per-phase) times measured in
    a results store.
    """
    _log(f"loading suite {args.suite} and the measured cells in {args.source}...")
    from shapeuq.runners.estimate import estimate, report, startup_seconds
    from shapeuq.runners.store import Store
    from shapeuq.runners.suite import load_suite

    _discover(args)
    suite = load_suite(args.suite)
    with Store(args.source, create=False) as store:
        rows = store.rows()
    est = estimate(suite.select(only=_split(args.only)), rows)
    workers = sorted(set(args.workers or [2, 64]))
    for line in report(est, suite.name, workers, startup_seconds(rows)):
        print(line)
    return 0


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _split(val: str | None) -> list[str] | None:
    return [v.strip() for v in val.split(",") if v.strip()] if val else None


def _reason_line(error: str | None, limit: int = 110) -> str:
    """The last non-empty line of a reason or traceback (the exception), shortened."""
    lines = [ln.strip() for ln in (error or "").splitlines() if ln.strip()]
    text = lines[-1] if lines else "no reason stored"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def cmd_status(args: argparse.Namespace) -> int:
    """cell counts per experiment and status

    Cell counts per suite, experiment and status; with --failed, one line per cell that is not ok
    (key, status, experiment, method, shape, scenario, reason).
    """
    from shapeuq.runners.store import Store

    with Store(args.results, create=False) as store:
        suites = [args.suite] if args.suite else store.suites()
        if args.suite and args.suite not in store.suites():
            raise ValueError(f"--suite {args.suite!r} has no results in {store.path}; "
                             f"it holds {', '.join(store.suites()) or 'no suite yet'}")
        if args.failed:
            bad = [r for suite in suites for r in store.rows(suite=suite) if r["status"] != Status.OK]
            order = {s: i for i, s in enumerate((Status.FAILED, Status.TIMEOUT, Status.UNSCORED, Status.SKIPPED))}
            bad.sort(key=lambda r: order[r["status"]])
            print(f"{'key':<12} {'status':<8} {'experiment':<14} {'method':<28} {'shape':<10} {'scenario':<36} reason")
            for r in bad:
                print(f"{r['key'][:12]:<12} {r['status']:<8} {r['experiment']:<14} {r['method_label']:<28} "
                      f"{r['shape']:<10} {r['scenario_label']:<36} {_reason_line(r['error'])}")
            _log(f"{len(bad)} cell(s) not ok" + ("; `shapeuq show cell KEY` prints one with its traceback"
                                                 if bad else ""))
            return 0
        print(f"{'suite':<12} {'experiment':<20} " + " ".join(f"{s:>8}" for s in Status) + f" {'missing':>8}")
        for suite in suites:
            counts = store.counts(suite)
            missing = store.planned(suite) - sum(sum(c.values()) for c in counts.values())
            for exp, per in counts.items():
                print(f"{suite:<12} {exp:<20} " + " ".join(f"{per[s]:>8}" for s in Status) + f" {'':>8}")
            if missing:
                print(f"{suite:<12} {'(not run yet)':<20} " + " ".join(f"{'':>8}" for _ in Status) + f" {missing:>8}")
            damaged = store.damaged(suite)
            if damaged:
                print(f"{suite:<12} {len(damaged)} damaged cell(s) among the ok ones (`shapeuq run` recomputes them):")
                for key, why in damaged.items():
                    print(f"{'':<12} {key[:12]} {why}")
    return 0


EXPORT_BASE = ("key", "experiment", "method", "shape", "scenario", "repetition", "status", "runtime_s")
EXPORT_REASONS = ("error", "metric_errors")
EXPORT_PROVENANCE = ("suite", "method_name", "scenario_name", "started_at", "finished_at", "host",
                     "method_version", "shapeuq_version")


def _export_value(val):
    """A parameter value as one cell: scalars as they are, lists/tables as JSON text."""
    return val if val is None or isinstance(val, (bool, int, float, str)) else json.dumps(val, sort_keys=True)


def export_frame(results: str, suite: str | None = None):
    """One row per cell: key, experiment, method (its label), shape, scenario (its label), repetition,
    status, runtime_s, where it comes from (suite, the method's and scenario's registered names, start
    and end times, host, the method's and shapeuq's versions), `param.<name>` (method) and
    `scenario.<name>` parameters, metrics, then error and metric_errors.

    Every column appears once: a metric named like another column is refused (ValueError),
    unless it only repeats that column's value in every row (it is then left out).
    """
    import pandas as pd

    from shapeuq.runners.store import Store

    with Store(results, create=False) as store:
        if suite is not None and suite not in store.suites():
            raise ValueError(f"--suite {suite!r} has no results in {store.path}; "
                             f"it holds {', '.join(store.suites()) or 'no suite yet'}")
        rows = store.rows(suite=suite)
        order = [c["name"] for c in store.columns()]
    params = list(dict.fromkeys(f"param.{k}" for r in rows for k in r["params"]))
    scen = list(dict.fromkeys(f"scenario.{k}" for r in rows for k in r["scenario_params"]))
    fixed = [*EXPORT_BASE, *EXPORT_PROVENANCE, *params, *scen, *EXPORT_REASONS]
    seen = {k for r in rows for k in r["metrics"]}
    repeats = {c for c in seen & set(EXPORT_BASE)
               if all(c not in r["metrics"] or r["metrics"][c] == r[c] for r in rows)}
    clash = sorted((seen & set(fixed)) - repeats)
    if clash:
        raise ValueError(f"metric column(s) {', '.join(clash)} have the name of an export column; "
                         "rename them in the metric's MetricSpec so that every column appears once")
    seen -= repeats
    metric_cols = [c for c in order if c in seen] + sorted(seen - set(order))
    records = []
    for r in rows:
        errors = {k[len("metric_error."):]: v for k, v in r["diagnostics"].items() if k.startswith("metric_error.")}
        records.append({
            "key": r["key"], "experiment": r["experiment"], "method": r["method_label"], "shape": r["shape"],
            "scenario": r["scenario_label"], "repetition": r["repetition"], "status": r["status"].value,
            "runtime_s": r["runtime_s"], "suite": suite or r["suite"], "method_name": r["method"],
            "scenario_name": r["scenario"], "started_at": r["started_at"], "finished_at": r["finished_at"],
            "host": r["host"], "method_version": r["versions"].get("method"),
            "shapeuq_version": r["versions"].get("shapeuq"),
            **{f"param.{k}": _export_value(v) for k, v in r["params"].items()},
            **{f"scenario.{k}": _export_value(v) for k, v in r["scenario_params"].items()},
            **{c: r["metrics"].get(c) for c in metric_cols},
            "error": r["error"],
            "metric_errors": "; ".join(f"{k}: {v}" for k, v in sorted(errors.items())) or None,
        })
    columns = [*EXPORT_BASE, *EXPORT_PROVENANCE, *params, *scen, *metric_cols, *EXPORT_REASONS]
    dup = sorted({c for c in columns if columns.count(c) > 1})
    if dup:
        raise ValueError(f"export columns {', '.join(dup)} appear twice; every column must be unique")
    for col in params + scen:  # one type per column (Parquet): mixed kinds become their JSON text
        kinds = {"number" if isinstance(r.get(col), (int, float)) and not isinstance(r.get(col), bool)
                 else type(r.get(col)).__name__ for r in records if r.get(col) is not None}
        if len(kinds) > 1:
            for r in records:
                if r.get(col) is not None:
                    r[col] = json.dumps(r[col])
    return pd.DataFrame.from_records(records, columns=columns)


def cmd_export(args: argparse.Namespace) -> int:
    """export one row per cell as CSV or Parquet

    Export one row per cell: key, experiment, method, shape, scenario, repetition, status,
    runtime_s, suite, method_name, scenario_name, started_at, finished_at, host, method_version,
    shapeuq_version, param.NAME (method parameters), scenario.NAME (scenario parameters), one column
    per metric, then error and metric_errors.
    """
    frame = export_frame(args.results, args.suite)
    out = Path(args.out or Path(args.results) / f"cells.{args.format}")
    if frame.empty:  # never replace an earlier export with a header-only file
        raise ValueError(f"no cells to export from {Path(args.results) / 'results.sqlite'}"
                         + (f" for suite {args.suite!r}" if args.suite else "")
                         + f"; nothing written ({out} is left as it is); run a suite first")
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.format == "csv":
        frame.to_csv(out, index=False)
    else:
        frame.to_parquet(out, index=False)
    _log(f"wrote {len(frame)} cells to {out}")
    return 0


def default_readme(out: str) -> Path | None:
    """The README.md beside the leaderboard folder (e.g. the repository's for `--out leaderboard`),
    when it has a findings block; None otherwise."""
    from shapeuq.publisher.findings import FINDINGS_END

    path = Path(out).resolve().parent / "README.md"
    return path if path.is_file() and FINDINGS_END in path.read_text() else None


def cmd_publish(args: argparse.Namespace) -> int:
    """write the leaderboard tables

    Write a Markdown table and a CSV per experiment with a provenance header, figures,
    DIR/README.md, the self-contained DIR/index.html, and the findings block of the README beside
    DIR.
    """
    _log(f"loading the results store {Path(args.results) / 'results.sqlite'}...")
    from shapeuq.publisher.publish import publish
    from shapeuq.runners.store import Store

    if args.plugin:  # a plugin experiment's presentation (layout, figures, findings) is registered by its module
        _discover(args)
    if args.into_repo and args.out:
        raise ValueError("publish: --into-repo writes the checkout's leaderboard/ and README; leave out --out")
    args.out = str(CHECKOUT / "leaderboard") if args.into_repo else args.out or str(Path(args.results) / "leaderboard")
    readme = None if args.no_readme else (Path(args.readme) if args.readme else default_readme(args.out))
    extra = {}
    if args.surface_maps and not args.no_figures:
        from shapeuq.publisher.surface_maps import leaderboard_surface_maps

        with Store(args.results, create=False) as store:
            suite = args.suite or (store.runs()[-1]["suite"] if store.runs() else None)
            rows = store.rows(suite=suite) if suite in store.suites() else []
        if rows:
            _discover(args)
            extra = leaderboard_surface_maps(rows, Path(args.out) / "figures", log=_log)
    for path in publish(args.results, args.out, args.suite, figures=not args.no_figures, extra_figures=extra,
                        readme=readme):
        _log(f"wrote {path}")
    return 0


def cmd_show_cell(args: argparse.Namespace) -> int:
    """Print one cell of the store (parameters, status, reason or traceback, metrics, diagnostics,
    artifacts); with --out, refit it and draw its points and mean surfaces by std and |error|."""
    if len(args.id) != 1:
        raise ValueError(f"show cell: give one cell key (or its first characters), not {' '.join(args.id)}")
    for flag in ("labels", "label_key", "scenario"):
        if getattr(args, flag):
            raise ValueError(f"show cell: --{flag.replace('_', '-')} is for `show shape`")
    _log(f"loading cell {args.id[0]} from {Path(args.results) / 'results.sqlite'}...")  # imports take seconds
    from shapeuq.publisher.surface_maps import draw_cell
    from shapeuq.runners.cellview import find_row, report, write_inference_data
    from shapeuq.runners.store import Store

    with Store(args.results, create=False) as store:
        row = find_row(store, args.id[0])
        columns = {c["name"]: c for c in store.columns()}
        if args.arviz:
            _log(f"wrote {write_inference_data(row, store.load_array, args.arviz)}")
    print("\n".join(report(row, columns)))
    if args.out:
        if row["status"] != Status.OK:
            draw_cell(row, Path(args.out))  # refuses, naming the reason
        _log(f"refitting cell {row['key'][:12]} ({row['method_label']} on "
             f"{args.heart or row['shape']}) to draw it...")
        _discover(args)
        draw_cell(row, Path(args.out), shape_id=args.heart)
        _log(f"wrote {args.out}")
    elif args.heart:
        raise ValueError("show cell: --heart refits the cell on another heart for the picture; give --out FILE.png")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    """render a heart to a PNG, or report one cell

    show shape ID: render the four surfaces of a heart (a 3D view, a long-axis and a short-axis
    cut), optionally with the points of an observation scenario. show cell KEY: print one cell of
    the store (parameters, status, reason or traceback, metrics, diagnostics, artifacts); with
    --out, a picture of it: the observed points and the mean surfaces coloured by predictive std and
    by |error| against the true heart. The store keeps no reconstructions, so the picture comes from
    a refit: the cell is rebuilt from its stored definition (same heart, observation seed, method
    parameters and seed) and fitted again in this process, which takes as long as the cell's fit
    did.
    """
    import os

    if args.what == "cell":
        return cmd_show_cell(args)
    if not args.out:
        raise ValueError("show shape: give --out FILE.png (the picture to write)")
    if args.heart:
        raise ValueError("show shape: --heart is for `show cell`; give the heart's id as ID")
    if args.arviz:
        raise ValueError("show shape: --arviz is for `show cell KEY` (a cell's posterior draws)")

    # a mesh file: an existing path, a name with an extension, or SURFACE=PATH; a dataset id is none of these
    is_file = [os.path.exists(a) or "=" in a or bool(os.path.splitext(a)[1]) for a in args.id]
    if any(is_file) and not all(is_file) or (len(args.id) > 1 and not any(is_file)):
        raise ValueError(f"show shape: give one shape id (e.g. test-0) or mesh files, not {' '.join(args.id)}")
    if not any(is_file) and (args.labels or args.label_key or args.repair or args.units != "mm"):
        raise ValueError("show shape: --labels, --label-key, --units and --repair are for mesh files")
    _log(f"loading {'the mesh file(s)' if any(is_file) else 'the ' + args.dataset + ' dataset'} and the "
         "renderer...")  # the imports below take seconds
    import numpy as np

    from shapeuq.core import registry as core
    from shapeuq.datasets.render import render_shape
    from shapeuq.runners.suite import tomllib

    _discover(args)
    if any(is_file):
        from shapeuq.core.types import SURFACES
        from shapeuq.datasets.meshes import load_heart

        files = args.id
        named = [a.partition("=") for a in args.id]
        if all(sep and name in SURFACES for name, sep, _ in named):
            files = {name: path for name, _, path in named}
        elif any(sep for _, sep, _ in named):
            raise ValueError(f"show shape: write mesh files as PATH or SURFACE=PATH with SURFACE one of "
                             f"{', '.join(SURFACES)}, all the same way; got {' '.join(args.id)}")
        labels = {}
        for item in filter(None, (args.labels or "").split(",")):
            name, sep, value = item.strip().partition("=")
            try:
                labels[name] = [int(v) for v in value.split("+")]
            except ValueError:
                sep = ""
            if not sep or name not in SURFACES:
                raise ValueError(f"--labels {args.labels!r}: write SURFACE=VALUE[+VALUE],... with SURFACE one of "
                                 f"{', '.join(SURFACES)}, e.g. lv_endo=1,lv_epi=1+2,rv_endo=3,rv_epi=3+4")
        shape = load_heart(files, labels or None, args.label_key, units=args.units, repair=args.repair)
    else:
        shape = core.DATASETS.get(args.dataset).load(args.id[0])
    observation = None
    if args.scenario:
        params = {}
        for item in args.param:
            key, sep, value = item.partition("=")
            if not sep:
                raise ValueError(f"--param {item!r}: write KEY=VALUE, e.g. n=300")
            try:
                params[key] = tomllib.loads(f"v = {value}")["v"]
            except tomllib.TOMLDecodeError:
                params[key] = value  # a bare word is a string
        observation = core.SCENARIOS.get(args.scenario)(shape, np.random.default_rng(args.seed), **params)
    render_shape(shape, args.out, observation=observation)
    _log(f"wrote {args.out}")
    return 0


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (e.g. --jobs)."""
    try:
        return whole_number(text, minimum=1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None


def package_version() -> str:
    """The installed distribution's version (importlib.metadata), or a note that it is not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("shapeuq")
    except PackageNotFoundError:
        return "(not installed; run `pip install -e .`)"


def _shared_options() -> tuple[argparse.ArgumentParser, argparse.ArgumentParser]:
    """The parent parsers of the commands: --plugin (every command) and --results (those that read a store)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--plugin", action="append", metavar="MODULE",
                        help="import MODULE to register extra methods/datasets/scenarios/metrics/experiments "
                             "(repeatable)")
    results = argparse.ArgumentParser(add_help=False)
    results.add_argument("--results", default=DEFAULT_RESULTS, metavar="DIR",
                         help=f"results directory holding results.sqlite (default: {DEFAULT_RESULTS}/)")
    return common, results


def _list_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", nargs="?", default="methods", choices=LIST_KINDS)


def _run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("suite", help="suite name (suites/NAME.toml) or path to a .toml file")
    p.add_argument("--only", metavar="EXPERIMENT[,...]", help="run only these experiments")
    p.add_argument("--methods", metavar="A,B", help="run only these methods (names or labels)")
    p.add_argument("--jobs", type=positive_int, default=None, metavar="N", help="worker processes (default: one per core)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local: worker processes on this machine (default); dask: Dask tasks, on --scheduler or "
                        "on a local cluster of --jobs workers")
    p.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler address (default: a LocalCluster)")
    p.add_argument("--fresh", action="store_true", help="recompute cells that are already ok")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _estimate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("suite", help="suite name (suites/NAME.toml) or path to a .toml file")
    p.add_argument("--from", dest="source", default=DEFAULT_RESULTS, metavar="DIR",
                   help=f"results directory with the measured cells (default: {DEFAULT_RESULTS}/)")
    p.add_argument("--workers", type=positive_int, action="append", metavar="N",
                   help="worker count to schedule on (repeatable; default: 2 and 64)")
    p.add_argument("--only", metavar="EXPERIMENT[,...]", help="estimate only these experiments")


def _status_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--suite", help="only this suite")
    p.add_argument("--failed", action="store_true",
                   help="list the cells that are not ok (failed, timeout, skipped) with their reason; "
                        "`shapeuq show cell KEY` prints one in full")


def _export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", choices=("csv", "parquet"), required=True)
    p.add_argument("--out", metavar="FILE", help="output file (default: DIR/cells.FORMAT)")
    p.add_argument("--suite", help="only this suite")


def _publish_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--suite", help="suite to publish (default: the last one run)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: RESULTS/leaderboard, beside the store)")
    p.add_argument("--into-repo", action="store_true",
                   help="the maintainer's step (`make publish`): rewrite the checkout's committed leaderboard/ "
                        "and the findings block of its README.md")
    p.add_argument("--readme", metavar="FILE",
                   help="rewrite the findings block (between the findings:begin/end markers) of FILE; default: the "
                        "README.md beside DIR when it has the markers (the checkout's with --into-repo)")
    p.add_argument("--no-readme", action="store_true", help="leave every README outside DIR as it is")
    p.add_argument("--no-surface-maps", dest="surface_maps", action="store_false",
                   help="skip the surface uncertainty maps (samplers, baselines: each method's mean surfaces "
                        "coloured by std and |error| on a healthy and a pathological heart); the store keeps no "
                        "reconstructions, so publish refits those cells from their definitions (minutes)")
    p.add_argument("--no-figures", action="store_true", help="tables, pages and findings only (fast)")


def _show_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=("shape", "cell"), help="what to show")
    p.add_argument("id", nargs="+", metavar="ID_OR_FILE_OR_KEY",
                   help="shape: a shape id, e.g. test-0 (see `shapeuq list datasets`), or mesh files: four surfaces "
                        "in the order lv_endo lv_epi rv_endo rv_epi (or as SURFACE=PATH), or one labelled mesh or "
                        ".npy/.npz label volume with --labels; cell: a cell key or its first 6+ characters "
                        "(`shapeuq status --failed`, `shapeuq export`)")
    p.add_argument("--out", metavar="FILE.png", help="the picture to write (required for shape; optional for cell)")
    p.add_argument("--heart", metavar="ID",
                   help="cell: refit the cell's definition on this heart instead (e.g. a pathological test-ood one)")
    p.add_argument("--arviz", metavar="FILE.nc",
                   help="cell: write its posterior draws and per-draw sampler statistics as ArviZ InferenceData "
                        "(netCDF; az.from_netcdf, then az.summary, az.plot_trace, az.plot_rank)")
    p.add_argument("--dataset", default="synthetic",
                   help="shape: the dataset of the shape id (default synthetic; `shapeuq list datasets`)")
    p.add_argument("--labels", metavar="SURFACE=VALUE,...",
                   help="labels of a single labelled file, e.g. lv_endo=1,lv_epi=2,rv_endo=3,rv_epi=4 (for a label "
                        "volume each surface encloses VALUE+VALUE..., e.g. lv_epi=1+2)")
    p.add_argument("--label-key", metavar="NAME", help="cell array holding the labels (when there are several)")
    p.add_argument("--units", default="mm", choices=("mm", "cm", "m", "um"), help="units of the mesh files")
    p.add_argument("--repair", action="store_true",
                   help="remove degenerate faces and cap open surfaces (e.g. an open basal plane)")
    p.add_argument("--scenario", metavar="NAME", help="draw an observation of this scenario on the heart")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario parameter (repeatable; values parsed as TOML, e.g. n=300 normals='\"oracle\"')")
    p.add_argument("--seed", type=int, default=0, help="observation seed")


#: name -> (the command, the function adding its arguments, whether it reads a results store: --results);
#: its help line and description are the first line and the rest of the command's docstring
COMMANDS = {
    "list": (cmd_list, _list_arguments, False),
    "run": (cmd_run, _run_arguments, True),
    "estimate": (cmd_estimate, _estimate_arguments, False),
    "status": (cmd_status, _status_arguments, True),
    "export": (cmd_export, _export_arguments, True),
    "publish": (cmd_publish, _publish_arguments, True),
    "show": (cmd_show, _show_arguments, True),
}


def build_parser() -> argparse.ArgumentParser:
    """The `shapeuq` parser: the shared options, then one sub-parser per command (COMMANDS: help and
    description from the command's docstring, arguments from its `_<command>_arguments`), and the
    commands the layers own (EXTERNAL_COMMANDS, parsed by their own `main`)."""
    common, results = _shared_options()
    parser = argparse.ArgumentParser(prog="shapeuq", description="Benchmark suite for uncertainty "
                                     "quantification in cardiac shape reconstruction.")
    parser.add_argument("--version", action="version", version=f"shapeuq {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (func, add_arguments, reads_store) in COMMANDS.items():
        help_, _, description = inspect.cleandoc(func.__doc__ or name).partition("\n\n")
        p = sub.add_parser(name, parents=[common, results] if reads_store else [common], help=help_,
                           description=" ".join(description.split()))
        add_arguments(p)
        p.set_defaults(func=func)
    for name, (module, help_) in EXTERNAL_COMMANDS.items():
        sub.add_parser(name, help=help_, add_help=False)
    return parser


def run_external(name: str, argv: list[str]) -> int:
    """Hand `shapeuq NAME ARGS` to the layer that owns the command."""
    import importlib

    module = EXTERNAL_COMMANDS[name][0]
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        _log(f"shapeuq {name}: unavailable here: {module} could not be imported ({exc})")
        return 2
    return int(mod.main(argv) or 0)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in EXTERNAL_COMMANDS:
        return run_external(argv[0], argv[1:])
    args = build_parser().parse_args(argv)
    from shapeuq.runners.store import StoreError

    try:
        return args.func(args)
    except (ValueError, RegistryError, FileNotFoundError, ImportError, StoreError) as exc:
        _log(f"shapeuq {args.command}: error: {exc}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
