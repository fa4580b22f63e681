"""The paper's evaluation on a set of shapes: grid metrics, PWL and parametric CD/HD.

Protocol (the dev set's README, as PI3DETR and the paper): run the pipeline on the points as
given, outputs in that frame; resample every curve (ground truth, each PWL edge, each fitted
curve) every 0.01 along its arc length keeping its last point; CD / HD per shape; mean over
shapes; a shape with no output is a failure, listed and left out of the means. PWL scores are
of the grid's decoded PWL graph (what the paper and PI3DETR report as NerVE's PWL curves),
parametric scores of the refined, fitted curves.
Curve instances: the fitted curves matched one-to-one to the GT curves (each GT polyline one
instance) where their CD is < 0.005 (PI3DETR's mAP threshold; ``match_cd``), by
:func:`nervecore.metrics.match_curves`; per shape P = matches / fitted curves, R = matches /
GT curves and F1, averaged over shapes. :func:`group_scores` splits scores by a ``meta`` key
(the synthetic generator's ``family``) and :func:`format_worst` lists the worst shapes.
Stress tests: Gaussian noise with sigma in cube edges of the network's grid, and
resampling to fewer points (seeded).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable, List, Optional

import numpy as np

from .grid import NerveGrid, encode, normalization_for
from .metrics import MATCH_CD, curve_distances, grid_metrics, match_curves, resample
from .pipeline import Result, from_grid

__all__ = ["ShapeScore", "evaluate_shape", "evaluate", "summarise", "format_table", "perturb",
           "network_predictor", "gt_predictor", "teacher_forced_grid", "load_shapes", "curve_samples",
           "group_scores", "worst_shapes", "format_worst", "TABLE_COLUMNS", "CURVE_COLUMNS"]

SPACING = 0.01  # the protocol's resampling step


@dataclass
class ShapeScore:
    name: str
    failed: bool = False
    error: str = ""
    R_o: float = float("nan")
    P_o: float = float("nan")
    C_e: float = float("nan")
    D_p: float = float("nan")
    pwl_cd: float = float("nan")
    pwl_hd: float = float("nan")
    graph_cd: float = float("nan")  # the output's PWL graph (Result.pwl: refined, less dropped curves)
    graph_hd: float = float("nan")
    param_cd: float = float("nan")
    param_hd: float = float("nan")
    curves: int = 0
    gt_curves: int = 0
    matches: int = 0  # fitted curves matched one-to-one to GT curves (CD < match_cd)
    inst_p: float = float("nan")
    inst_r: float = float("nan")
    inst_f1: float = float("nan")
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)  # the shape's ``meta`` (family, seed...), if any


def curve_samples(curves, spacing: float = SPACING) -> List[np.ndarray]:
    """Protocol samples of each fitted curve: dense evaluation, then arc-length resampling."""
    return [resample(c.sample_spacing(spacing / 10.0), spacing) for c in curves]


def curve_points(curves, spacing: float = SPACING) -> np.ndarray:
    """Protocol samples of fitted curves, concatenated (:func:`curve_samples`)."""
    parts = curve_samples(curves, spacing)
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def perturb(points: np.ndarray, resolution: int, noise: float = 0.0, n_points: Optional[int] = None,
            seed: int = 0) -> np.ndarray:
    """The stress tests: keep ``n_points`` (without replacement), then add Gaussian noise of
    ``noise`` cube edges of the network's grid (l = 2 / r in the normalised frame)."""
    rng = np.random.default_rng(seed)
    pts = np.asarray(points, dtype=np.float64)
    if n_points is not None and n_points < len(pts):
        pts = pts[np.sort(rng.choice(len(pts), n_points, replace=False))]
    if noise:
        scale = normalization_for(pts).scale
        pts = pts + rng.normal(0.0, noise * (2.0 / resolution) / scale, pts.shape)
    return pts


Predictor = Callable[[np.ndarray, List[np.ndarray]], NerveGrid]


