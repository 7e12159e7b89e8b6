"""Are two versions' plain fits the same bit for bit?  Not collected by pytest.

Usage::

    python tests/bench/check_plain_identity.py --out A.json            # on one version
    python tests/bench/check_plain_identity.py --against A.json        # on the other

Fits every Momocs outline (``../shared/data/outlines/*.jsonl``, default plain 2D fit) and the
first ``--psb`` models of the shared PSB training split (default plain 3D fit) and records,
per shape, a SHA-256 of the fitted parameters' bytes (size, eps, rotation, translation), the
EOF's and ``nfev``.  ``--against`` compares with a file written by another version and prints
how many differ (exit status 1 when any does).  It imports the ``shapelib`` that
``PYTHONPATH`` names (run it from outside a checkout, e.g. ``cd /tmp``), and prints its path.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data"

import shapelib  # noqa: E402  (the version on PYTHONPATH: no sys.path insert here)


def _digest(res) -> dict:
    p = res.params
    h = hashlib.sha256()
    for a in (p.size, p.eps, p.rotation, p.translation):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return {"params": h.hexdigest(), "eof": float(res.eof).hex(), "nfev": int(res.nfev)}


def run(n_psb: int) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for f in sorted((DATA / "outlines").glob("*.jsonl")):
        for i, line in enumerate(f.read_text().splitlines()):
            xy = np.asarray(json.loads(line)["points"], float)
            out[f"{f.stem}:{i}"] = _digest(shapelib.fit(xy))
    psb = DATA / "psb-train.npz"
    if n_psb and psb.is_file():
        pts = np.load(psb)["points"][:n_psb].astype(float)
        for i, x in enumerate(pts):
            out[f"psb:{i}"] = _digest(shapelib.fit(x))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the digests here")
    ap.add_argument("--against", type=Path, help="compare with digests written before")
    ap.add_argument("--psb", type=int, default=50, help="PSB models to fit (default 50)")
    args = ap.parse_args()
    got = run(args.psb)
    print(f"{len(got)} fits ({shapelib.__file__})")
    if args.out:
        args.out.write_text(json.dumps(got, indent=1))
        print(f"wrote {args.out}")
    if args.against:
        ref = json.loads(args.against.read_text())
        common = sorted(set(ref) & set(got))
        diff = [k for k in common if ref[k] != got[k]]
        print(f"{len(common)} shapes in both; {len(diff)} differ" +
              (f": {', '.join(diff[:20])}" if diff else " (bit for bit identical)"))
        sys.exit(1 if diff else 0)


if __name__ == "__main__":
    main()
