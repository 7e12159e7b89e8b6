"""CLI commands of the numerical core: ``fit``, ``generate``, ``demo``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

import shapelib
from shapelib.errors import InvalidParameterError

from .common import clean_errors, cli, emit_json
from .db_cmds import _db_options, _open


class MultiValueCommand(click.Command):
    """A command whose ``--size`` / ``--eps`` options take several values after one flag.

    click options have a fixed arity, but ``generate --size A1 A2 A3`` (3D) and
    ``--size A1 A2`` (2D) differ; the arguments are rewritten to ``--size A1 --size A2 ...``
    before parsing (numbers only, so the next option ends the list).
    """

    multi = ("--size", "--eps")

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        out: list[str] = []
        i = 0
        while i < len(args):
            a = args[i]
            out.append(a)
            i += 1
            if a in self.multi and i < len(args):
                out.append(args[i])
                i += 1
                while i < len(args) and _is_number(args[i]):
                    out += [a, args[i]]
                    i += 1
        return super().parse_args(ctx, out)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


MODEL_CHOICES = click.Choice(["superquadric", "superellipse", "extended", "parts"],
                             case_sensitive=False)


@cli.command("fit")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--model", type=MODEL_CHOICES, default="superquadric", show_default=True,
              help="Model to fit (2-column files give the 2D superellipse; parts: a "
                   "multi-part decomposition, see --max-parts).")
@click.option("--eof", type=click.Choice(["eof1", "eof2", "eof3", "radial", "orthogonal"]),
              default=None,
              help="Error of fit (default eof3 in 3D, eof2 in 2D; extended 2D fits: "
                   "orthogonal, their default).")
@click.option("--optimizer", type=click.Choice(["lm", "ga", "hybrid"]), default="lm",
              show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every random choice.")
@click.option("--samples", "n_samples", type=int, default=4096, show_default=True,
              help="Points sampled from a mesh file.")
@click.option("--robust", type=click.Choice(["auto", "on", "off"]), default="auto",
              show_default=True, help="EM inlier weighting against stray points.")
@click.option("--control-points", nargs=2, type=int, default=None,
              help="Extended model: MIN MAX control points per exponent.")
@click.option("--max-parts", type=click.IntRange(min=1), default=None,
              help="--model parts: most parts (default 8).")
@click.option("--segment", is_flag=True, help="Split at concavities and fit the parts.")
@click.option("--slices", type=float, default=None, metavar="THICKNESS",
              help="Fit stacked 2D contours of this thickness.")
@click.option("--outline", is_flag=True, help="FILE is an image: fit its outline (2D).")
@click.option("--json", "as_json", is_flag=True, help="Print exactly the to_dict() JSON.")
@clean_errors
def fit_cmd(file: Path, model: str, eof: str | None, optimizer: str, seed: int, n_samples: int,
            robust: str, control_points: tuple[int, int] | None, max_parts: int | None,
            segment: bool, slices: float | None, outline: bool, as_json: bool) -> None:
    """Fit a model to the points or mesh in FILE and print the result."""
    if outline:
        points = shapelib.outline_from_image(file)
    else:
        points = shapelib.load_points(file, n_samples=n_samples, seed=seed)
    rob: str | bool = "auto" if robust == "auto" else robust == "on"
    kwargs: dict = {"seed": seed, "eof": eof, "optimizer": optimizer, "robust": rob}
    if control_points is not None:
        if model != "extended" and not (segment or slices is not None):
            raise InvalidParameterError("--control-points needs --model extended")
        kwargs["control_points"] = tuple(control_points)
    if max_parts is not None:
        if model != "parts":
            raise InvalidParameterError("--max-parts needs --model parts")
        kwargs["max_parts"] = max_parts
    res: Any
    if segment and slices is not None:
        raise InvalidParameterError("--segment and --slices exclude each other")
    if segment:
        res = shapelib.segment_fit(points, model="extended" if model == "superellipse"
                                   else model, **kwargs)
    elif slices is not None:
        extra = {"control_points": kwargs["control_points"]} if control_points else {}
        res = shapelib.slice_fit(points, thickness=slices, seed=seed, **extra)
    else:
        res = shapelib.fit(points, model=model, **kwargs)
    d = res.to_dict()
    if as_json:
        emit_json(d)
        return
    _print_summary(file.name, d)


def _print_summary(name: str, d: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    if d.get("model") == "parts":
        _print_parts(name, d)
        return
    p = d.get("params", {})
    t = Table(title=f"{d.get('model')} fit of {name}", show_header=False)
    for key in ("size", "eps", "controls_eta", "controls_omega", "controls", "translation"):
        if p.get(key):
            t.add_row(key, "  ".join(f"{v:.4g}" for v in p[key]))
    for key in ("eof", "volume", "n_points", "nfev", "runtime_s", "success", "message"):
        if key in d:
            v = d[key]
            t.add_row(key, f"{v:.4g}" if isinstance(v, float) else str(v))
    Console().print(t)


def _print_parts(name: str, d: dict) -> None:
    """One row per part of a multi-part fit, then its totals."""
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"{d['n_parts']}-part fit of {name} ({d.get('part_model')} parts)")
    for col in ("part", "size", "eps", "centre", "points %", "volume %"):
        t.add_column(col)
    for k, part in enumerate(d["parts"]):
        p = part["params"]
        t.add_row(str(k + 1), "  ".join(f"{v:.4g}" for v in p["size"]),
                  "  ".join(f"{v:.3g}" for v in p.get("eps") or []),
                  "  ".join(f"{v:.4g}" for v in p["translation"]),
                  f"{100 * part['point_share']:.1f}", f"{100 * part['volume_share']:.1f}")
    con = Console()
    con.print(t)
    con.print("  ".join(f"{k} {d[k]:.4g}" if isinstance(d[k], float) else f"{k} {d[k]}"
                        for k in ("eof", "n_points", "nfev", "runtime_s", "success", "message")
                        if k in d))


@cli.command("generate", cls=MultiValueCommand)
@click.option("--model", type=click.Choice(["superquadric", "superellipse", "extended"]),
              default="superquadric", show_default=True)
@click.option("--size", type=float, multiple=True, required=False,
              help="Semi-axes: --size A1 A2 A3 (3D) or --size A1 A2 (2D).")
@click.option("--eps", type=float, multiple=True,
              help="Exponents: --eps E1 E2 (3D) or --eps E (2D).")
@click.option("--controls-eta", type=str, default=None,
              help="Extended: comma-separated latitude exponent control values (2D: the "
                   "exponent controls over the angle).")
@click.option("--controls-omega", type=str, default=None,
              help="Extended: comma-separated longitude exponent control values.")
@click.option("-n", "--n", "n", type=int, default=2000, show_default=True)
@click.option("--noise", type=float, default=0.0, show_default=True,
              help="Gaussian noise, fraction of the largest semi-axis.")
@click.option("--outliers", type=float, default=0.0, show_default=True,
              help="Fraction of points replaced by uniform strays.")
@click.option("--partial", is_flag=True, help="Keep a half-cut partial view.")
@click.option("--pose", type=click.Choice(["random", "identity"]), default="random",
              show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--json", "as_json", is_flag=True, help="Print the true parameters as JSON.")
@clean_errors
def generate_cmd(model: str, size: tuple[float, ...], eps: tuple[float, ...],
                 controls_eta: str | None, controls_omega: str | None, n: int, noise: float,
                 outliers: float, partial: bool, pose: str, seed: int, output: Path,
                 as_json: bool) -> None:
    """Write a synthetic cloud (the method's random curve generator) to OUTPUT."""
    truth: Any
    if model == "extended":
        from shapelib.extended import generate_extended

        sz = list(size) or [1.0, 0.7, 0.5]
        ext: dict[str, Any] = {}
        if len(sz) == 2:
            ext["controls"] = _floats(controls_eta) or [0.5, 1.2, 0.8, 1.5]
        else:
            if controls_eta is not None:
                ext["controls_eta"] = _floats(controls_eta)
            if controls_omega is not None:
                ext["controls_omega"] = _floats(controls_omega)
        pts, truth = generate_extended(size=sz, n=n, noise=noise, pose=pose, seed=seed,
                                       outliers=outliers, **ext)
    else:
        dim = 3 if model == "superquadric" else 2
        sz = list(size) or ([1.0, 0.7, 0.5] if dim == 3 else [1.0, 0.6])
        ep = list(eps) or ([1.0, 1.0] if dim == 3 else [1.0])
        pts, truth = shapelib.generate_with_truth(model, size=sz, eps=ep, n=n, noise=noise,
                                                  outliers=outliers, partial=partial, pose=pose,
                                                  seed=seed)
    shapelib.save_points(output, pts)
    info = {"output": str(output), "n_points": int(len(pts)), "model": model,
            "truth": truth.to_dict(), "seed": seed}
    if as_json:
        emit_json(info)
    else:
        click.echo(f"wrote {len(pts)} points to {output}")


def _floats(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(v) for v in text.replace(" ", ",").split(",") if v]
    except ValueError:
        raise InvalidParameterError(f"expected comma-separated numbers, got {text!r}") from None


@cli.command("demo")
@click.option("-n", "n", type=int, default=6, show_default=True,
              help="Synthetic specimens in the recovered-vs-true table.")
@click.option("--per-class", type=click.IntRange(min=6), default=6, show_default=True,
              help="Library specimens per shape class (>= 6 so precision@5 has 5 others).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--no-library", is_flag=True, help="Only the recovered-vs-true table.")
@_db_options
@clean_errors
def demo_cmd(n: int, per_class: int, seed: int, no_library: bool, db_path: str | None,
             index_dir: str | None, as_json: bool) -> None:
    """The main job: fit synthetic specimens, then build, query and rerun a small library.

    Part 1 generates specimens in random poses with 1% noise, fits them and compares the
    recovered parameters with the truth.  Part 2 builds a labelled library of six shape
    classes in the database (--db, SHAPELIB_DB, default ./shapelib.db), queries it, reruns an
    experiment and reports precision@5.
    """
    import numpy as np

    from shapelib.metrics import surface_distance

    # Compile the fitting kernels before the first timed fit (a fresh install compiles them
    # once, tens of seconds; numba caches them for every later run).
    if not as_json:
        click.echo("preparing the fitting kernels (compiled on the first run only)...", err=True)
    shapelib.warmup()
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        size = rng.uniform(0.3, 1.0, 3)
        eps = rng.uniform(0.2, 1.8, 2)
        pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=2000, noise=0.01,
                                                  seed=seed + i)
        res = shapelib.fit(pts, seed=seed)
        err = surface_distance(res.params, truth, n=2000) / float(size.max())
        rows.append({
            "specimen": i, "true_size": sorted(truth.size.tolist()),
            "fit_size": sorted(res.params.size.tolist()), "true_eps": truth.eps.tolist(),
            "fit_eps": res.params.eps.tolist(), "surface_error_rel": err,
            "runtime_ms": 1e3 * res.runtime_s,
        })
    library = None
    if not no_library:
        from index.demo import build_library

        db = _open(db_path, index_dir, create=True)
        try:
            library = build_library(db, n_per_class=per_class, seed=seed)
        finally:
            db.close()
    if as_json:
        emit_json({"specimens": rows, "library": library})
        return
    from rich.console import Console
    from rich.table import Table

    con = Console()
    t = Table(title="1. recovered vs true (1% noise, random poses)")
    for col in ("#", "true sizes (sorted)", "fitted sizes", "true eps", "fitted eps",
                "surface err", "ms"):
        t.add_column(col)
    for r in rows:
        t.add_row(str(r["specimen"]), _fmt(r["true_size"]), _fmt(r["fit_size"]),
                  _fmt(r["true_eps"]), _fmt(r["fit_eps"]), f"{100 * r['surface_error_rel']:.2f}%",
                  f"{r['runtime_ms']:.1f}")
    con.print(t)
    con.print("(sizes sorted: the fitted axis order may differ from the generator's)")
    if library is None:
        return
    con.print(f"\n2. library: {library['specimens']} fits in space {library['space']} "
              f"({library['stored']} stored now, {library['exists']} already stored)")
    q = library["query"]
    qt = Table(title=f"query: fit {library['fit_ids'][0]} ({library['classes'][0]}), top 5")
    for col in ("fit", "name", "label", "distance"):
        qt.add_column(col)
    for r in q["results"]:
        qt.add_row(str(r["fit_id"]), str(r["name"]), str(r["label"]), f"{r['distance']:.4f}")
    con.print(qt)
    rr = library["rerun"]
    con.print(f"rerun of fit {library['fit_ids'][0]}: match={rr.get('match')} "
              f"(max param diff {rr.get('max_param_diff', float('nan')):.2g}, "
              f"max signature diff {rr.get('max_signature_diff', float('nan')):.2g})")
    con.print(f"precision@{library['k']} over the library: {library['precision_at_k']:.3f}")


def _fmt(v: list[float]) -> str:
    return " ".join(f"{x:.3f}" for x in v)


@cli.command("plot")
@click.argument("source", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              default=Path("fit.png"), show_default=True, help="PNG to write.")
@click.option("--points", "points_file", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Point file drawn with a saved RESULT.json.")
@click.option("--model", type=MODEL_CHOICES, default="superquadric", show_default=True,
              help="Model fitted when SOURCE is a point/mesh file.")
@click.option("--json", "as_json", is_flag=True, help="Print {\"output\": PATH} as JSON.")
@clean_errors
def plot_cmd(source: Path, output: Path, points_file: Path | None, model: str,
             as_json: bool) -> None:
    """Plot SOURCE (a point/mesh file, fitted on the spot, or a saved RESULT.json): data
    against the fitted model, the exponent splines with their control points, and EOF
    against iteration and level."""
    from shapelib.plot import render

    pts = None if points_file is None else shapelib.load_points(points_file)
    render(source, output, points=pts, model=model)
    if as_json:
        emit_json({"output": str(output)})
    else:
        click.echo(f"wrote {output}")
