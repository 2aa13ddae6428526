"""`misfit` and `shapeuq fit-misfit`: fit the misfit-aware predictive of the DeepSDF methods on validation hearts.

The `misfit` experiment runs the `misfit_data` metric (per-point residuals, std, data distance
and surface) on the fits the model is fitted from.

Runs each method of METHODS (the default suite's settings under the ordinary likelihood, whose
posterior is sharp and whose mean follows the data: the field then carries the misfit; predictive
"latent") on sparse observations (100 points on the four surfaces, and 100 LV points) of the cohort's `val` hearts, which neither train
the atlas nor are tested, through the ordinary runner (resumable, results in their own store),
collects the per-point residuals and features of the `misfit_data` metric, fits one
`methods.deepsdf.misfit_model.MisfitModel` per method by maximum likelihood and writes them beside the
atlas checkpoint (`<atlas>.misfit.json`) with their provenance.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from shapeuq.core.status import Status
from shapeuq.experiments.base import CAL, Experiment, register

SAMPLER = 'chains = 2, warmup = 50, samples = 100, n_predictive = 100, prior = "data", likelihood = "sum"'
METHODS = {
    "laplace": 'n_maps = 8, map_steps = 150, samples = 300, n_predictive = 100, prior = "data", likelihood = "sum"',
    "nuts-numpyro": SAMPLER + ", max_tree_depth = 5",
    "hmc-numpyro": SAMPLER,  # not fitted by default (see DEFAULT_METHODS): HMC under this likelihood is slow
}
DEFAULT_METHODS = ("laplace", "nuts-numpyro")
SCENARIOS = (("surface_points", "n = 100"), ("lv_only", "n = 100"))
SPLIT = "val"

MISFIT = register(Experiment(
    name="misfit",
    description=("fits on the cohort's val split that the misfit model is fitted from (`shapeuq fit-misfit`): "
                 "per-point residuals, std, data distance and surface"),
    metrics=("misfit_data", "calibration"),
    metric_options={"misfit_data": CAL, "calibration": CAL},
))


def suite_text(atlas: str, methods: dict[str, str], split: str = SPLIT) -> str:
    """The validation suite (TOML) whose `misfit` experiment the models are fitted from."""
    body = "".join(f'\n[[experiments.misfit.methods]]\nmethod = "{m}"\nparams = {{ {p} }}\n' for m, p in methods.items())
    body += "".join(f'\n[[experiments.misfit.scenarios]]\nscenario = "{s}"\nparams = {{ {p} }}\n' for s, p in SCENARIOS)
    return (f'name = "misfit-{atlas}"\ndescription = "DeepSDF fits on the {split} hearts that the misfit model is '
            f'fitted from"\nseed = 0\natlas = "{atlas}"\n\n[defaults]\ntimeout_s = 900\nrepetitions = 1\n'
            f'dataset = "synthetic"\nshapes = "{split}"\n\n[experiments.misfit]\n{body}')


def collect(store, suite: str) -> dict[str, dict[str, np.ndarray]]:
    """Per method: the concatenated per-point arrays of its ok cells, and the shapes they came from."""
    out: dict[str, dict[str, list]] = {}
    for row in store.rows(suite=suite):
        if row["status"] != Status.OK:
            continue
        arts = row["artifacts"]
        if "misfit_residual" not in arts:
            continue
        acc = out.setdefault(row["method"], {"residual": [], "std": [], "dist": [], "surface": [], "points": [],
                                              "fit_rms": [], "shapes": set(), "cells": 0})
        for name in ("residual", "std", "dist", "surface", "points", "fit_rms"):
            acc[name].append(store.load_array(arts[f"misfit_{name}"]))
        acc["shapes"].add(row["shape"])
        acc["cells"] += 1
    return {m: {**{k: np.concatenate(v[k]) for k in ("residual", "std", "dist", "surface", "points", "fit_rms")},
                "shapes": sorted(v["shapes"]), "cells": v["cells"]} for m, v in out.items()}


def add_run_options(ap: argparse.ArgumentParser, results_note: str = "") -> None:
    """The options of the commands that run validation suites (`fit-misfit`, `calibrate`): the atlas,
    worker processes, results directory and progress bar."""
    ap.add_argument("--atlas", default="default", help="atlas name or checkpoint path (default: default)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--results", default=None, help="results directory of the validation runs "
                    f"(default: results/misfit-<atlas>{results_note}; resumes)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_run_args(ap: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """`ap`'s arguments, `--jobs` checked (the parser exits with its usage on a bad value)."""
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error(f"--jobs must be >= 1, got {args.jobs}")
    return args


