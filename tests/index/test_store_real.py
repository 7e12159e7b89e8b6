"""End to end with the real shapelib core: retrieval quality, parallel ingest, real scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from store_helpers import REPO

from index import ShapeDB
from index.demo import build_library
from index.errors import BadRequest

DATA = REPO.parent / "shared" / "data"


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.slow
def test_library_precision_and_rerun(tmp_path: Path) -> None:
    with ShapeDB(tmp_path / "lib.db") as db:
        s = build_library(db, n_per_class=6, seed=0, n_points=1500)
        assert s["specimens"] == 36 and s["stored"] == 36
        assert s["precision_at_k"] >= 0.9, s["per_class"]
        assert s["rerun"]["match"], s["rerun"]
        assert s["query"]["results"][0]["label"] == "sphere"
        again = build_library(db, n_per_class=6, seed=0, n_points=1500)
        assert again["exists"] == 36 and again["stored"] == 0  # idempotent
        assert db.check()["ok"]


def test_real_fit_provenance(tmp_path: Path) -> None:
    import shapelib

    pts = shapelib.generate(model="superquadric", size=(1, 2, 3), eps=(0.5, 1.0), n=1500,
                            seed=3)
    with ShapeDB(tmp_path / "p.db") as db:
        item = db.ingest_points(pts, name="p", label="x")
        f = db.get_fit(item["fit_ids"][0])
        assert f["signature_space"] in shapelib.signature_spaces()
        assert f["versions"]["numpy"] == np.__version__ and f["versions"]["kernels"]
        assert f["fit_kwargs"]["seed"] == 0 and f["nfev"] > 0
        # the stored config reproduces the fit exactly
        res = shapelib.fit(pts, **f["fit_kwargs"])
        assert np.array_equal(np.asarray(res.signature, np.float32),
                              np.asarray(f["signature"], np.float32))


def test_fits_stored_in_another_space_keep_it(tmp_path: Path) -> None:
    """Fits stored in a space other than the core's default (superquadric-3d-v2 here, as
    v1 fits will be once the default moves): queries and reruns stay in that space."""
    import shapelib

    gen = [shapelib.generate(model="superquadric", size=s, eps=e, n=1200, seed=i)
           for i, (s, e) in enumerate([((1, .6, .4), (.4, 1.2)), ((1, 1, .3), (1.5, .3))])]
    v2 = "superquadric-3d-v2"
    with ShapeDB(tmp_path / "v2.db") as db:
        ids = [db.ingest_points(p, name=f"s{i}", label="x", space=v2)["fit_ids"][0]
               for i, p in enumerate(gen)]
        assert shapelib.fit(gen[0]).signature_space != v2
        assert db.get_fit(ids[0])["signature_space"] == v2
        again = db.ingest_points(gen[0], name="s0", label="x", space=v2)
        assert again["status"] == "exists"
        rng = np.random.default_rng(2)
        out = db.query(points=gen[1] @ _rotation(rng).T, k=2)
        assert out["space"] == v2 and out["results"][0]["fit_id"] == ids[1]
        rr = db.rerun(fit_id=ids[0])[0]
        assert rr["match"], rr
        assert db.get_fit(rr["new_fit_id"])["signature_space"] == v2
        assert db.check()["ok"]
        with pytest.raises(BadRequest, match="space"):
            db.ingest_points(gen[0], name="s9", space="no-such-space")


@pytest.mark.shared_data
@pytest.mark.slow
def test_real_scans_find_themselves(tmp_path: Path) -> None:
    """Each real scan, resampled (another seed), rotated and moved, finds itself first.

    The plain fits of these open scans move between basins with the orientation and the
    sampling, so this rests on superquadric-3d-v2's data level (stored here explicitly; v1,
    still the default, found 2-3 of the 8).
    """
    scans = sorted((DATA / "scans").glob("*")) if (DATA / "scans").is_dir() else []
    if not scans:
        pytest.skip(f"{DATA / 'scans'} absent")
    import shapelib

    rng = np.random.default_rng(11)
    with ShapeDB(tmp_path / "real.db") as db:
        rep = db.ingest(scans, jobs=2, n_samples=2048, space="superquadric-3d-v2")
        assert rep["failed"] == 0, [i["error"] for i in rep["items"] if i["error"]]
        missed = []
        for p in scans:
            pts, _ = shapelib.load_points_info(str(p), n_samples=2048, seed=123)
            moved = pts @ _rotation(rng).T + rng.uniform(-3, 3, 3)
            out = db.query(points=moved, k=2)
            assert out["space"] == "superquadric-3d-v2"
            top = out["results"]
            if top[0]["name"] != p.stem:
                missed.append((p.stem, [(t["name"], round(t["distance"], 2)) for t in top]))
        assert not missed, f"{len(missed)} of {len(scans)} scans did not find themselves: {missed}"
