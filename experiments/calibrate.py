"""`shapeuq calibrate`: calibrate Laplace's latent predictive on the validation hearts, and compare the
misfit model with one-parameter baselines by leave-one-heart-out cross-validation.

Runs (through the ordinary runner, resumable, in the store `shapeuq fit-misfit` uses, so its
Laplace cells are reused) the `misfit` experiment's Laplace fits of the cohort's `val` hearts
(`fit_misfit.METHODS["laplace"]`, both of its scenarios) and the same fits under tempered
likelihoods (zeta2 times each temperature of the grid; the first scenario only, to bound the
cost), then fits, per the module docstring of `predictive_fit`:

- conformal: per scenario, the heart scores on the area-uniform points of the true surfaces (the
  points of `calibration_truth`, recomputed from each cell's posterior draws) per surface and pooled,
  and the scales at rank k = ceil((n + 1)(1 - alpha));
- inflation: the std multiplier of least validation CRPS (both scenarios' mesh-node data, the
  data the misfit model is fitted on);
- temperature: the grid temperature of least validation CRPS (the first scenario's mesh-node data);
- leave-one-heart-out: for each val heart, the misfit model, the inflation and the temperature
  fitted on the other hearts and scored (held-out CRPS) on it; the misfit parameters' jackknife
  standard errors over those fits.

Writes `<atlas>.calibration.json` beside the checkpoint (read by `methods/calibrated.py`) and prints
the numbers.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.stats import t as t_dist

from shapeuq.core.status import Status
from shapeuq.experiments import fit_misfit
from shapeuq.experiments import predictive_fit as pf

BASE = "laplace"
TEMPERATURES = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 1.7, 3.0, 10.0, 30.0, 100.0, 300.0)
LEVEL = 0.9
ALPHA = 0.2
TRUTH_POINTS = 500  # per surface, as `calibration_truth` scores them
ARRAYS = ("residual", "std", "dist", "surface", "points", "fit_rms")


def tempered_suite_text(atlas: str, temperatures: tuple[float, ...]) -> str:
    """The tempered fits (zeta2 = each temperature other than 1) under the first scenario of `fit_misfit`."""
    scenario, sparams = fit_misfit.SCENARIOS[0]
    grid = ", ".join(repr(float(t)) for t in temperatures if t != 1.0)
    return (f'name = "calibrate-{Path(atlas).stem}"\ndescription = "tempered Laplace fits on the {fit_misfit.SPLIT} '
            f'hearts"\nseed = 0\natlas = "{atlas}"\n\n[defaults]\ntimeout_s = 900\nrepetitions = 1\n'
            f'dataset = "synthetic"\nshapes = "{fit_misfit.SPLIT}"\n\n[experiments.misfit]\n\n'
            f'[[experiments.misfit.methods]]\nmethod = "{BASE}"\nlabel = "{BASE} (tempered)"\n'
            f'params = {{ {fit_misfit.METHODS[BASE]} }}\nsweep = {{ zeta2 = [{grid}] }}\n\n'
            f'[[experiments.misfit.scenarios]]\nscenario = "{scenario}"\nparams = {{ {sparams} }}\n')


def collect(store, suites: list[str]) -> dict[tuple[float, str, str], dict]:
    """{(zeta2, shape, scenario): the cell's misfit arrays, its sample CRPS, draws and time} over ok rows."""
    out = {}
    for suite in suites:
        for row in store.rows(suite=suite):
            arts = row["artifacts"]
            if row["status"] != Status.OK or row["method"] != BASE or "misfit_residual" not in arts:
                continue
            cell = {name: store.load_array(arts[f"misfit_{name}"]) for name in ARRAYS}
            cell.update(crps_samples=row["metrics"].get("crps_mm"), latents=store.load_array(arts["latent_samples"]),
                        wall_s=row["diagnostics"].get("time.total_s", 0.0), params=row["params"], key=row["key"])
            out[(float(row["params"]["zeta2"]), row["shape"], row["scenario"])] = cell
    return out


def truth_points_data(atlas, cells: dict, planned: dict, n_predictive: int) -> dict[str, dict[str, list]]:
    """Per scenario key: the heart ids and, per heart and surface, the standardised residuals on
    the true surface's area-uniform points under the cell's latent predictive (`planned`: the
    suites' cells by key, whose observations are regenerated to name their scenario exactly)."""
    from shapeuq.core.registry import DATASETS, SCENARIOS
    from shapeuq.methods.deepsdf.predictive_calibration import scenario_key
    from shapeuq.methods.deepsdf.reconstruction import LatentReconstruction
    from shapeuq.methods.latent_method import thin_pooled
    from shapeuq.metrics.calibration import evaluation_points

    out: dict[str, dict[str, list]] = {}
    for (zeta2, shape_id, _), cell in sorted(cells.items()):
        if zeta2 != 1.0:
            continue
        c = planned[cell["key"]]
        shape = DATASETS.get(c.dataset).load(c.shape)
        obs = SCENARIOS.get(c.scenario)(shape, c.observation_rng(), **c.scenario_params)
        rec = LatentReconstruction(atlas, thin_pooled(cell["latents"], n_predictive))
        t = []
        for s in range(4):
            pts, _ = evaluation_points(shape, None, s, "gt_surface", max_points=TRUTH_POINTS, seed=0)
            pred = rec.predictive(pts, s)
            t.append(pf.standardised(pred.mean, pred.std, LEVEL))  # the truth is 0 on the true surface
        entry = out.setdefault(scenario_key(obs.scenario, obs.params),
                               {"label": f"{c.scenario}({_params_text(c.scenario_params)})", "shapes": [], "t": []})
        entry["shapes"].append(shape_id)
        entry["t"].append(t)
    return out


def _params_text(params: dict) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in sorted(params.items()))


