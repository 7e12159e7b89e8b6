"""Constants of the ``combined-3d-v2`` coarse level (generated, do not edit).

Written by ``tests/bench/calibrate_surface_coarse.py``: mean and standard deviation of
:func:`shapelib.signature.moments._surface_raw_3d` (mesh resolution 48) over 2,000
random superquadrics (semi-axes log-uniform in [0.25, 1], exponents uniform in [0.1, 1.9];
seed 12345).
"""

import numpy as np

OFFSET = np.array([-0.308448, -0.592467, 9.20948, 0.34707, 0.318925, 0.108293, 0.0567679])
SPREAD = np.array([0.241136, 0.27529, 0.116555, 0.0071951, 0.00783986, 0.0981897, 0.0440897])
