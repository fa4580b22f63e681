"""Follow ``points`` through ``nervecore.extract`` and count the calls that climb back up.

Runs one ``nervecore.extract`` (packaged weights, numpy backend) on a dev-set part under
``sys.setprofile`` and records every distinct call edge (caller function -> callee function)
between two nervecore modules. A call *climbs back up* when the callee's module imports the
caller's module, directly or not (the import graph of the source, top-level and local
imports): a lower layer calling into a higher one, through a callback, an overridden hook or
a subclass. Also prints how many distinct edges enter each module.

    python benchmarks/call_climbs.py [--data DIR]
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import Counter
from pathlib import Path

import numpy as np

import nervecore

ROOT = Path(nervecore.__file__).resolve().parent
DEFAULT_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "abc-dev"


def module_files():
    out = {}
    for f in ROOT.rglob("*.py"):
        parts = f.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def import_graph(mods):
    graph = {}
    for name, f in mods.items():
        pkg = name if f.name == "__init__.py" else name.rsplit(".", 1)[0]
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                for a in node.names:
                    for cand in (f"{base}.{a.name}", base):
                        if cand in mods:
                            deps.add(cand)
                            break
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name in mods}
        deps.discard(name)
        graph[name] = deps
    return graph


def below(graph, m):
    seen, todo = set(), [m]
    while todo:
        for n in graph.get(todo.pop(), ()):
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return seen


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args(argv)
    mods = module_files()
    graph = import_graph(mods)
    file2mod = {str(v): k for k, v in mods.items()}
    f = sorted(args.data.glob("*.npz"))[0]
    pts = np.load(f)["points"]
    model = nervecore.load_model(backend="numpy")
    edges: Counter = Counter()

    def prof(frame, event, arg):
        if event != "call" or frame.f_back is None:
            return
        callee = file2mod.get(frame.f_code.co_filename)
        caller = file2mod.get(frame.f_back.f_code.co_filename)
        if callee and caller and callee != caller:
            edges[(caller, frame.f_back.f_code.co_name, callee, frame.f_code.co_name)] += 1

    sys.setprofile(prof)
    nervecore.extract(pts, model=model)
    sys.setprofile(None)
    climbs = sorted(e for e in edges if e[0] in below(graph, e[2]))
    print(f"{f.name}: {len(edges)} distinct cross-module call edges, {len(climbs)} climb back up")
    for a, fa, b, fb in climbs:
        print(f"  {a}.{fa} -> {b}.{fb}")
    entries = Counter(e[2] for e in edges)
    print("edges entering each module:", ", ".join(f"{m} {n}" for m, n in sorted(entries.items())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