def conformal(data: dict[str, dict[str, list]], alpha: float) -> dict:
    """Per scenario: heart scores per surface and pooled, and the scales at rank k."""
    out = {}
    for key, d in data.items():
        per_surface = np.array([[pf.heart_score(t[s], LEVEL) for s in range(4)] for t in d["t"]])  # (n, 4)
        pooled = np.array([pf.heart_score(np.concatenate(t), LEVEL) for t in d["t"]])
        scales = [pf.conformal_scale(per_surface[:, s], alpha) for s in range(4)]
        scale, k, guarantee = pf.conformal_scale(pooled, alpha)
        out[key] = {"scenario": d["label"], "shapes": d["shapes"], "n": len(pooled), "k": k, "guarantee": guarantee,
                    "surface": {"scales": [c for c, _, _ in scales], "scores": per_surface.T.tolist()},
                    "heart": {"scale": scale, "scores": pooled.tolist()}}
    return out


def _stack(cells: list[dict], names=ARRAYS) -> dict[str, np.ndarray]:
    return {n: np.concatenate([c[n] for c in cells]) for n in names}


def _misfit_fit(atlas, cells: list[dict]):
    from shapeuq.methods.deepsdf.misfit_model import fit_misfit as fit, normalised

    d = _stack(cells)
    return fit(d["residual"], d["std"], d["dist"], d["surface"], normalised(atlas, d["points"]), d["fit_rms"])


def _misfit_crps(atlas, model, cells: list[dict]) -> float:
    from shapeuq.methods.deepsdf.misfit_model import normalised

    d = _stack(cells)
    v = model.variance(d["dist"], d["std"], d["surface"], normalised(atlas, d["points"]), d["fit_rms"])
    return pf.mean_crps(d["residual"], np.sqrt(d["std"].astype(np.float64) ** 2 + v))


def _temperature(cells: dict, grid: tuple[float, ...], shapes: list[str], scenario: str) -> tuple[float, list[float]]:
    crps = [pf.mean_crps(*_pair(_stack([cells[(t, s, scenario)] for s in shapes]))) for t in grid]
    return pf.choose_temperature(np.array(grid), np.array(crps)), crps


