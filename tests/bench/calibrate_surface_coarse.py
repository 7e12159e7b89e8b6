"""Derive the coarse-level constants of ``combined-3d-v2`` (surface invariants; no data used).

Run from the repository root (about a minute)::

    python tests/bench/calibrate_surface_coarse.py

It writes ``shapelib/_signature_surface.py``; the result is deterministic (fixed seed).

The coarse level of ``combined-3d-v2`` is the seven rotation invariants of the *surface* (area)
moments of the fitted superquadric, orders 2 and 4
(:func:`shapelib.signature.moments._surface_raw_3d`).  Like the v1 coarse level (the solid
moments' invariants), each is standardised by its mean and standard deviation over random
shapes: semi-axes log-uniform in [0.25, 1], exponents uniform in [0.1, 1.9] (seed 12345;
2,000 shapes, as the integration costs ~20 ms a shape; v1 used 20,000 closed-form ones).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from shapelib.signature.moments import SURFACE_RESOLUTION, _surface_raw_3d  # noqa: E402

OUT = REPO / "shapelib" / "_signature_surface.py"
N_SHAPES, SEED = 2000, 12345


def calibrate() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(SEED)
    raw = np.array([_surface_raw_3d(np.exp(rng.uniform(np.log(0.25), 0.0, 3)),
                                    rng.uniform(0.1, 1.9, 2)) for _ in range(N_SHAPES)])
    return raw.mean(axis=0), raw.std(axis=0)


def main() -> None:
    mean, spread = calibrate()
    body = (
        '"""Constants of the ``combined-3d-v2`` coarse level (generated, do not edit).\n\n'
        "Written by ``tests/bench/calibrate_surface_coarse.py``: mean and standard deviation "
        "of\n:func:`shapelib.signature.moments._surface_raw_3d` (mesh resolution "
        f"{SURFACE_RESOLUTION}) over {N_SHAPES:,}\nrandom superquadrics (semi-axes "
        "log-uniform in [0.25, 1], exponents uniform in [0.1, 1.9];\n"
        f'seed {SEED}).\n"""\n\nimport numpy as np\n\n'
        f"OFFSET = np.array([{', '.join(f'{v:.6g}' for v in mean)}])\n"
        f"SPREAD = np.array([{', '.join(f'{v:.6g}' for v in spread)}])\n")
    OUT.write_text(body)
    print(f"wrote {OUT.relative_to(REPO)}: offset {np.round(mean, 5)}, spread "
          f"{np.round(spread, 5)}")


if __name__ == "__main__":
    main()
