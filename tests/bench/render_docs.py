"""Render docs/benchmarks-fitting.md from the benchmark results JSON (never typed by hand).

Usage (from the repository root, after the benchmarks have written their JSON)::

    python tests/bench/render_docs.py

Reads ``tests/bench/results/{real_baseline,real,fit,fit_baseline,extended_quick,
extended_quick_baseline,extended_2d,extended}.json``; a missing file is named in the page
instead of its table (a missing baseline leaves its column empty).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "tests" / "bench" / "results"
OUT = ROOT / "docs" / "benchmarks-fitting.md"


def _load(name: str) -> dict[str, Any] | None:
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _fmt(v: Any, digits: int = 3) -> str:
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return "" if v is None else str(v)


def _machine(d: dict[str, Any]) -> str:
    m = d.get("machine", {})
    return (f"{m.get('cpu', m.get('processor', '?'))}, {m.get('cores', m.get('cpus', '?'))} "
            f"cores, Python {m.get('python', '?')}, {m.get('date', '?')}")


def real_section(before: dict[str, Any] | None, after: dict[str, Any] | None) -> list[str]:
    out = ["## Real shapes (`tests/bench/bench_real.py`, issue 12)", ""]
    if after is None:
        return out + ["`real.json` not found: run `python tests/bench/bench_real.py`.", ""]
    base = {(t["section"], t["figure"]): t["value"] for t in (before or {}).get("targets", [])}
    argv = " ".join(after["config"].get("argv", [])) or "(default options)"
    out += [f"Before: the fit of `4561584` (`real_baseline.json`); after: {_machine(after)}; "
            f"{after['config']['n_models']} PSB models, `bench_real.py {argv}`.", "",
            "| section | figure | before | after | target | met |",
            "| --- | --- | --- | --- | --- | --- |"]
    for t in after["targets"]:
        was = _fmt(base.get((t["section"], t["figure"])))
        out.append(f"| {t['section']} | {t['figure']} | {was} | {_fmt(t['value'])} | "
                   f"{t['target']} | {_fmt(t['met'])} |")
    m = after.get("molars")
    if m and "skipped" not in m:
        out += ["", f"Primate molars ({m['n']} specimens, 4,000 points): converged "
                f"{_fmt(m['success_fraction'])}, exponent on a bound "
                f"{_fmt(m['on_bound_fraction'])}, CPU median {_fmt(m['cpu_median_ms'])} ms."]
    st = after["stability"]
    out += ["", "Two-halves stability, for information (all levels of the default signature): "
            f"top-1% fraction {_fmt(st['full']['top1pct_fraction'])}, within/between "
            f"{_fmt(st['full']['ratio'])}.", ""]
    out += ["| scan | converged | CPU ms | exponents |", "| --- | --- | --- | --- |"]
    for s in after["scans"]["per_scan"]:
        out.append(f"| {s['scan']} | {_fmt(s['success'])} | {_fmt(s['cpu_ms'])} | "
                   f"{', '.join(f'{e:.3g}' for e in s['eps'])} |")
    return out + [""]


def fit_section(d: dict[str, Any] | None) -> list[str]:
    out = ["## Synthetic superquadrics (`tests/bench/bench_fit.py`)", ""]
    if d is None:
        return out + ["`fit.json` not found: run `python tests/bench/bench_fit.py`.", ""]
    cols = ["case", "method", "recovered", "median_ms", "cpu_median_ms", "p99_ms",
            "target_recovered", "target_median_ms", "target_p99_ms"]
    base = _load("fit_baseline")
    if base is not None:
        old = {r["case"]: r for r in base["rows"] if r.get("method", "").startswith("shapelib")}
        out += [f"Same-run baseline (the fit of `{base.get('baseline_of', '4561584')}`, run "
                "in the same minutes on the same machine, `fit_baseline.json`), median ms / "
                "CPU ms, recovered: "
                + "; ".join(f"{c} {_fmt(r['median_ms'])} / {_fmt(r['cpu_median_ms'])}, "
                            f"{_fmt(r.get('recovered'))}" for c, r in old.items()) + ".", ""]
    out += [f"{_machine(d)}; pinned to one core: {d.get('pinned_one_core')}; load average "
            f"{_fmt(d.get('load_average'))}.", "", "| " + " | ".join(cols) + " |",
            "| " + " | ".join("---" for _ in cols) + " |"]
    out += ["| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |" for r in d["rows"]]
    return out + [""]


def extended_section(d: dict[str, Any] | None, base: dict[str, Any] | None) -> list[str]:
    out = ["## Extended superquadrics, quick set (`tests/bench/bench_extended.py --quick`)", ""]
    if d is None:
        return out + ["`extended_quick.json` not found.", ""]
    s3 = d.get("3d", {}).get("summary", {})
    b3 = (base or {}).get("3d", {}).get("summary", {})
    before = (f" (before: {_fmt(b3.get('median_cpu_s'))} s, "
              f"{_fmt(b3.get('mean_ext_rel'))})" if b3 else "")
    out += [f"3D (4,000 points, to p = 10): median CPU {_fmt(s3.get('median_cpu_s'))} s "
            "(target <= 0.3 s), mean surface error "
            f"{_fmt(s3.get('mean_ext_rel'))} of the largest semi-axis{before}.", ""]
    lv = d.get("2d", {}).get("levels", {})
    blv = (base or {}).get("2d", {}).get("levels", {})
    if lv:
        if blv:
            of = (base or {}).get("baseline_of", "the code before the 2D kernel work")
            out += [f"Before: `extended_quick_baseline.json`, {of}, run in the same minutes on "
                    "the same machine.", ""]
        out += ["| p | extended contour error | before | EFD (equal parameters) | "
                "median CPU s | before |", "| --- | --- | --- | --- | --- | --- |"]
        for p, r in lv.items():
            b = blv.get(p, {})
            # contour errors to 5 digits: "no worse than before" is read from this table
            out.append(f"| {p} | {_fmt(r['ext_rel'], 5)} | {_fmt(b.get('ext_rel'), 5)} | "
                       f"{_fmt(r['efd_rel'])} | {_fmt(r['median_cpu_s'])} | "
                       f"{_fmt(b.get('median_cpu_s'))} |")
        out.append("")
        out.append("Target: 2D outline to p = 10 in <= 0.1 s CPU median.")
    return out + [""]


def momocs_section(d: dict[str, Any] | None, base: dict[str, Any] | None) -> list[str]:
    """The full Momocs set (70 outlines, ``--sections 2d``) against the full run of
    2026-12-12 (``extended.json``: the code when issue #12 asked for "contour errors no
    worse than today's")."""
    out = ["## Extended superellipses, full Momocs set (`tests/bench/bench_extended.py "
           "--sections 2d`)", ""]
    lv = (d or {}).get("2d", {}).get("levels", {})
    if not lv:
        return out + ["`extended_2d.json` not found.", ""]
    assert d is not None
    blv = (base or {}).get("2d", {}).get("levels", {})
    rows = {(r["file"], r["index"]): r for r in d["2d"]["rows"]}
    brows = {(r["file"], r["index"]): r for r in (base or {}).get("2d", {}).get("rows", [])}
    both = sorted(set(rows) & set(brows))
    out += [f"{d['2d']['n_outlines']} outlines; before: `extended.json`, the full run of "
            "2026-12-12 (the code issue #12 compares with), same outlines.", "",
            "| p | contour error | before | outlines > 1% worse | > 1% better | median CPU s "
            "| before |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for p, r in lv.items():
        b = blv.get(p, {})
        ratio = [rows[k][f"ext_rel_{p}"] / brows[k][f"ext_rel_{p}"] for k in both
                 if f"ext_rel_{p}" in brows[k]]
        worse = sum(x > 1.01 for x in ratio) if ratio else None
        better = sum(x < 0.99 for x in ratio) if ratio else None
        out.append(f"| {p} | {_fmt(r['ext_rel'], 5)} | {_fmt(b.get('ext_rel'), 5)} | "
                   f"{_fmt(worse)} | {_fmt(better)} | {_fmt(r['median_cpu_s'])} | "
                   f"{_fmt(b.get('median_cpu_s'))} |")
    return out + [""]


def render() -> str:
    lines = ["# Fitting benchmarks", "",
             "Generated by `python tests/bench/render_docs.py` from `tests/bench/results/*.json`;"
             " do not edit by hand.  CPU times are one core's; the machines are shared, so "
             "read CPU time rather than wall time.", ""]
    lines += real_section(_load("real_baseline"), _load("real"))
    lines += fit_section(_load("fit"))
    lines += extended_section(_load("extended_quick"), _load("extended_quick_baseline"))
    lines += momocs_section(_load("extended_2d"), _load("extended"))
    return "\n".join(lines).rstrip() + "\n"


def main() -> None:
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(render())
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