def network_predictor(model, tta: int | str = "auto", recover: Optional[dict] = None) -> Predictor:
    """``predict(points, curves)`` of a trained model (the curves are not looked at);
    ``tta`` > 1 averages that many symmetric copies (``Model.predict(points, tta=K)``),
    ``"auto"`` decides per cloud by its size (:func:`nervecore.network.resolve_tta`);
    ``recover``: the crease recovery's options (``Model.predict``)."""
    from .network import resolve_tta
    from .network.recovery import recovery_options

    resolve_tta(tta, 0)  # a bad value fails here, not at the first shape
    recovery_options(recover)  # and so does an unknown recovery option
    return lambda points, curves: model.predict(points, tta=tta, recover=recover)


def teacher_forced_grid(model, points, curves) -> NerveGrid:
    """The model's orientation and point predictions on every GT occupied cube (the training
    masks M_e = M_p), as a grid whose occupancy is the GT's: what the paper's C_e and D_p score."""
    from .network import prepare_inputs, prepare_targets

    inputs = prepare_inputs(points, model.config)
    targets = prepare_targets(curves, inputs.transform, model.resolution)
    out = model.predict_inputs(inputs, mask_e=targets.mask_e)
    r = model.resolution
    occ = targets.mask_e
    grid = NerveGrid.empty(r)
    grid.occupancy = occ.copy()
    grid.orientation = np.asarray(out.orientation_prob).reshape(r, r, r, 3) >= model.config.threshold
    local = np.clip(np.asarray(out.points, dtype=np.float64).reshape(r, r, r, 3)[occ], -1.0, 1.0)
    grid.points[occ] = grid.local_to_grid(local, np.argwhere(occ))
    grid.transform = inputs.transform
    return grid


def gt_predictor(resolution: int) -> Predictor:
    """An oracle that returns the ground-truth grid in the frame the network would use:
    it measures the post-processing alone, with no network."""

    def predict(points, curves):
        norm = normalization_for(points)
        grid = encode([norm.to_grid(c) for c in curves], resolution)
        return dataclasses.replace(grid, transform=norm)

    return predict


def evaluate_shape(name: str, points: np.ndarray, curves: List[np.ndarray], predict: Predictor,
                   refine_options: Optional[dict] = None, curve_options: Optional[dict] = None,
                   teacher_forced: Optional[Predictor] = None, match_cd: float = MATCH_CD,
                   on_result: Optional[Callable] = None, check_options: Optional[dict] = None) -> ShapeScore:
    """Score one shape; ``predict(points, curves) -> NerveGrid`` is the network or the GT oracle.

    ``teacher_forced(points, curves)``, when given, supplies the grid C_e and D_p are taken
    from (the paper's masks, see :func:`teacher_forced_grid`); R_o and P_o always come from
    ``predict``. ``match_cd`` is the CD below which a fitted and a GT curve match. The fitted
    curves are checked against ``points`` as :func:`nervecore.extract` does (``check_options``).
    ``on_result(score, points, curves, result)``, when given, sees every shape that produced a
    result (pictures of the evaluation).
    """
    score = ShapeScore(name, gt_curves=len(curves))
    t0 = time.perf_counter()
    try:
        grid = predict(points, curves)
        result: Result = from_grid(grid, refine_options, curve_options, points, check_options)
    except Exception as exc:  # one bad shape must not end an evaluation: it is a listed failure
        score.failed, score.error = True, f"{type(exc).__name__}: {exc}"
        return score
    score.seconds = time.perf_counter() - t0
    score.timings = dict(result.timings)
    gt_each = [resample(c, SPACING) for c in curves]
    gt_pts = np.concatenate(gt_each) if gt_each else np.zeros((0, 3))
    # Grid metrics against the GT grid in the prediction's frame.
    norm = grid.transform
    try:
        gt_grid = encode([norm.to_grid(c) for c in curves], grid.resolution)
        mask_o = np.clip(norm.to_grid(points), -1, 1)
        m = grid_metrics(grid, gt_grid, points=mask_o)
        score.R_o, score.P_o, score.C_e, score.D_p = m.recall, m.precision, m.orientation_correct, m.point_distance
        if teacher_forced is not None:
            tf = grid_metrics(teacher_forced(points, curves), gt_grid, points=mask_o)
            score.C_e, score.D_p = tf.orientation_correct, tf.point_distance
    except ValueError:
        pass  # GT curves outside the prediction's grid: grid metrics undefined for this shape
    if result.raw_pwl.num_edges == 0:  # isolated cubes alone are no PWL curve
        score.failed, score.error = True, "no output"
        if on_result is not None:
            on_result(score, points, curves, result)
        return score
    # "PWL" is the grid's own PWL graph, as the paper and PI3DETR score NerVE's PWL curves:
    # its edges resampled (the protocol), not its isolated cubes - those are no curve, and as
    # loose points they cover missed GT curves cheaply (on the held-out split they lowered
    # the mean PWL CD from 0.0082 to 0.0074). "param" is the end product, after refinement
    # and fitting; "graph" the PWL graph an output file holds (refined, less the edges of the
    # curves the cloud check dropped).
    score.pwl_cd, score.pwl_hd = curve_distances(result.raw_pwl.sample(SPACING, include_isolated=False), gt_pts)
    if result.pwl.num_edges:  # what a written output's PWL graph holds
        score.graph_cd, score.graph_hd = curve_distances(result.pwl.sample(SPACING, include_isolated=False), gt_pts)
    score.curves = len(result.curves)
    each = curve_samples(result.curves)
    if each:
        score.param_cd, score.param_hd = curve_distances(np.concatenate(each), gt_pts)
    match = match_curves(each, gt_each, match_cd)
    score.matches, score.inst_p, score.inst_r, score.inst_f1 = match.matches, match.precision, match.recall, match.f1
    if on_result is not None:
        on_result(score, points, curves, result)
    return score


