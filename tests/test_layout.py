"""The layout of the pipeline's stages (grid/, refine/, fitting/, network/): each can be read alone.

Checked statically on the source: no import circles among their modules (nor through the rest
of the package into network/), no module over 600 lines, no private name imported from another
sub-package (the backends and the rest of nervecore take only public names of network/), no
``object.__setattr__`` outside a class's own ``__post_init__`` (frozen public types are never
patched from outside), and the backends supply layers only (no forward flow of their own).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "nervecore"
STAGES = ("grid", "refine", "fitting", "network")
BACKENDS = ROOT.parent / "backends"


def _modules():
    out = {}
    for stage in STAGES:
        for f in sorted((ROOT / stage).glob("*.py")):
            name = f"nervecore.{stage}" if f.name == "__init__.py" else f"nervecore.{stage}.{f.stem}"
            out[name] = f
    return out


def _imports(name: str, path: Path, top_level_only: bool):
    """(module imported, names taken from it) for every import of ``path``."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            yield base, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []


def _sub_package(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "nervecore" and len(parts) > 1 else module


def _import_graph(mods: dict) -> dict:
    """Module -> the modules of ``mods`` it imports at top level (the first match of each import)."""
    graph = {}
    for name, path in mods.items():
        deps = set()
        for base, names in _imports(name, path, top_level_only=True):
            for cand in [f"{base}.{n}" for n in names] + [base]:
                if cand in mods and cand != name:
                    deps.add(cand)
                    break
        graph[name] = deps
    return graph


def test_no_import_circles_among_the_stages():
    mods = _modules()
    graph = _import_graph(mods)
    # a package's __init__ re-exports its modules; a module importing its own package's
    # __init__ would close a circle through it, which the search below finds too
    state = {}

    def visit(m, stack):
        state[m] = "open"
        for d in graph[m]:
            if state.get(d) == "open":
                pytest.fail(f"import circle: {' -> '.join(stack + [m, d])}")
            if d not in state:
                visit(d, stack + [m])
        state[m] = "done"

    for m in graph:
        if m not in state:
            visit(m, [])


@pytest.mark.parametrize("name,path", sorted(_modules().items()))
def test_modules_stay_short(name, path):
    n = len(path.read_text().splitlines())
    assert n <= 600, f"{name}: {n} lines"


def test_no_private_names_across_sub_packages():
    bad = []
    for name, path in _modules().items():
        for base, names in _imports(name, path, top_level_only=False):
            if not base.startswith("nervecore"):
                continue
            other = _sub_package(base) != _sub_package(name)
            if other and (any(p.startswith("_") for p in base.split(".")[1:])
                          or any(n.startswith("_") for n in names)):
                bad.append(f"{name}: from {base} import {names}")
    assert not bad, bad


def test_no_object_setattr_from_outside_a_class():
    bad = []
    for name, path in _modules().items():
        tree = ast.parse(path.read_text())
        allowed = set()
        for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
            for fn in cls.body:
                if isinstance(fn, ast.FunctionDef) and fn.name == "__post_init__":
                    allowed |= {id(n) for n in ast.walk(fn)}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr == "__setattr__"
                    and isinstance(node.value, ast.Name) and node.value.id == "object" and id(node) not in allowed):
                bad.append(f"{name}:{node.lineno}")
    assert not bad, bad


def test_import_nervecore_exposes_io_and_data():
    import nervecore

    assert callable(nervecore.io.save_curves) and callable(nervecore.io.load_curves)
    assert callable(nervecore.data.read_points)
    assert {"io", "data"} <= set(nervecore.__all__) and {"io", "data"} <= set(dir(nervecore))


def _package_modules():
    """Every module of nervecore (stages included) and of the backends, by dotted name."""
    out = {}
    for f in sorted(ROOT.rglob("*.py")):
        parts = ("nervecore",) + f.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    for f in sorted(BACKENDS.rglob("*.py")):
        parts = f.relative_to(BACKENDS).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def test_no_import_circle_runs_through_network():
    mods = _package_modules()
    graph = _import_graph(mods)

    def reaches(start, goal):
        seen, todo = set(), [start]
        while todo:
            m = todo.pop()
            for d in graph.get(m, ()):
                if d == goal:
                    return True
                if d not in seen:
                    seen.add(d)
                    todo.append(d)
        return False

    network = [m for m in mods if m == "nervecore.network" or m.startswith("nervecore.network.")]
    assert len(network) >= 8
    bad = [m for m in network if reaches(m, m)]
    assert not bad, f"import circles through {bad}"


def test_no_private_network_names_outside_network():
    bad = []
    for name, path in _package_modules().items():
        if name.startswith("nervecore.network"):
            continue
        for base, names in _imports(name, path, top_level_only=False):
            if base == "nervecore.network" or base.startswith("nervecore.network."):
                if any(p.startswith("_") for p in base.split(".")[2:]) or any(n.startswith("_") and not n.startswith("__") for n in names):
                    bad.append(f"{name}: from {base} import {names}")
    assert not bad, bad


def test_backends_supply_layers_not_the_forward_flow():
    """The masking sequence lives once, in Model._forward; a backend defines the layer hooks."""
    from nervecore.network import Model

    hooks = {"_encode", "_decode_occupancy", "_decode_edges"}
    for path in [ROOT / "numpy_backend.py", BACKENDS / "nervecore_torch" / "model.py",
                 BACKENDS / "nervecore_jax" / "model.py"]:
        tree = ast.parse(path.read_text())
        cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name.endswith("Model"))
        methods = {f.name for f in cls.body if isinstance(f, ast.FunctionDef)}
        assert hooks <= methods, (path.name, hooks - methods)
        assert not methods & {"_forward", "predict", "predict_inputs", "fit"}, (path.name, methods)
    assert "mask_e = " in ast.get_source_segment(
        (ROOT / "network" / "base.py").read_text(),
        next(f for f in ast.walk(ast.parse((ROOT / "network" / "base.py").read_text()))
             if isinstance(f, ast.FunctionDef) and f.name == "_forward"))
    assert Model._forward.__qualname__ == "Model._forward"


def test_nervecore_model_is_a_thin_compatibility_module():
    import nervecore.model
    import nervecore.network

    assert len((ROOT / "model.py").read_text().splitlines()) <= 20
    assert set(nervecore.model.__all__) == set(nervecore.network.__all__)
    for name in nervecore.network.__all__:
        assert getattr(nervecore.model, name) is getattr(nervecore.network, name)
