"""Does the network's confidence separate spurious PWL paths from true ones?

For every shape of each ``--data`` set: predict the grid, decode it (``to_pwl``: the raw
graph) and refine it (``refine``: the refined graph), split each graph into its
junction-to-junction paths (``PWL.paths``) and measure per path

- ``length``: arc length in cube edges l = 2 / r (grid frame);
- ``occ_mean`` / ``occ_min`` / ``occ_p10``: mean / min / 10th percentile of the occupancy
  probability of the cubes its vertices stand for (a refined vertex stands for the cube of the
  nearest raw vertex: collapsed cycles put new vertices between cubes);
- ``face_mean``: mean orientation probability of the faces its edges cross (edges between
  face-neighbouring cubes only; an edge a repair added across a gap crosses no single face);
- ``occ_x_len``: ``occ_mean * length``, and ``length`` alone, for reference.

A path is *spurious* when more than half of its vertices (mapped to the input frame with
``grid.transform.to_input``) lie farther than 2 l (input frame: ``2 l / transform.scale``)
from the ground-truth curves resampled every 0.01; *true* otherwise.

Printed (Markdown), per data set and graph: path counts and lengths, p10 / p50 / p90 of every
statistic for spurious and true paths, the ROC AUC of each statistic as a detector of true
paths (count-weighted, and length-weighted), the share of spurious length that removing the
paths below a threshold takes away when the threshold may cost at most 1% / 2% / 5% of the true
length, the same for the rule "statistic < t and length < L" at a few L, and the spurious
length per family (``meta["family"]`` of the samples; the dev set's parts are "abc").

``--check WHERE:T:L`` (repeatable) also tries the rule end to end, in this script only: the
paths of the raw graph (``raw``: before ``refine``) or of the refined graph (``refined``: then
refined again, so the ends it leaves get the usual repairs) with mean occupancy probability
< T and length < L (in l; ``inf`` for any) are removed, the rest is refined and fitted as the
pipeline does, and the protocol's PWL CD / HD (of the pruned raw graph) and parametric CD / HD
are printed, mean and worst shape, next to the unpruned pipeline's. Choose T on a synthetic
set, then check it on the dev set.

    python benchmarks/confidence.py [--weights PATH] [--data DIR ...] [--threads 1]
        [--records OUT.npz] [--refine KEY=VALUE ...] [--check raw:0.66:20 ...]

``--weights`` defaults to the packaged model, ``--data`` to the ABC dev set;
``--refine`` passes options to ``refine`` (to measure a graph refined with other settings).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Dict, List

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import nervecore  # noqa: E402
from nervecore.fitting import extract_curves  # noqa: E402
from nervecore.evaluation import curve_points, load_shapes  # noqa: E402
from nervecore.grid import PWL, cube_index, to_pwl  # noqa: E402
from nervecore.metrics import curve_distances, resample_curves  # noqa: E402
from nervecore.refine import refine  # noqa: E402

SPACING = 0.01  # the protocol's resampling step
FAR = 2.0  # a vertex farther than FAR * l from the GT curves is off the curves
STATS = ("occ_mean", "occ_min", "occ_p10", "face_mean", "length", "occ_x_len")
BUDGETS = (0.01, 0.02, 0.05)  # true length a threshold may lose
MAX_LENGTHS = (5.0, 10.0, 20.0, float("inf"))  # L of the rule "stat < t and length < L"


def _default_data() -> Path:
    env = os.environ.get("NERVECORE_SHARED")
    shared = Path(env) if env else Path(__file__).resolve().parents[1] / ".." / "shared"
    return shared / "data" / "abc-dev"


# ---------------------------------------------------------------------- per-path measurement
def path_records(grid, graph: PWL, raw: PWL, gt_tree: cKDTree) -> List[dict]:
    """The statistics of every path of ``graph`` (grid frame; ``raw`` is the decoded graph the
    refined one came from, or the graph itself)."""
    r = grid.resolution
    l = 2.0 / r
    ori_p = grid.orientation_prob
    cubes = cube_index(graph.vertices, r)  # for the faces the edges cross
    vprob = vertex_probs(grid, graph, raw)
    dist = gt_tree.query(grid.transform.to_input(graph.vertices))[0] if len(cubes) else np.zeros(0)
    far = dist > FAR * l / grid.transform.scale
    out = []
    for p in graph.paths():
        verts = p[:-1] if len(p) > 2 and p[0] == p[-1] else p  # a closed loop repeats its first vertex
        seg = graph.vertices[p[1:]] - graph.vertices[p[:-1]]
        length = float(np.linalg.norm(seg, axis=1).sum()) / l
        ca, cb = cubes[p[:-1]], cubes[p[1:]]
        step = cb - ca
        face = np.abs(step).sum(axis=1) == 1
        faces = []
        for a, b, s in zip(ca[face], cb[face], step[face]):
            axis = int(np.flatnonzero(s)[0])
            upper = b if s[axis] > 0 else a
            faces.append(ori_p[upper[0], upper[1], upper[2], axis])
        pr = vprob[verts]
        occ_mean = float(pr.mean())
        out.append({
            "length": length,
            "vertices": len(verts),
            "occ_mean": occ_mean,
            "occ_min": float(pr.min()),
            "occ_p10": float(np.percentile(pr, 10)),
            "face_mean": float(np.mean(faces)) if faces else float("nan"),
            "occ_x_len": occ_mean * length,
            "far_frac": float(far[verts].mean()),
            "spurious": bool(far[verts].mean() > 0.5),
        })
    return out


def vertex_probs(grid, graph: PWL, raw: PWL) -> np.ndarray:
    """Occupancy probability of the cube each vertex of ``graph`` stands for (see the module
    docstring)."""
    r = grid.resolution
    if len(graph.vertices) == 0:
        return np.zeros(0)
    if graph is raw:
        cubes = cube_index(graph.vertices, r)
    else:
        _, near = cKDTree(raw.vertices).query(graph.vertices)
        cubes = cube_index(raw.vertices[near], r)
    return grid.occupancy_prob[tuple(cubes.T)]


def prune(graph: PWL, vprob: np.ndarray, resolution: int, t: float, max_length: float) -> PWL:
    """``graph`` without the edges of its paths with mean vertex probability < ``t`` and length
    < ``max_length`` cube edges (the rule ``--check`` tries)."""
    l = 2.0 / resolution
    key = graph.edges.min(axis=1) * max(graph.num_vertices, 1) + graph.edges.max(axis=1)
    drop = []
    for p in graph.paths():
        verts = p[:-1] if len(p) > 2 and p[0] == p[-1] else p
        length = float(np.linalg.norm(np.diff(graph.vertices[p], axis=0), axis=1).sum()) / l
        if length < max_length and vprob[verts].mean() < t:
            drop.append(np.minimum(p[:-1], p[1:]) * max(graph.num_vertices, 1) + np.maximum(p[:-1], p[1:]))
    if not drop:
        return graph
    return PWL(graph.vertices, graph.edges[~np.isin(key, np.concatenate(drop))])


def end_to_end(grid, raw: PWL, gt: np.ndarray, check, refine_options: dict) -> tuple:
    """(PWL CD, PWL HD, param CD, param HD) of the pipeline with the ``check`` rule
    ``(where, t, L)`` (None: the plain pipeline)."""
    r = grid.resolution
    norm = grid.transform
    graph = raw
    if check is None:
        ref = refine(raw, r, **refine_options)
    elif check[0] == "raw":
        graph = prune(raw, vertex_probs(grid, raw, raw), r, check[1], check[2])
        ref = refine(graph, r, **refine_options)
    else:
        ref = refine(raw, r, **refine_options)
        ref = refine(prune(ref, vertex_probs(grid, ref, raw), r, check[1], check[2]), r, **refine_options)
    curves = [c.transformed(norm.to_input, 1.0 / norm.scale) for c in extract_curves(ref, r)]
    nan = (float("nan"), float("nan"))
    pwl = curve_distances(PWL(norm.to_input(graph.vertices), graph.edges).sample(SPACING), gt) \
        if graph.num_vertices else nan
    param = curve_distances(curve_points(curves), gt) if curves else nan
    return tuple(pwl) + tuple(param)


def check_table(results: Dict, checks: List) -> str:
    lines = ["| rule | PWL CD | PWL HD | param CD | param HD | shapes without curves |",
             "| --- | --- | --- | --- | --- | --- |"]
    for c in [None] + checks:
        a = np.array(results[c], dtype=np.float64)
        name = "off (the pipeline)" if c is None else f"{c[0]} graph: occ_mean < {c[1]:g}, length < {c[2]:g} l"
        cells = [f"{np.nanmean(a[:, j]):.5f} ({np.nanmax(a[:, j]):.4f})" for j in range(4)]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {int(np.isnan(a[:, 2]).sum())} |")
    return "Mean (worst shape) over the set:\n\n" + "\n".join(lines)


# ---------------------------------------------------------------------- analysis
def auc(score: np.ndarray, positive: np.ndarray, weight=None) -> float:
    """ROC AUC of ``score`` as a detector of ``positive`` (ties count half), optionally with
    per-item weights (the weighted Mann-Whitney statistic)."""
    score = np.asarray(score, dtype=np.float64)
    positive = np.asarray(positive, dtype=bool)
    w = np.ones(len(score)) if weight is None else np.asarray(weight, dtype=np.float64)
    ok = np.isfinite(score)
    score, positive, w = score[ok], positive[ok], w[ok]
    wp, wn = w[positive].sum(), w[~positive].sum()
    if wp == 0 or wn == 0:
        return float("nan")
    order = np.argsort(score, kind="stable")
    s, pos, w = score[order], positive[order], w[order]
    # group ties: per distinct value, negative weight below it and negative weight at it
    uniq, start = np.unique(s, return_index=True)
    neg_w = np.where(~pos, w, 0.0)
    neg_at = np.add.reduceat(neg_w, start)
    neg_below = np.concatenate([[0.0], np.cumsum(neg_at)[:-1]])
    grp = np.searchsorted(uniq, s)
    total = np.sum(w[pos] * (neg_below[grp[pos]] + 0.5 * neg_at[grp[pos]]))
    return float(total / (wp * wn))


def removable(score: np.ndarray, length: np.ndarray, spurious: np.ndarray, budget: float,
              max_length: float = float("inf")):
    """Remove the paths with ``score < t`` (and ``length < max_length``) for the largest ``t``
    that loses at most ``budget`` of the true length: (share of spurious length removed, t)."""
    score = np.where(np.isfinite(score), score, np.inf)  # no value: never removed
    cand = length < max_length
    true_total = length[~spurious].sum()
    spur_total = length[spurious].sum()
    if spur_total == 0:
        return float("nan"), float("nan")
    s, ln, sp = score[cand], length[cand], spurious[cand]
    order = np.argsort(s, kind="stable")
    s, ln, sp = s[order], ln[order], sp[order]
    uniq, start = np.unique(s, return_index=True)
    true_lost = np.cumsum(np.add.reduceat(np.where(sp, 0.0, ln), start)) if len(s) else np.zeros(0)
    spur_gone = np.cumsum(np.add.reduceat(np.where(sp, ln, 0.0), start)) if len(s) else np.zeros(0)
    ok = np.flatnonzero(true_lost <= budget * true_total)
    ok = ok[np.isfinite(uniq[ok])]
    if len(ok) == 0:
        return 0.0, float(uniq[0]) if len(uniq) else float("nan")
    k = ok[-1]  # removing every group up to k; t is the next value (or above the last)
    t = float(uniq[k + 1]) if k + 1 < len(uniq) else float(uniq[k]) + 1e-9
    return float(spur_gone[k] / spur_total), t


def _q(a: np.ndarray) -> str:
    a = a[np.isfinite(a)]
    if len(a) == 0:
        return "-"
    p = np.percentile(a, [10, 50, 90])
    fmt = "{:.1f}" if np.max(np.abs(p)) >= 10 else "{:.3f}"
    return " / ".join(fmt.format(v) for v in p)


def report(label: str, recs: List[dict]) -> str:
    lines = []
    col = {k: np.array([r[k] for r in recs], dtype=np.float64) for k in STATS}
    spur = np.array([r["spurious"] for r in recs], dtype=bool)
    length = col["length"]
    lines.append(f"\n### {label}\n")
    lines.append(f"paths: {len(recs)} ({int(spur.sum())} spurious, {int((~spur).sum())} true); length in l: "
                 f"spurious {length[spur].sum():.0f}, true {length[~spur].sum():.0f} "
                 f"(spurious share {length[spur].sum() / max(length.sum(), 1e-12):.1%})\n")
    lines.append("| statistic | spurious p10 / p50 / p90 | true p10 / p50 / p90 | AUC | AUC (length-weighted) "
                 "| spurious length removed at <=1% / 2% / 5% true loss (t) |")
    lines.append("| --- | --- | --- | --- | --- | --- |")
    for k in STATS:
        a = auc(col[k], ~spur)
        aw = auc(col[k], ~spur, length)
        rm = [removable(col[k], length, spur, b) for b in BUDGETS]
        rm_s = " / ".join(f"{s:.1%} ({t:.3g})" for s, t in rm)
        lines.append(f"| {k} | {_q(col[k][spur])} | {_q(col[k][~spur])} | {a:.3f} | {aw:.3f} | {rm_s} |")
    lines.append("\nRule `statistic < t and length < L` (t the largest within the budget): spurious length "
                 "removed at <=1% / 2% / 5% true-length loss\n")
    lines.append("| statistic | " + " | ".join(f"L = {m:g}" for m in MAX_LENGTHS) + " |")
    lines.append("| --- |" + " --- |" * len(MAX_LENGTHS))
    for k in ("occ_mean", "occ_min", "occ_p10", "face_mean"):
        cells = []
        for m in MAX_LENGTHS:
            rm = [removable(col[k], length, spur, b, m) for b in BUDGETS]
            cells.append(" / ".join(f"{s:.1%} ({t:.2f})" for s, t in rm))
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def family_table(recs: List[dict]) -> str:
    fam: Dict[str, Dict[str, float]] = defaultdict(lambda: defaultdict(float))
    shapes: Dict[str, set] = defaultdict(set)
    for r in recs:
        f = fam[r["family"]]
        f["spur" if r["spurious"] else "true"] += r["length"]
        f["n_spur"] += r["spurious"]
        shapes[r["family"]].add(r["shape"])
    total_spur = sum(f["spur"] for f in fam.values())
    lines = ["| family | shapes | spurious paths | spurious length (l) | per shape | share of family's path length "
             "| share of all spurious length |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, f in sorted(fam.items(), key=lambda kv: -kv[1]["spur"]):
        n = len(shapes[name])
        lines.append(f"| {name} | {n} | {int(f['n_spur'])} | {f['spur']:.0f} | {f['spur'] / n:.1f} | "
                     f"{f['spur'] / max(f['spur'] + f['true'], 1e-12):.1%} | {f['spur'] / max(total_spur, 1e-12):.1%} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------- main
def measure(model, data: Path, refine_options: dict, checks=(), progress: bool = True):
    """(path records, end-to-end results per check) of every shape in ``data``."""
    recs: List[dict] = []
    results: Dict = {c: [] for c in [None] + list(checks)}
    shapes = load_shapes(data)
    for i, s in enumerate(shapes):
        t0 = time.perf_counter()
        grid = model.predict(s.points)
        raw = to_pwl(grid)
        ref = refine(raw, grid.resolution, **refine_options)
        gt = resample_curves(s.curves, SPACING)
        tree = cKDTree(gt)
        family = str(s.meta.get("family", "abc"))
        for graph_name, g in (("raw", raw), ("refined", ref)):
            for r in path_records(grid, g, raw, tree):
                r.update(set=data.name, shape=s.name, family=family, graph=graph_name)
                recs.append(r)
        if checks:
            for c in results:
                results[c].append(end_to_end(grid, raw, gt, c, refine_options))
        if progress:
            print(f"  {data.name} {i + 1}/{len(shapes)} {s.name} {time.perf_counter() - t0:.2f} s",
                  file=sys.stderr, flush=True)
    return recs, results


def _option(text: str):
    key, _, value = text.partition("=")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", default=None, help="model file (default: the packaged model)")
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--data", action="append", default=None,
                    help="a folder of .npz shapes; repeat for several sets (default: the ABC dev set)")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--records", default=None, help="also write every path's record here (.npz)")
    ap.add_argument("--refine", action="append", default=[], metavar="KEY=VALUE",
                    help="a refine option for the refined graph (repeatable)")
    ap.add_argument("--check", action="append", default=[], metavar="WHERE:T:L",
                    help="try the rule end to end: WHERE raw or refined, T a probability, L in l (repeatable)")
    args = ap.parse_args(argv)
    checks = []
    for text in args.check:
        where, t, length = text.split(":")
        if where not in ("raw", "refined"):
            ap.error(f"--check {text}: WHERE must be raw or refined")
        checks.append((where, float(t), float(length)))
    if args.threads and args.backend == "torch":
        import torch

        torch.set_num_threads(args.threads)
    model = nervecore.load_model(args.backend, args.weights)
    refine_options = dict(_option(t) for t in args.refine)
    datas = [Path(d) for d in (args.data or [_default_data()])]
    print(f"weights: {args.weights or 'packaged default'}; refine options: {refine_options or 'defaults'}")
    everything: List[dict] = []
    for data in datas:
        recs, results = measure(model, data, refine_options, checks)
        everything += recs
        for graph_name in ("raw", "refined"):
            print(report(f"{data.name}: {graph_name} graph", [r for r in recs if r["graph"] == graph_name]))
        print(f"\n### {data.name}: spurious length per family (refined graph)\n")
        print(family_table([r for r in recs if r["graph"] == "refined"]))
        print(f"\n### {data.name}: spurious length per family (raw graph)\n")
        print(family_table([r for r in recs if r["graph"] == "raw"]))
        if checks:
            print(f"\n### {data.name}: the rule end to end\n")
            print(check_table(results, checks))
    if args.records:
        keys = sorted(everything[0]) if everything else []
        np.savez_compressed(args.records, **{k: np.array([r[k] for r in everything]) for k in keys})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
