"""How each experiment is shown: title, headline columns, ranking column, table notes; the README's findings block.

Presentation only: the CSV files keep every column. An experiment without an entry (a plugin's)
shows all its columns except the 20 per-level coverages and is ranked by its first column.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

GEOMETRY_NOTE = ("CD: Chamfer distance, unsquared and symmetric (mean of the two directed mean "
                 "point-to-surface distances, 30,000 area-uniform points per mesh); HD: Hausdorff distance "
                 "(max of the two directed maxima); HD95: the same with 95th percentiles; all in mm, "
                 "averaged over the surfaces a method covers.")
CALIBRATION_NOTE = ("AC/ECE: the paper's eq. (12)-(13) over 20 levels q = 0.05..1.00, on the nodes of each "
                    "method's own mean/MAP mesh; CRPS in mm (fair sample estimator, Gaussian closed form); "
                    "sharpness90: mean width of the central 90% interval. A point estimate (MAP) has zero "
                    "spread, so its ECE is large by construction: it scores geometry, not calibration.")
REFERENCE_NOTE = ("Rows marked (reference) know the ground truth: `oracle` is calibrated by construction, "
                  "`overconfident` has the same mean and a std divided by 4, `error-oracle`'s std is its own "
                  "true error (AUSE 0, Spearman 1 by construction, yet not calibrated).")
CI_NOTE = "Cells: mean [95% percentile-bootstrap interval] over hearts and repetitions; n = cells with status ok."


@dataclass(frozen=True)
class Layout:
    title: str
    columns: tuple[str, ...]
    rank_by: str
    notes: tuple[str, ...] = field(default_factory=tuple)
    summary: str = ""


LAYOUTS: dict[str, Layout] = {
    "sparsity": Layout(
        "Sparsity (the paper's Fig. 1)",
        ("abs_sdf_nodes_mm", "node_abs_sdf_median_mm", "node_std_median_mm", "mean_std_mm", "cd_mm", "ece",
         "crps_mm", "runtime_s"),
        "abs_sdf_nodes_mm", (GEOMETRY_NOTE, CALIBRATION_NOTE),
        "NUTS from 20 l LV points in the lower l/5 of the y-range (l = 1..5); MMSE mesh nodes."),
    "samplers": Layout(
        "Samplers (the paper's Fig. 2)",
        ("ece", "crps_mm", "sharpness90_mm", "mean_std_mm", "rhat_max", "ess_bulk_mean", "cd_mm", "runtime_s"),
        "ece", (CALIBRATION_NOTE, GEOMETRY_NOTE, REFERENCE_NOTE),
        "Laplace (multimodal), HMC and NUTS on Pyro and NumPyro, on the same observations."),
    "cost": Layout(
        "Cost (the paper's Table I)",
        ("ess_bulk_mean", "runtime_s", "grad_evals", "ess_per_s", "ess_per_grad", "warmup_s", "sampling_s",
         "peak_rss_mb"),
        "ess_per_s",
        ("One chain, 50 warm-up steps, 50/100/500 samples; one CPU thread per cell (the paper used a GPU). "
         "ESS: ArviZ bulk ESS (rank-normalised), mean over the latent dimensions.",),
        "Effective sample size, wall time and gradient evaluations per sampler and engine."),
    "multichamber": Layout(
        "Multichamber (the paper's Fig. 3)",
        ("cd_rv_endo_mm", "hd_rv_endo_mm", "cd_rv_epi_mm", "hd_rv_epi_mm", "rv_cert_precision",
         "rv_cert_recall", "rv_cert_f1", "cd_lv_endo_mm", "runtime_s"),
        "cd_rv_endo_mm",
        (GEOMETRY_NOTE, "RV certainty: on a grid of spacing h around the true RV, voxels where |SDF_RV| < h in "
                        "at least half of the posterior samples; precision = their fraction within 2h of the "
                        "true RV endocardium, recall = the fraction of true-surface voxels placed within 2h."),
        "200 LV points only: how well is the unobserved RV inferred?"),
    "baselines": Layout(
        "Baselines (the paper's Fig. 4)",
        ("ece", "ece_dist", "crps_mm", "crps_dist_mm", "sharpness90_mm", "cd_mm", "hd_mm", "ece_on_spsr_nodes", "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, GEOMETRY_NOTE, REFERENCE_NOTE,
         "SPSR and BSSD need oriented normals (oracle or estimated with open3d); neither implicit is a "
         "distance: ece/crps score the raw implicit and its std (as the paper does), ece_dist/crps_dist divide "
         "mean and std by |grad mean| to express them in mm (the methods `spsr-dist`/`bssd-dist` do the same). "
         "ece_on_spsr_nodes: each method's predictive on the nodes of SPSR's mean mesh (a 32^3 SPSR fit of the "
         "same observation), as the paper compares."),
        "Uncertainty-aware surface reconstruction without a shape prior, on the same observations."),
    "noise": Layout(
        "Noise (the paper's Fig. 5)",
        ("zeta2_mean", "ece", "crps_mm", "mean_std_mm", "cd_mm", "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, "zeta2_mean: posterior mean of the noise variance zeta^2 (prior U(0, 10) mm^2) when it "
                           "is sampled jointly with the latent code."),
        "100 LV points with injected noise sigma_in along the normal; zeta^2 fixed or inferred."),
    "wellspecified": Layout(
        "Well-specified control: data from the atlas itself",
        ("ece", "ece_floor", "ece_near", "crps_mm", "mean_std_mm", "spearman_std_err", "rhat_max", "ess_bulk_mean",
         "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, "Truth S(., z*) with z* drawn from the atlas's data prior; observations "
                           "s_k = S(x_k, z*) + N(0, 4 mm^2) at 100 points on its four surfaces; ordinary likelihood "
                           "with the true zeta^2. ece_floor: the ECE the predictive gets against one of its own "
                           "held-out draws (what one replicate's ECE cannot go below); ece_near: at points within "
                           "2 mm of the true surfaces."),
        "Observations generated by the model the samplers assume: what stays miscalibrated is inference error."),
    "ood": Layout(
        "Out of distribution: pathological hearts",
        ("ece", "mean_std_mm", "ause", "ause_const", "spearman_std_err", "crps_mm", "cd_mm", "runtime_s"),
        "ece",
        (CALIBRATION_NOTE, GEOMETRY_NOTE, "The findings compare each method's std, CRPS and AUSE here with "
                                          "its rows on the healthy hearts (the samplers experiment's, same "
                                          "observation model, when this suite's ood experiment has no healthy hearts)."),
        "Pathological test hearts (dilated, hypertrophic, RV-dilated), 100 points on all four surfaces."),
}


def layout_for(experiment: str, columns: list[str]) -> Layout:
    """The layout of an experiment, or a generic one over the columns it has."""
    if experiment in LAYOUTS:
        return LAYOUTS[experiment]
    shown = tuple(c for c in columns if not c.startswith("ac_q"))
    return Layout(experiment, shown, shown[0] if shown else "runtime_s", (CALIBRATION_NOTE, GEOMETRY_NOTE))


FINDINGS_BEGIN = "<!-- findings:begin (written by `shapeuq publish`; edits between the markers are overwritten) -->"
FINDINGS_END = "<!-- findings:end -->"


def findings_block(found: list, prov: dict, board_readme: Path, readme: Path) -> list[str]:
    """The lines between the markers: where the verdicts come from, then one line per finding."""
    link = os.path.relpath(board_readme, readme.parent).replace(os.sep, "/")
    head = (f"The paper's claims, checked on the published leaderboard ([{link}]({link}); suite "
            f"{prov['suite']}, {prov['cells']} cells, revision {prov['git_revision']}, {prov['date']}):")
    return [head, ""] + [f.markdown() for f in found] if found else [
        head, "", "- no experiment of this suite makes one of the paper's checked claims."]


def write_findings_block(readme: Path, found: list, prov: dict, board_readme: Path) -> Path:
    """Rewrite the block between FINDINGS_BEGIN and FINDINGS_END in `readme` (everything else stays)."""
    text = readme.read_text()
    begin = next((i for i, ln in enumerate(text.splitlines()) if ln.startswith(FINDINGS_BEGIN[:20])), None)
    end = next((i for i, ln in enumerate(text.splitlines()) if ln.strip() == FINDINGS_END), None)
    if begin is None or end is None or end < begin:
        raise ValueError(f"{readme} has no findings block; put the lines {FINDINGS_BEGIN!r} and {FINDINGS_END!r} "
                         "where the findings belong, or publish with --no-readme")
    lines = text.splitlines()
    new = lines[: begin] + [FINDINGS_BEGIN] + findings_block(found, prov, board_readme, readme) + lines[end:]
    readme.write_text("\n".join(new) + ("\n" if text.endswith("\n") else ""))
    return readme
