"""Benchmark commands: ``bench-index`` (index build time, memory, latency, recall at scale).

Thin layer over :func:`index.scale.bench_index`; ``--json`` prints only the JSON result.
"""

from __future__ import annotations

import click

from index import StoreError
from index.defaults import DEFAULT_SPACE, INDEX_CHOICES

from .common import clean_errors, cli, emit_json, register_clean_error

register_clean_error(StoreError)

#: Keys printed by ``bench-index`` (in this order).
KEYS = ("index_type", "build_s", "memory_mb", "query_p50_ms", "query_p99_ms", "recall_at_10")


@cli.command("bench-index")
@click.option("--n", "n", type=click.IntRange(min=10), required=True,
              help="Number of synthetic signatures to index.")
@click.option("--dim", type=click.IntRange(min=2), default=None,
              help=f"Signature length (default: that of {DEFAULT_SPACE}, the default space).")
@click.option("--type", "index_type", type=click.Choice(list(INDEX_CHOICES)), default="auto",
              show_default=True,
              help="Index type; auto = the store's rule (flat < 20k <= hnsw < 2M <= ivf).")
@click.option("--queries", "n_queries", type=click.IntRange(min=1), default=1000,
              show_default=True, help="Held-out single queries timed (one thread).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the synthetic signatures.")
@click.option("--json", "as_json", is_flag=True, help="Print only JSON on stdout.")
@clean_errors
def bench_index_cmd(n: int, dim: int | None, index_type: str, n_queries: int, seed: int,
                    as_json: bool) -> None:
    """Build an index of N seeded synthetic signatures; time queries, measure recall@10."""
    from index.scale import bench_index  # on use: FAISS, numba and the core

    res = bench_index(n, dim=dim, index_type=index_type, n_queries=n_queries, seed=seed)
    if as_json:
        emit_json({k: res[k] for k in KEYS} | {"n": res["n"], "dim": res["dim"],
                                               "index_options": res["index_options"]})
        return
    click.echo(f"{res['n']:,} x {res['dim']} synthetic signatures, {res['index_type']} "
               f"{res['index_options'] or ''}".rstrip())
    click.echo(f"  build {res['build_s']:.2f} s, index {res['memory_mb']:.1f} MiB")
    click.echo(f"  single query p50 {res['query_p50_ms']:.3f} ms, p99 "
               f"{res['query_p99_ms']:.3f} ms, recall@10 {res['recall_at_10']:.4f}")
