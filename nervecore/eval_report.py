"""Pictures of an evaluation (``nervecore eval --plot DIR``): per shape a PNG and an HTML view
with the ground truth in its own colour and the curves coloured by distance to it, and an
``index.html`` with the tables and a row per shape linking to both."""

from __future__ import annotations

import html
import math
import os
import re
from pathlib import Path
from typing import Dict, List, Optional, Sequence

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

    def __init__(self, directory, png: bool = True, names: Sequence[str] = (), stage=None) -> None:
        """``names``: the shapes' names, known before the run (their file names are then fixed
        up front: :meth:`targets`); ``stage``: a :class:`nervecore.atomic.Staging` that the
        pictures and the index are written into (published together when it closes), else
        they are written in place."""
        self.dir = Path(directory)
        self.png = png
        self.stage = stage
        self.files: Dict[str, Dict[str, str]] = {}
        self.errors: Dict[str, str] = {}
        self.stems: Dict[str, str] = {}
        for name in names:
            self._stem(name)

    def _stem(self, name: str) -> str:
        if name not in self.stems:
            stem = base = _safe(name)
            taken, k = set(self.stems.values()), 2
            while stem in taken or stem == "index":
                stem, k = f"{base}-{k}", k + 1
            self.stems[name] = stem
        return self.stems[name]

    def _kinds(self) -> List[str]:
        return ([".png"] if self.png else []) + [".html"]

    def targets(self) -> List[Path]:
        """Every file of the report: the pictures of the names given up front, and the index."""
        return [self.dir / f"{stem}{ext}" for stem in self.stems.values() for ext in self._kinds()] + [
            self.dir / "index.html"]

    def _open(self, target: Path) -> Path:
        return target if self.stage is None else self.stage.reserve(target)

    def _drop(self, target: Path) -> None:
        if self.stage is not None:
            self.stage.drop(target)
        else:
            try:
                os.unlink(target)
            except OSError:
                pass

    def __call__(self, score: ShapeScore, points, curves, result) -> None:
        stem = self._stem(score.name)
        title = f"{score.name}: {len(result.curves)} curves, {len(curves)} GT"
        written: List[Path] = []
        try:
            for ext in self._kinds():
                target = self.dir / f"{stem}{ext}"
                tmp = self._open(target)
                written.append(target)
                save_plot(tmp, points, result.pwl, result.curves, title=title, gt=curves)
        except Exception as exc:  # noqa: BLE001 - a picture must not end an evaluation; both or neither
            for p in written:
                self._drop(p)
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
        if self.stage is None:
            with atomic_write(path, "w") as fh:
                fh.write(page)
        else:
            self.stage.reserve(path).write_text(page, encoding="utf-8")
        return path
