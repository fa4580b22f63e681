"""Shared junctions in STEP files: OpenCascade's wireframe rewritten as an edge-based one.

OpenCascade's STEP writer has no topology for edges outside faces: a compound of free edges
becomes a ``GEOMETRIC_CURVE_SET`` of ``TRIMMED_CURVE`` s, one per edge, and a reader makes
each its own two vertices. ISO 10303 has the topological form, which OpenCascade's reader
understands (``StepToTopoDS_Builder`` on an ``EDGE_BASED_WIREFRAME_MODEL``): ``VERTEX_POINT``
s shared by ``EDGE_CURVE`` s on the same basis curves, in a ``CONNECTED_EDGE_SET``, under an
``EDGE_BASED_WIREFRAME_SHAPE_REPRESENTATION`` (AP203 / AP214 / AP242). :func:`share_vertices`
rewrites the data section of OpenCascade's output (written with ``write.step.assembly`` off:
one curve set per edge in the compound's order, held by one shape representation) into that
form, one connected edge set per edge (a reader makes each set a wire and would "heal" a
longer one by merging the ends of consecutive edges); the geometry entities, the
product structure and the unit context stay as OpenCascade wrote them.
"""

from __future__ import annotations

import re
from typing import Dict, List, Sequence, Tuple

import numpy as np

__all__ = ["share_vertices"]

_ENTITY = re.compile(r"^#(\d+) = (.*?);[ \t]*$", re.S | re.M)
_TRIMMED = re.compile(r"TRIMMED_CURVE\('[^']*',#(\d+),\(#(\d+),[^)]*\)\),\(#(\d+),[^)]*\)\),\.([TF])\.,")
_REFS = re.compile(r"#(\d+)")
_SHAPE_REP = re.compile(r"(?:GEOMETRICALLY_BOUNDED_WIREFRAME_)?SHAPE_REPRESENTATION\('[^']*',\(([^)]*)\),(#\d+)\)")
_POINT = re.compile(r"CARTESIAN_POINT\('[^']*',\(([^)]*)\)\)")


def _real(x: float) -> str:
    """A STEP real (always with a decimal point), to full double precision."""
    return f"{x:.17E}"


def _entities(data: str) -> Tuple[Dict[int, str], Dict[int, str]]:
    """The data section's entities: (as written, with their line breaks removed)."""
    raw = {int(k): v for k, v in _ENTITY.findall(data)}
    return raw, {k: "".join(line.strip() for line in v.splitlines()) for k, v in raw.items()}


def _point(text: str) -> np.ndarray:
    m = _POINT.fullmatch(text)
    if not m:
        raise ValueError(f"not a CARTESIAN_POINT: {text[:60]}")
    return np.array([float(v) for v in m.group(1).split(",")])


def _curve_sets(ents: Dict[int, str]) -> List[Tuple[int, int, int, int, int, bool]]:
    """Per GEOMETRIC_CURVE_SET, in file order: (set, trimmed curve, basis, trim 1, trim 2, sense)."""
    out = []
    for k in sorted(ents):
        if not ents[k].startswith("GEOMETRIC_CURVE_SET("):
            continue
        items = _REFS.findall(ents[k])
        if len(items) != 1:
            raise ValueError(f"curve set #{k} holds {len(items)} curves, not 1")
        t = int(items[0])
        m = _TRIMMED.match(ents.get(t, ""))
        if not m:
            raise ValueError(f"curve set #{k}: #{t} is not a trimmed curve")
        out.append((k, t, int(m.group(1)), int(m.group(2)), int(m.group(3)), m.group(4) == "T"))
    return out


def share_vertices(text: str, points: np.ndarray, pairs: Sequence[Tuple[int, int]], tol: float) -> str:
    """OpenCascade's STEP ``text`` with its curve sets turned into one edge-based wireframe.

    ``points`` (V, 3) are the junctions, ``pairs`` each edge's (start, end) junction in the
    compound's order; ``tol`` bounds how far a trimmed curve's ends may be from them (a check
    that the curve sets are the edges, in order). Raises ``ValueError`` when the text is not
    the form OpenCascade writes.
    """
    head, sep, rest = text.partition("\nDATA;\n")
    data, sep2, tail = rest.partition("\nENDSEC;")
    if not sep or not sep2:
        raise ValueError("no DATA section in OpenCascade's STEP output")
    raw, ents = _entities(data)
    sets = _curve_sets(ents)
    if len(sets) != len(pairs):
        raise ValueError(f"OpenCascade wrote {len(sets)} curve sets for {len(pairs)} edges")
    for (_, _, _, p1, p2, sense), (a, b) in zip(sets, pairs):
        ends = (_point(ents[p1]), _point(ents[p2]))[:: 1 if sense else -1]
        if max(np.abs(ends[0] - points[a]).max(), np.abs(ends[1] - points[b]).max()) > tol:
            raise ValueError("OpenCascade's curve sets are not the compound's edges in order")
    owners = [k for k, v in ents.items() if not v.startswith("GEOMETRIC_CURVE_SET(")
              and any(f"#{s}," in v or f"#{s})" in v for s, *_ in sets)]
    if len(owners) != 1 or not _SHAPE_REP.fullmatch(ents[owners[0]]):
        raise ValueError("the curve sets are not held by one shape representation")
    nxt = max(ents) + 1
    new: Dict[int, str] = {}
    vertex = []
    for q in np.asarray(points, dtype=np.float64).tolist():
        new[nxt] = f"CARTESIAN_POINT('',({','.join(_real(x) for x in q)}))"
        new[nxt + 1] = f"VERTEX_POINT('',#{nxt})"
        vertex.append(nxt + 1)
        nxt += 2
    edges = []
    for (_, _, basis, _, _, sense), (a, b) in zip(sets, pairs):
        first, last = (a, b) if sense else (b, a)
        new[nxt] = f"EDGE_CURVE('',#{vertex[first]},#{vertex[last]},#{basis},.{'T' if sense else 'F'}.)"
        edges.append(nxt)
        nxt += 1
    sets_ = []
    for e in edges:
        new[nxt] = f"CONNECTED_EDGE_SET('',(#{e}))"
        sets_.append(nxt)
        nxt += 1
    new[nxt] = f"EDGE_BASED_WIREFRAME_MODEL('',({','.join(f'#{c}' for c in sets_)}))"
    model = nxt
    dropped = {i for s in sets for i in (s[0], s[1], s[3], s[4])}
    rep = _SHAPE_REP.fullmatch(ents[owners[0]])
    keep = [i for i in rep.group(1).split(",") if int(i[1:]) not in dropped]
    new[owners[0]] = f"EDGE_BASED_WIREFRAME_SHAPE_REPRESENTATION('',({','.join(keep + [f'#{model}'])}),{rep.group(2)})"
    for i in dropped:
        del raw[i]
    raw.update(new)
    body = "".join(f"#{k} = {v};\n" for k, v in sorted(raw.items()))
    return f"{head}\nDATA;\n{body}ENDSEC;{tail}"