def validation_suites(prog: str, args: argparse.Namespace, texts: dict[str, str]) -> tuple[Any, Path, list] | None:
    """(the atlas `args.atlas`, the results directory: `args.results` or results/misfit-<atlas>, and the
    validation suites `texts` (label -> TOML) loaded); None, after saying why on stderr, when the atlas
    cannot load."""
    from shapeuq.core.types import MethodUnavailable
    from shapeuq.methods.deepsdf.atlas import load_atlas
    from shapeuq.runners.discovery import discover
    from shapeuq.runners.suite import load_suite

    try:
        atlas = load_atlas(args.atlas)
    except MethodUnavailable as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return None
    name = Path(str(args.atlas)).stem
    results = Path(args.results or Path("results") / f"misfit-{name}")
    discover()
    suites = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, text in texts.items():
            path = Path(tmp) / f"{label}-{name}.toml"
            path.write_text(text)
            suites.append(load_suite(str(path)))
    return atlas, results, suites


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="shapeuq fit-misfit", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_options(ap)
    ap.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                    help=f"comma-separated subset of {', '.join(METHODS)} (default: {', '.join(DEFAULT_METHODS)})")
    args = parse_run_args(ap, argv)
    methods = {m.strip(): METHODS.get(m.strip()) for m in args.methods.split(",") if m.strip()}
    unknown = sorted(m for m, p in methods.items() if p is None)
    if unknown:
        ap.error(f"unknown method(s) {', '.join(unknown)}; choose from {', '.join(METHODS)}")

    from shapeuq.core.registry import METHODS as REGISTRY
    from shapeuq.methods.deepsdf.misfit_model import fit_misfit, model_key, normalised, save_models
    from shapeuq.runners.execute import run_plan
    from shapeuq.runners.store import Store

    loaded = validation_suites(ap.prog, args, {"misfit": suite_text(str(args.atlas), methods)})
    if loaded is None:
        return 2
    atlas, results, (suite,) = loaded
    print(f"fit-misfit: {len(suite.cells)} validation cells ({', '.join(methods)} x {len(SCENARIOS)} scenarios x "
          f"the {SPLIT} hearts), results in {results}", file=sys.stderr)
    with Store(results) as store, store.lock():
        run_plan(suite.cells, store, suite=suite.name, jobs=args.jobs, quiet=args.quiet)
        data = collect(store, suite.name)
    models = {}
    for method, cls_params in methods.items():
        if method not in data:
            print(f"fit-misfit: no ok validation cell for {method}; its model is not written", file=sys.stderr)
            continue
        d = data[method]
        planned = sum(1 for c in suite.cells if c.method == method)
        if d["cells"] < planned:
            print(f"fit-misfit: {method}: {planned - d['cells']} of {planned} validation cells gave no data (not ok, "
                  "or no mean mesh to score: see `shapeuq status --results DIR`)", file=sys.stderr)
        cell = next(c for c in suite.cells if c.method == method)
        params = REGISTRY.get(method).make_params(cell.params)
        prov = {"method": method, "settings": cls_params, "cohort": atlas.meta.get("cohort", {}).get("version"),
                "shapes": d["shapes"], "cells": d["cells"], "scenarios": [f"{s}({p})" for s, p in SCENARIOS]}
        model = fit_misfit(d["residual"], d["std"], d["dist"], d["surface"], normalised(atlas, d["points"]),
                           d["fit_rms"], provenance=prov)
        models[model_key(method, params)] = model
        print(f"  {method}: theta {np.round(model.theta, 3).tolist()}, {model.provenance['points']} points, "
              f"mean log-likelihood {model.provenance['mean_log_likelihood']:.3f}", file=sys.stderr)
    if not models:
        return 1
    out = save_models(atlas.path, models)
    print(f"fit-misfit: wrote {len(models)} model(s) to {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
