"""Fixed numbers of the signature spaces: component names, region layout, standardisation.

Every constant here is part of a space's version: changing one changes the vectors of every
stored signature of that space (``tests/shapelib/test_signature_fixture.py`` pins them).
"""

from __future__ import annotations

import numpy as np

from ..descriptors import descriptor_names, distance_names

#: Quantile levels of the log radial ratio in the residual block.
RESIDUAL_QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)

#: Cosine of the cap half-angle around each model axis (30 degrees) and the smallest
#: normalised component below which a direction is on an edge band (3D octant regions).
_CAP_COS = float(np.cos(np.radians(30.0)))
_EDGE_MIN = 0.35
#: Number of equal angular sectors of the folded quadrant (2D).
_N_SECTORS = 6
_N_REGIONS_3D = 7


def _n_regions(dim: int) -> int:
    return _N_REGIONS_3D if dim == 3 else _N_SECTORS


#: Mesh resolution of the model-surface area fractions used for bare parameter sets.
_MODEL_RESOLUTION = 48


def _region_names(dim: int) -> list[str]:
    if dim == 3:
        return ["cap1", "cap2", "cap3", "edge1", "edge2", "edge3", "corner"]
    return [f"sector{k}" for k in range(_N_SECTORS)]


def _fine_names(dim: int) -> list[str]:
    """Names of every entry of :func:`residual_profile`, in order."""
    q = [f"lr_q{int(round(100 * t)):02d}" for t in RESIDUAL_QUANTILES]
    regs = _region_names(dim)
    names = q + [f"frac_{r}" for r in regs] + [f"lr_mean_{r}" for r in regs] + [
        f"lr_rms_{r}" for r in regs]
    return names + (descriptor_names() + distance_names() if dim == 3 else [])


def _n_residual(dim: int) -> int:
    """Entries of the profile before the cloud descriptors (all of it in 2D)."""
    return len(RESIDUAL_QUANTILES) + 3 * _n_regions(dim)


def _n_before_distances(dim: int) -> int:
    """Entries of the profile before the distance moments (profiles stored for v2 end here)."""
    return len(_fine_names(dim)) - (len(distance_names()) if dim == 3 else 0)


_COARSE_NAMES = {
    3: ["elong_21", "elong_31", "kurtosis", "kurtosis_axis_max", "kurtosis_axis_min",
        "squareness_x_elong", "kurtosis_x_elong"],
    2: ["elong", "radial_kurtosis", "fourfold", "fourfold_x_elong"],
}


# ----------------------------------------------------------------------------- constants v1
# Coarse block: mean and standard deviation of the raw invariants over 20,000 random shapes
# (semi-axes log-uniform in [0.25, 1], exponents uniform in [0.1, 1.9]; seed 12345).
_COARSE_OFFSET = {
    3: np.array([-0.35615, -0.70934, 10.91934, 0.33526, 0.3314, 0.16445, 0.00004]),
    2: np.array([0.39513, 1.49796, 0.54044, 0.17941]),
}
_COARSE_SPREAD = {
    3: np.array([0.27292, 0.32114, 0.13143, 0.00169, 0.0017, 0.1331, 0.01059]),
    2: np.array([0.24272, 0.14864, 0.40127, 0.27411]),
}
# Fine block: mean and standard deviation of each raw residual-profile entry over a reference
# collection of fits (3D: the 904 PSB training models; 2D: the 968 Momocs outlines), to 2
# significant digits.
# Only the scale of each component is taken from the data; no labels are used.
_FINE_OFFSET = {
    3: np.array([-0.41, -0.14, -0.022, 0.054, 0.16, 0.11, 0.086, 0.1, 0.13, 0.15, 0.16, 0.27,
                 -0.072, -0.065, -0.043, -0.064, -0.066, -0.08, -0.067, 0.2, 0.18, 0.17, 0.18,
                 0.19, 0.21, 0.2]),
    2: np.array([-0.2, -0.077, 0.0021, 0.04, 0.08, 0.13, 0.17, 0.22, 0.2, 0.15, 0.12, -0.02,
                 -0.023, -0.03, -0.021, -0.014, -0.021, 0.077, 0.086, 0.095, 0.079, 0.06,
                 0.062]),
}
_FINE_SPREAD = {
    3: np.array([0.26, 0.091, 0.031, 0.026, 0.099, 0.092, 0.072, 0.1, 0.081, 0.084, 0.093, 0.084,
                 0.2, 0.18, 0.13, 0.12, 0.11, 0.15, 0.1, 0.21, 0.2, 0.16, 0.15, 0.15, 0.17,
                 0.14]),
    2: np.array([0.22, 0.062, 0.026, 0.021, 0.043, 0.072, 0.052, 0.088, 0.087, 0.062, 0.083,
                 0.062, 0.054, 0.04, 0.039, 0.049, 0.064, 0.1, 0.098, 0.091, 0.078, 0.083,
                 0.11]),
}
#: Raw residual-profile entries kept in each plain space (indices into residual_profile).
_FINE_KEEP = {
    # 3D: every entry but the median quantile (which a least-squares fit holds near 0)
    3: [0, 1, 3, 4, *range(5, 5 + 3 * _N_REGIONS_3D)],
    # 2D: no sector fractions -- they follow the fitted angle, and at 1 % noise their jitter
    # cost 6 % of the invariance benchmark's nearest-neighbour hits for no retrieval gain
    2: [0, 1, 3, 4, *range(5 + _N_SECTORS, 5 + 3 * _N_SECTORS)],
}
#: Weight of the fine block relative to the coarse one.  2D: 0.5, because the 2D coarse block
#: has only 4 components (measured: at 1.0 the residual jitter of fits at 1 % noise starts to
#: compete with the coarse distances between distinct shapes; outline retrieval is unchanged).
_FINE_WEIGHT = {3: 1.0, 2: 0.5}

#: Fixed angles at which extended exponent functions are resampled (folded, radians).
_ETA_SAMPLES = np.radians([0.0, 22.5, 45.0, 67.5, 90.0])
_OMEGA_SAMPLES = np.radians([0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0])
_THETA_SAMPLES = _OMEGA_SAMPLES
#: One unit of the extended ``model`` level, in exponent units.
_EXPONENT_UNIT = 0.1


#: Weight of the ``superquadric-3d-v2`` data level against its coarse level (whose components
#: are the v1 coarse ones, unchanged).  The data components have unit within-shape variance
#: at the calibration's noise level; the coarse ones vary across PSB models with a standard
#: deviation of 1-2.4 and jump between fit basins on ill-fitting shapes.  3 was chosen by
#: looking at PSB retrieval, the invariance benchmark and the real scans (in sample): at 1.5
#: two molar scans stop finding themselves; at 6 the coarse level barely counts.
DATA_WEIGHT = 3.0
#: Length of the ``superquadric-3d-v2`` data level.
_N_DATA = 25

#: Weight of the ``parts`` level of the ``superquadric-parts`` spaces (against the model
#: level's DATA_WEIGHT): the part set is coarser information than the model's shape.
PARTS_WEIGHT = 0.5

#: Weight of the coarse level of ``extended-3d-v2`` against its calibrated surface level
#: (whose components have unit within-shape variance over fitted halves).
EXTENDED_V2_COARSE_WEIGHT = 1.0