def evaluate(shapes: Iterable, predict: Predictor, noise: float = 0.0,
             n_points: Optional[int] = None, resolution: int = 32, seed: int = 0, progress=None,
             **options) -> List[ShapeScore]:
    """Score every shape (objects with ``name``, ``points``, ``curves`` and optionally ``meta``)."""
    scores = []
    for i, s in enumerate(shapes):
        pts = perturb(s.points, resolution, noise, n_points, seed + i)
        scores.append(evaluate_shape(getattr(s, "name", str(i)), pts, s.curves, predict, **options))
        scores[-1].meta = dict(getattr(s, "meta", None) or {})
        if progress is not None:
            progress(scores[-1])
    return scores


_COLUMNS = ("R_o", "P_o", "C_e", "D_p", "pwl_cd", "pwl_hd", "graph_cd", "graph_hd", "param_cd", "param_hd",
            "inst_p", "inst_r", "inst_f1", "seconds")
_MEDIANS = ("pwl_cd", "param_cd")


def summarise(scores: List[ShapeScore]) -> dict:
    """Means over the shapes that produced output (NaN-aware), medians of the PWL and
    parametric CD (``pwl_cd_median``, ``param_cd_median``), plus the failures."""
    ok = [s for s in scores if not s.failed]
    out = {"shapes": len(scores), "failures": [s.name for s in scores if s.failed]}
    for col in _COLUMNS:
        vals = np.array([getattr(s, col) for s in ok], dtype=np.float64)
        out[col] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
    for col in _MEDIANS:
        vals = np.array([getattr(s, col) for s in ok], dtype=np.float64)
        out[col + "_median"] = float(np.nanmedian(vals)) if np.isfinite(vals).any() else float("nan")
    return out


def group_scores(scores: List[ShapeScore], key: str = "family", missing: str = "unknown") -> dict:
    """Scores split by ``score.meta[key]`` (``missing`` where a shape has none), groups sorted by name."""
    groups: dict = {}
    for s in scores:
        value = s.meta.get(key) if isinstance(s.meta, dict) else None
        groups.setdefault(missing if value in (None, "") else str(value), []).append(s)
    return dict(sorted(groups.items()))


# column -> (header, format); "fail" is the number of failures
_CELLS = {
    "shapes": ("shapes", "{:d}"),
    "fail": ("fail", "{:d}"),
    "R_o": ("R_o", "{:.3f}"),
    "P_o": ("P_o", "{:.3f}"),
    "C_e": ("C_e", "{:.3f}"),
    "D_p": ("D_p", "{:.5f}"),
    "pwl_cd": ("PWL CD", "{:.5f}"),
    "pwl_cd_median": ("PWL CD med", "{:.5f}"),
    "pwl_hd": ("PWL HD", "{:.4f}"),
    "graph_cd": ("graph CD", "{:.5f}"),
    "graph_hd": ("graph HD", "{:.4f}"),
    "param_cd": ("param CD", "{:.5f}"),
    "param_cd_median": ("param CD med", "{:.5f}"),
    "param_hd": ("param HD", "{:.4f}"),
    "inst_p": ("inst P", "{:.3f}"),
    "inst_r": ("inst R", "{:.3f}"),
    "inst_f1": ("inst F1", "{:.3f}"),
    "seconds": ("s/shape", "{:.3f}"),
}
TABLE_COLUMNS = ("shapes", "fail", "R_o", "P_o", "C_e", "D_p", "pwl_cd", "pwl_cd_median", "pwl_hd", "graph_cd",
                 "graph_hd", "param_cd", "param_cd_median", "param_hd", "inst_p", "inst_r", "inst_f1", "seconds")
