"""Pictures of an evaluation (``nervecore eval --plot DIR``): per shape a PNG and an HTML view
with the ground truth in its own colour and the curves coloured by distance to it, and an
``index.html`` with the tables and a row per shape linking to both."""

from __future__ import annotations

import html
import math
import os
import re
from pathlib import Path
from typing import Dict, List, Optional

from .evaluation import TABLE_COLUMNS, ShapeScore, _CELLS
from .plot import DISTANCE_COLORS, DISTANCE_STEPS, GT_COLOR, save_plot

__all__ = ["EvalPlots"]


def _safe(name: str) -> str:
    """A file-name stem for a shape name (letters, digits, ``-_.`` only)."""
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("._") or "shape"
    return stem[:100]


class EvalPlots:
    """``on_result`` for :func:`nervecore.evaluation.evaluate`: writes ``DIR/NAME.png`` and
    ``DIR/NAME.html`` per shape (both or neither), then :meth:`write_index` the index page."""

    def __init__(self, directory, png: bool = True) -> None:
        self.dir = Path(directory)
        self.png = png
        self.files: Dict[str, Dict[str, str]] = {}
        self.errors: Dict[str, str] = {}

    def __call__(self, score: ShapeScore, points, curves, result) -> None:
        stem = _safe(score.name)
        taken = {f["stem"] for f in self.files.values()}
        base, k = stem, 2
        while stem in taken:
            stem, k = f"{base}-{k}", k + 1
        title = f"{score.name}: {len(result.curves)} curves, {len(curves)} GT"
        written: List[Path] = []
        try:
            kinds = ([".png"] if self.png else []) + [".html"]
            for ext in kinds:
                written.append(save_plot(self.dir / f"{stem}{ext}", points, result.pwl, result.curves,
                                         title=title, gt=curves))
        except Exception as exc:  # noqa: BLE001 - a picture must not end an evaluation; both or neither
            for p in written:
                try:
                    os.unlink(p)
                except OSError:
                    pass
            self.errors[score.name] = f"{type(exc).__name__}: {exc}"
            return
        self.files[score.name] = {"stem": stem, **{p.suffix[1:]: p.name for p in written}}

    def write_index(self, scores: List[ShapeScore], summary: dict, label: str, groups: Optional[dict] = None) -> Path:
        from .io import atomic_write

        def cell(col, s):
            v = len(s["failures"]) if col == "fail" else s.get(col, float("nan"))
            return _CELLS[col][1].format(v)

        head = "".join(f"<th>{html.escape(_CELLS[c][0])}</th>" for c in TABLE_COLUMNS)
        rows = [(label, summary)] if not groups else list(groups.items()) + [("all", summary)]
        table = "".join(f"<tr><th>{html.escape(str(n))}</th>" + "".join(f"<td>{cell(c, s)}</td>" for c in TABLE_COLUMNS)
                        + "</tr>" for n, s in rows)

        def num(x, fmt):
            return "" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)

        shape_rows = []
        for s in scores:
            f = self.files.get(s.name, {})
            pic = (f'<a href="{html.escape(f["html"])}"><img src="{html.escape(f["png"])}" alt="" loading="lazy"></a>'
                   if "png" in f else "")
            links = " ".join(f'<a href="{html.escape(f[k])}">{k.upper()}</a>' for k in ("html", "png") if k in f)
            note = html.escape(s.error or self.errors.get(s.name, ""))
            shape_rows.append(
                f"<tr><td>{pic}</td><th>{html.escape(s.name)}</th><td>{s.curves}</td><td>{s.gt_curves}</td>"
                f"<td>{num(s.pwl_cd, '{:.5f}')}</td><td>{num(s.pwl_hd, '{:.4f}')}</td>"
                f"<td>{num(s.param_cd, '{:.5f}')}</td><td>{num(s.param_hd, '{:.4f}')}</td>"
                f"<td>{num(s.inst_f1, '{:.3f}')}</td><td>{links}</td><td>{note}</td></tr>")
        legend = (f'<span style="color:{GT_COLOR}">&#9632;</span> ground truth &nbsp; '
                  + " &nbsp; ".join(f'<span style="color:{c}">&#9632;</span> {t}' for c, t in zip(
                      DISTANCE_COLORS, [f"&lt; {DISTANCE_STEPS[0]:.1%}", f"&lt; {DISTANCE_STEPS[1]:.1%}",
                                        f"&gt; {DISTANCE_STEPS[1]:.1%}"]))
                  + " of the part's diagonal from the ground truth")
        page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>nervecore eval: {html.escape(label)}</title>
<style>
 body{{font:13px system-ui,sans-serif;margin:16px;color:#222}} table{{border-collapse:collapse;margin:8px 0 20px}}
 td,th{{border:1px solid #ccc;padding:3px 7px;text-align:right}} th{{background:#f4f4f4}}
 img{{width:160px;height:160px;object-fit:contain;display:block}}
</style></head><body>
<h1>nervecore eval: {html.escape(label)}</h1>
<table><tr><th></th>{head}</tr>{table}</table>
<p>{legend}</p>
<table><tr><th>picture</th><th>shape</th><th>curves</th><th>GT curves</th><th>PWL CD</th><th>PWL HD</th>
<th>param CD</th><th>param HD</th><th>inst F1</th><th>views</th><th>note</th></tr>
{"".join(shape_rows)}
</table></body></html>
"""
        path = self.dir / "index.html"
        with atomic_write(path, "w") as fh:
            fh.write(page)
        return path
