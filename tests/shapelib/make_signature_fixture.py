"""Write ``tests/shapelib/data/signatures.npz``: signatures of seeded inputs, every space.

Run from the repository root (``python tests/shapelib/make_signature_fixture.py``) only when
a signature space is meant to change (``--keep-inputs``: recompute the vectors of the stored
inputs only, when a change of the code moves a vector by rounding: the samplers that made the
inputs have changed their rounding since, so a full rewrite would replace every input too);
``test_signature_fixture.py`` checks that the code still produces these vectors.  The inputs
(parameters and points) are stored too, so the fixture depends on nothing but
:mod:`shapelib.signature`.  Written by the code of commit 8312a56 (before
:mod:`shapelib.signature` became a package); its vectors last recomputed with
``--keep-inputs`` on branch ``upload`` (the distance moments' power sums: 1 float32 ulp in
entry 33 of the two ``combined-3d`` bare vectors of case 6, nothing else).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
OUT = Path(__file__).resolve().parent / "data" / "signatures.npz"


def cases() -> list[dict[str, Any]]:
    """Seeded inputs: plain (generic, square-ish, near-equal sizes) and extended, 3D and 2D."""
    from shapelib.rotation import random_rotation

    rng = np.random.default_rng(20261221)
    out: list[dict[str, Any]] = []
    plain = [((1.0, 0.6, 0.4), (0.4, 1.3)), ((0.8, 0.8, 0.5), (0.6, 1.8)),
             ((0.7, 0.701, 0.3), (0.9, 0.9)), ((1.0, 0.5), (0.5,)), ((0.9, 0.9), (0.2,)),
             ((0.6, 0.5999), (1.7,))]
    for size, eps in plain:
        dim = len(size)
        out.append({"kind": "plain", "size": np.array(size), "eps": np.array(eps),
                    "rotation": random_rotation(rng, dim), "translation": rng.normal(0, 2, dim)})
    for dim in (3, 2):
        c: dict[str, Any] = {"kind": "extended", "size": np.exp(rng.uniform(-1.0, 0.0, dim)),
                             "rotation": random_rotation(rng, dim),
                             "translation": rng.normal(0, 2, dim)}
        if dim == 3:
            c["controls_eta"] = rng.uniform(0.2, 1.8, 3)
            c["controls_omega"] = rng.uniform(0.2, 1.8, 8)
        else:
            c["controls"] = rng.uniform(0.2, 1.8, 8)
        out.append(c)
    for c in out:  # noisy points near each surface (the sampler's output is stored)
        m = model(c)
        pts = m.sample_surface(400, seed=int(rng.integers(2**31))) if c["kind"] == "extended" \
            else _sample(m, rng)
        c["points"] = pts + rng.normal(0, 0.01 * float(np.max(c["size"])), pts.shape)
    return out


def _sample(p: Any, rng: np.random.Generator) -> np.ndarray:
    from shapelib.superquadric import sample_surface

    return sample_surface(p, 400, seed=int(rng.integers(2**31)))


def model(c: dict[str, Any]) -> Any:
    """The parameter object of a case."""
    if c["kind"] == "plain":
        from shapelib.params import SuperquadricParams

        return SuperquadricParams(size=c["size"], eps=c["eps"], rotation=c["rotation"],
                                  translation=c["translation"])
    from shapelib.extended import ExtendedParams

    keys = ("controls_eta", "controls_omega") if len(c["size"]) == 3 else ("controls",)
    return ExtendedParams(size=c["size"], rotation=c["rotation"], translation=c["translation"],
                          **{k: c[k] for k in keys})


def signatures(c: dict[str, Any]) -> dict[str, np.ndarray]:
    """Every single-model space of the case's dimension, with and without its points (the
    multi-part spaces describe decompositions, not one model)."""
    from shapelib.signature import signature, signature_spaces

    m = model(c)
    out = {}
    for name, spec in signature_spaces().items():
        if spec["spatial_dim"] != len(c["size"]) or spec["model"] == "parts":
            continue
        out[f"{name}|points"] = signature(m, space=name, points=c["points"])
        out[f"{name}|bare"] = signature(m, space=name)
    return out


def stored_cases() -> list[dict[str, Any]]:
    """The inputs the fixture holds now (``i/in/key`` arrays), in order."""
    data = np.load(OUT, allow_pickle=False)
    n = 1 + max(int(k.split("/")[0]) for k in data.files)
    out = []
    for i in range(n):
        c = {k.split("/")[2]: data[k] for k in data.files if k.startswith(f"{i}/in/")}
        c["kind"] = str(c["kind"])
        out.append(c)
    return out


def main() -> None:
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    arrays: dict[str, np.ndarray] = {}
    keep = "--keep-inputs" in sys.argv[1:]
    for i, c in enumerate(stored_cases() if keep else cases()):
        for k, v in c.items():
            arrays[f"{i}/in/{k}"] = np.asarray(v)
        for k, v in signatures(c).items():
            arrays[f"{i}/sig/{k}"] = v
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT, **arrays)
    print(f"wrote {OUT.relative_to(REPO)}: {len(arrays)} arrays")


if __name__ == "__main__":
    main()