CURVE_COLUMNS = ("shapes", "fail", "pwl_cd", "pwl_cd_median", "pwl_hd", "graph_cd", "graph_hd", "param_cd",
                 "param_cd_median", "param_hd", "inst_p", "inst_r", "inst_f1")


def _markdown(head: List[str], rows: List[List[str]], left: int = 1) -> str:
    """A Markdown table, columns padded to their widest cell (the first ``left`` left-aligned)."""
    widths = [max(len(r[i]) for r in [head] + rows) for i in range(len(head))]

    def line(cells):
        return "| " + " | ".join(c.ljust(w) if i < left else c.rjust(w)
                                 for i, (c, w) in enumerate(zip(cells, widths))) + " |"

    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(head), sep] + [line(r) for r in rows])


def format_table(summary, label: str = "", columns=TABLE_COLUMNS, title: str = "") -> str:
    """A Markdown table of one :func:`summarise` summary (row ``label``) or of several, given
    as ``[(label, summary), ...]``; ``columns`` from :data:`TABLE_COLUMNS` (the default) or
    :data:`CURVE_COLUMNS` (no grid metrics); ``title`` heads the label column."""
    rows = [(label, summary)] if isinstance(summary, dict) else list(summary)
    body = []
    for name, s in rows:
        cells = [str(name)]
        for col in columns:
            value = len(s["failures"]) if col == "fail" else s.get(col, float("nan"))
            cells.append(_CELLS[col][1].format(value))
        body.append(cells)
    return _markdown([title] + [_CELLS[c][0] for c in columns], body)


def worst_shapes(scores: List[ShapeScore], n: int = 5, key: str = "pwl_cd") -> List[ShapeScore]:
    """The ``n`` shapes with the largest ``key`` (failures and NaN left out: they are listed apart)."""
    ok = [s for s in scores if not s.failed and np.isfinite(getattr(s, key))]
    return sorted(ok, key=lambda s: getattr(s, key), reverse=True)[: max(int(n), 0)]


def format_worst(scores: List[ShapeScore], n: int = 5, key: str = "pwl_cd", group: Optional[str] = None) -> str:
    """A Markdown table of :func:`worst_shapes`: CD / HD, fitted and GT curve counts, instance F1;
    with ``group``, also each shape's ``meta[group]``."""
    head = ["shape"] + ([group] if group else []) + ["PWL CD", "PWL HD", "param CD", "param HD", "curves",
                                                       "GT curves", "inst F1"]
    body = []
    for s in worst_shapes(scores, n, key):
        cells = [s.name] + ([str(s.meta.get(group, "unknown"))] if group else [])
        cells += [f"{s.pwl_cd:.5f}", f"{s.pwl_hd:.4f}", f"{s.param_cd:.5f}", f"{s.param_hd:.4f}", str(s.curves),
                  str(s.gt_curves), f"{s.inst_f1:.3f}"]
        body.append(cells)
    return _markdown(head, body, left=2 if group else 1)


def scores_to_json(scores: List[ShapeScore]) -> list:
    return [asdict(s) for s in scores]


def load_shapes(data_dir: Path):
    """Every .npz sample in ``data_dir`` (the dev set's layout or the project's own), or every
    shape of a packed shard file (``nervecore dataset pack``)."""
    from .data import load_sample
    from .data.shard import Shard, is_shard

    if is_shard(data_dir):
        return Shard(data_dir).shapes()
    files = sorted(Path(data_dir).glob("*.npz"))
    if not files:
        raise FileNotFoundError(f"{data_dir}: no .npz shapes")
    return [load_sample(f) for f in files]