def _pair(d: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return d["residual"], d["std"]


def cross_validate(atlas, cells: dict, grid: tuple[float, ...], scenarios: list[str]) -> dict:
    """Leave-one-heart-out: per held-out val heart, each predictive fitted on the other hearts and its
    CRPS on the held-out heart's cells (per scenario); the misfit parameters fitted on every heart,
    their jackknife standard errors over the leave-one-out fits and the t-interval (n - 1 degrees of
    freedom) they give."""
    base = {k: c for k, c in cells.items() if k[0] == 1.0}
    hearts = sorted({k[1] for k in base})
    temp_scenario = scenarios[0]
    held: dict[str, dict[str, list]] = {sc: defaultdict(list) for sc in scenarios}
    thetas, temps, infls = [], [], []
    for h in hearts:
        train = [c for k, c in base.items() if k[1] != h]
        model = _misfit_fit(atlas, train)
        c = pf.choose_inflation(*_pair(_stack(train)))
        others = [s for s in hearts if s != h and all((t, s, temp_scenario) in cells for t in grid)]
        t_star, _ = _temperature(cells, grid, others, temp_scenario)
        thetas.append(model.theta)
        temps.append(t_star)
        infls.append(c)
        for sc in scenarios:
            test = [base[(1.0, h, sc)]] if (1.0, h, sc) in base else []
            if not test:
                continue
            r, s = _pair(_stack(test))
            held[sc]["heart"].append(h)
            held[sc]["latent"].append(pf.mean_crps(r, s))
            held[sc]["inflated"].append(pf.mean_crps(r, c * s))
            held[sc]["misfit"].append(_misfit_crps(atlas, model, test))
            if sc == temp_scenario and (t_star, h, sc) in cells:
                held[sc]["tempered"].append(pf.mean_crps(*_pair(cells[(t_star, h, sc)])))
    mean, se = pf.jackknife(np.array(thetas))
    full = _misfit_fit(atlas, list(base.values())).theta  # what `shapeuq fit-misfit` fits from these cells
    half = t_dist.ppf(0.975, len(hearts) - 1) * se
    per_scenario = {}
    for sc, d in held.items():
        means = {name: float(np.mean(v)) for name, v in d.items() if name != "heart"}
        per_scenario[sc] = {"hearts": d["heart"], "crps_mm": {n: [float(x) for x in v] for n, v in d.items()
                                                               if n != "heart"}, "mean_crps_mm": means}
    return {"scenarios": per_scenario, "temperatures": temps, "inflations": infls,
            "misfit_theta_loho": [list(map(float, t)) for t in thetas],
            "misfit_theta": full.tolist(), "misfit_theta_jackknife_mean": mean.tolist(),
            "misfit_theta_jackknife_se": se.tolist(),
            "misfit_theta_interval95": [[float(a - b), float(a + b)] for a, b in zip(full, half)]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="shapeuq calibrate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    fit_misfit.add_run_options(ap, ", shared with fit-misfit")
    ap.add_argument("--alpha", type=float, default=ALPHA,
                    help=f"conformal miscoverage: the scale is the ceil((n+1)(1-alpha))-th heart score (default {ALPHA})")
    ap.add_argument("--temperatures", default=",".join(f"{t:g}" for t in TEMPERATURES),
                    help="comma-separated likelihood temperatures, 1 included (default: %(default)s)")
    args = fit_misfit.parse_run_args(ap, argv)
    try:
        grid = tuple(sorted({float(t) for t in args.temperatures.split(",") if t.strip()}))
    except ValueError:
        ap.error(f"--temperatures must be comma-separated numbers, got {args.temperatures!r}")
    if 1.0 not in grid or min(grid) <= 0:
        ap.error(f"--temperatures must be positive and include 1 (the untempered fit), got {args.temperatures!r}")
    if not 0 < args.alpha < 1:
        ap.error(f"--alpha must lie strictly between 0 and 1, got {args.alpha}")

    from shapeuq.core.digest import file_sha256
    from shapeuq.core.registry import METHODS as REGISTRY
    from shapeuq.methods.calibrated import BASE_FIELDS
    from shapeuq.methods.deepsdf.predictive_calibration import base_key, calibration_path
    from shapeuq.runners.execute import run_plan
    from shapeuq.runners.store import Store

    texts = {"misfit": fit_misfit.suite_text(str(args.atlas), {BASE: fit_misfit.METHODS[BASE]})}
    if len(grid) > 1:
        texts["calibrate"] = tempered_suite_text(str(args.atlas), grid)
    loaded = fit_misfit.validation_suites(ap.prog, args, texts)
    if loaded is None:
        return 2
    atlas, results, suites = loaded
    print(f"calibrate: {sum(len(s.cells) for s in suites)} validation cells ({BASE} on the {fit_misfit.SPLIT} "
          f"hearts; temperatures {', '.join(f'{t:g}' for t in grid)}), results in {results}", file=sys.stderr)
    started = time.perf_counter()
    with Store(results) as store, store.lock():
        for suite in suites:
            run_plan(suite.cells, store, suite=suite.name, jobs=args.jobs, quiet=args.quiet)
        cells = collect(store, [s.name for s in suites])
    run_s = time.perf_counter() - started
    fit_started = time.perf_counter()
    scenarios = sorted({k[2] for k in cells if k[0] == 1.0}, key=[s for s, _ in fit_misfit.SCENARIOS].index)
    base_cells = [c for k, c in sorted(cells.items()) if k[0] == 1.0]
    hearts = sorted({k[1] for k in cells if k[0] == 1.0})
    if len(hearts) < 2 or not scenarios:
        print(f"calibrate: {len(hearts)} val heart(s) with ok {BASE} cells; need at least 2 "
              "(see `shapeuq status --results DIR`)", file=sys.stderr)
        return 1
    missing = sorted({c.shape for s in suites for c in s.cells} - set(hearts))
    if missing:
        print(f"calibrate: no data from {', '.join(missing)} (cells not ok, or no mean mesh to score); the "
              "calibration uses the other hearts, which are then a selected subset, not the whole val split",
              file=sys.stderr)
    temp_scenario = fit_misfit.SCENARIOS[0][0]
    temp_hearts = [h for h in hearts if all((t, h, temp_scenario) in cells for t in grid)]
    params = REGISTRY.get(BASE).make_params(base_cells[0]["params"])
    key = base_key(BASE, params, BASE_FIELDS)

    planned = {c.key: c for s in suites for c in s.cells}
    try:
        conf = conformal(truth_points_data(atlas, cells, planned, params.n_predictive), args.alpha)
    except ValueError as exc:
        print(f"shapeuq calibrate: {exc}", file=sys.stderr)
        return 2
    pooled = _stack(base_cells)
    inflation = pf.choose_inflation(*_pair(pooled))
    t_star, t_crps = _temperature(cells, grid, temp_hearts, temp_scenario)
    t_samples = [float(np.mean([cells[(t, h, temp_scenario)]["crps_samples"] for h in temp_hearts])) for t in grid]
    cv = cross_validate(atlas, cells, grid, scenarios)
    fit_s = time.perf_counter() - fit_started
    cells_wall_s = float(sum(c["wall_s"] for c in cells.values()))
    prov = {"method": BASE, "settings": fit_misfit.METHODS[BASE], "cohort": atlas.meta.get("cohort", {}).get("version"),
            "shapes": hearts, "scenarios": [f"{s}({p})" for s, p in fit_misfit.SCENARIOS],
            "atlas_sha256": file_sha256(atlas.path),
            "fitted_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "cells": len(cells), "cells_wall_s": cells_wall_s, "fit_s": fit_s}
    entry = {
        **prov,
        "conformal": {"level": LEVEL, "alpha": args.alpha, "points": "gt_surface", "max_points": TRUTH_POINTS,
                      "scenarios": conf},
        "inflation": {"scale": inflation, "val_crps_mm": pf.mean_crps(pooled["residual"], inflation * pooled["std"]),
                      "val_crps_latent_mm": pf.mean_crps(*_pair(pooled)), "scenarios": scenarios,
                      "points": int(len(pooled["residual"]))},
        "temperature": {"temperature": t_star, "grid": list(grid), "val_crps_mm": t_crps,
                        "val_crps_samples_mm": t_samples, "scenario": temp_scenario, "shapes": temp_hearts},
        "cross_validation": cv,
    }
    out = calibration_path(atlas.path)
    data = json.loads(out.read_text()) if out.is_file() else {"models": {}}
    data["models"][key] = entry
    out.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    report(entry, run_s)
    print(f"calibrate: wrote {out}", file=sys.stderr)
    return 0


def report(entry: dict, run_s: float) -> None:
    """The fitted numbers, readable."""
    say = lambda msg: print(msg, file=sys.stderr)  # noqa: E731
    say(f"  validation cells: {entry['cells']} ({entry['cells_wall_s']:.0f} s of cell wall time; this run {run_s:.0f} s, "
        f"fits {entry['fit_s']:.0f} s)")
    for sc in entry["conformal"]["scenarios"].values():
        say(f"  conformal {sc['scenario']}: n = {sc['n']}, k = {sc['k']}, P(coverage >= {LEVEL:g}) >= "
            f"{sc['guarantee']:.3f}; scales per surface {np.round(sc['surface']['scales'], 3).tolist()}, "
            f"one scale {sc['heart']['scale']:.3f}")
    inf, tmp = entry["inflation"], entry["temperature"]
    say(f"  inflation x{inf['scale']:.3f}: val CRPS {inf['val_crps_mm']:.4f} mm (latent {inf['val_crps_latent_mm']:.4f})")
    say(f"  temperature {tmp['temperature']:g} on {tmp['scenario']}: val CRPS by T "
        + ", ".join(f"{t:g}: {c:.4f}" for t, c in zip(tmp["grid"], tmp["val_crps_mm"])))
    cv = entry["cross_validation"]
    for sc, d in cv["scenarios"].items():
        say(f"  leave-one-heart-out {sc} ({len(d['hearts'])} hearts), held-out CRPS mm: "
            + ", ".join(f"{n} {m:.4f}" for n, m in d["mean_crps_mm"].items()))
    say(f"  LOHO temperatures {cv['temperatures']}, inflations {np.round(cv['inflations'], 3).tolist()}")
    say(f"  misfit theta {np.round(cv['misfit_theta'], 3).tolist()}, jackknife se "
        f"{np.round(cv['misfit_theta_jackknife_se'], 3).tolist()}; 95 % intervals "
        + ", ".join(f"[{a:.2f}, {b:.2f}]" for a, b in cv["misfit_theta_interval95"]))


if __name__ == "__main__":
    raise SystemExit(main())
