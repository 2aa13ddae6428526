"""Anatomical measurements of a heart, computed from its meshes (not from its parameters)."""

from __future__ import annotations

import numpy as np

from shapeuq.datasets.shape import Shape

# measurement -> (label, unit, range a healthy heart should lie in, or None)
MEASURES = {
    "lv_volume_ml": ("LV cavity volume", "mL", (70.0, 240.0)),
    "rv_volume_ml": ("RV cavity volume", "mL", (70.0, 270.0)),
    "lv_myocardium_ml": ("LV myocardial volume", "mL", (40.0, 150.0)),
    "lv_length_mm": ("LV long axis (epicardial apex to highest basal point, along y)", "mm", (65.0, 110.0)),
    "lv_cavity_length_mm": ("LV cavity long axis (endocardial apex to highest basal point)", "mm", None),
    "lv_diameter_mm": ("LV cavity diameter (largest short-axis slice)", "mm", (40.0, 70.0)),
    "lv_sphericity": ("LV sphericity (cavity diameter / cavity long axis)", "-", None),
    "lv_wall_mm": ("LV wall thickness (mean)", "mm", (4.5, 10.0)),  # per heart; the population mean: 6-10
    "lv_wall_apex_mm": ("LV wall thickness at the apex", "mm", None),
    "rv_wall_mm": ("RV free-wall thickness (mean)", "mm", (2.0, 5.0)),
}

# Healthy population targets: measurement -> (mean, SD, source). Sex-pooled 1:1 from the
# per-sex values: mean = (m1 + m2) / 2, SD^2 = (s1^2 + s2^2) / 2 + ((m1 - m2) / 2)^2.
TARGETS = {
    "lv_volume_ml": (145.0, 34.3, "UK Biobank (Petersen et al. 2017, JCMR 19:18): 166 ± 32 mL men, 124 ± 21 mL women"),
    "rv_volume_ml": (156.0, 40.1, "UK Biobank (Petersen et al. 2017): 182 ± 36 mL men, 130 ± 24 mL women"),
    "lv_myocardium_ml": (84.3, 21.9, "UK Biobank LV mass (Petersen et al. 2017) 103 ± 21 g men, 74 ± 14 g women, at 1.05 g/mL"),
}
WALL_TARGETS = {
    "lv_wall_mm": ((6.0, 10.0), "healthy LV wall 6-10 mm; UK Digital Heart population-mean heart about 6 mm (Bai et al. 2015)"),
    "rv_wall_mm": ((2.0, 5.0), "healthy RV free wall 2-5 mm"),
}
TARGET_TOLERANCE = 0.15  # each healthy split's mean and SD within 15 % of the target's

# Pathological kinds: measurement -> (low, high) that every heart of the kind must meet, checked
# on its measured mesh (None = unbounded).
PATHOLOGY_DEFINITIONS: dict[str, dict[str, tuple[float | None, float | None]]] = {
    "dcm": {"lv_volume_ml": (220.0, None), "lv_wall_mm": (5.0, 7.0), "lv_sphericity": (0.85, None)},
    "hcm": {"lv_wall_mm": (14.0, 20.0), "lv_volume_ml": (None, 145.0)},
    "rv-dilated": {"rv_volume_ml": (250.0, None), "lv_volume_ml": (None, 220.0)},
}
PATHOLOGY_TEXT = {
    "dcm": "dilated cardiomyopathy: LV cavity > 220 mL, mean LV wall 5-7 mm, a more spherical LV "
           "(cavity diameter / long axis > 0.85)",
    "hcm": "hypertrophic cardiomyopathy: mean LV wall 14-20 mm, LV cavity normal or small (<= 145 mL, "
           "the healthy mean)",
    "rv-dilated": "RV dilation: RV cavity > 250 mL, LV cavity normal (<= 220 mL)",
}


def definition_failures(kind: str, m: dict[str, float]) -> list[str]:
    """The parts of a pathological kind's definition that the measurements `m` miss (empty: it holds)."""
    out = []
    for key, (lo, hi) in PATHOLOGY_DEFINITIONS.get(kind, {}).items():
        if (lo is not None and not m[key] > lo) or (hi is not None and not m[key] <= hi):
            out.append(f"{key} = {m[key]:.2f} outside ({lo}, {hi}]")
    return out


_SAMPLES = 4000


def measure(shape: Shape, seed: int = 0) -> dict[str, float]:
    """Volumes, lengths and wall thicknesses of one heart (mm, mL), from its four meshes.

    Wall thicknesses are means over area-uniform surface samples of the distance to the
    opposite wall, leaving out the basal caps (where endo- and epicardium meet) and, for the
    RV, the septum (RV endocardium lying on the LV epicardium).
    """
    rng = np.random.default_rng(seed)
    out = {
        "lv_volume_ml": shape.volume(0),
        "rv_volume_ml": shape.volume(2),
        "lv_myocardium_ml": shape.volume(1) - shape.volume(0),
    }
    epi_y = shape.vertices[1][:, 1]
    out["lv_length_mm"] = float(epi_y.max() - epi_y.min())

    endo = shape.vertices[0]
    y = endo[:, 1]
    diam = []
    for lo in np.arange(y.min() + 2.0, y.max() - 8.0, 2.0):
        band = endo[(y >= lo) & (y < lo + 2.0)][:, [0, 2]]
        if len(band) >= 12:
            diam.append(2.0 * np.linalg.norm(band - band.mean(axis=0), axis=1).mean())
    out["lv_diameter_mm"] = float(max(diam))
    out["lv_cavity_length_mm"] = float(y.max() - y.min())
    out["lv_sphericity"] = out["lv_diameter_mm"] / out["lv_cavity_length_mm"]

    p, _ = shape.sample_surface(_SAMPLES, 0, rng)
    d = np.abs(shape.sdf(p, 1))
    out["lv_wall_mm"] = float(d[d > 1.0].mean())
    apex = endo[np.argmin(y)][None]
    out["lv_wall_apex_mm"] = float(np.abs(shape.sdf(apex, 1))[0])

    p, _ = shape.sample_surface(_SAMPLES, 2, rng)
    free = (shape.sdf(p, 1) > 1.0)
    d = np.abs(shape.sdf(p[free], 3))
    out["rv_wall_mm"] = float(d[d > 0.5].mean())
    return {k: float(v) for k, v in out.items()}
