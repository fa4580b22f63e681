"""Backends by name: ``create_model``, ``load_model``, the packaged default weights.

A backend is a :class:`~nervecore.network.Model` subclass, found in :data:`BUILTIN_BACKENDS` or
through an entry point of the group ``nervecore.backends``; its package (and framework) is
imported only when the backend is asked for.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from .base import Model
from .config import ModelConfig
from .weights import read_weights

__all__ = ["available_backends", "backend_class", "create_model", "load_model", "default_weights_path",
           "BUILTIN_BACKENDS", "ENTRY_POINT_GROUP", "WEIGHTS_DIR"]

ENTRY_POINT_GROUP = "nervecore.backends"

# name -> (module:attribute of the Model subclass, pip extra, framework module it needs).
# Entry points in the group ``nervecore.backends`` override / extend this map.
BUILTIN_BACKENDS: Dict[str, tuple] = {
    "torch": ("nervecore_torch:TorchModel", "torch", "torch"),
    "jax": ("nervecore_jax:JaxModel", "jax", "jax"),
    "numpy": ("nervecore.numpy_backend:NumpyModel", "", "numpy"),  # prediction only, no framework
}

# The packaged default weights live here, one file per resolution (default-r32.npz ships with the package).
WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"


def _entry_points() -> Dict[str, Any]:
    try:
        from importlib.metadata import entry_points

        return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    except Exception:  # pragma: no cover - broken metadata must not break the core
        return {}


def available_backends() -> List[str]:
    """Backend names known to this install (importable or not)."""
    return sorted(set(BUILTIN_BACKENDS) | set(_entry_points()))


def _import_source_checkout(module_name: str):
    """Import ``backends/<module_name>`` of a source checkout that was not pip-installed."""
    init = Path(__file__).resolve().parents[2] / "backends" / module_name / "__init__.py"
    if not init.is_file():
        return None
    spec = importlib.util.spec_from_file_location(module_name, init, submodule_search_locations=[str(init.parent)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(module_name, None)
        raise
    return module


def backend_class(name: str) -> type:
    """The Model subclass of backend ``name``, importing its package (and framework) now."""
    if not isinstance(name, str):
        raise ValueError(f"backend must be a name such as 'torch' or 'jax', got {name!r}")
    eps = _entry_points()
    builtin = BUILTIN_BACKENDS.get(name)
    if builtin is None and name not in eps:
        raise ValueError(f"unknown backend {name!r}; known backends: {', '.join(available_backends())}")
    target = eps[name].value if name in eps else builtin[0]
    extra = builtin[1] if builtin else name
    framework = builtin[2] if builtin else None
    module_name, _, attr = target.partition(":")
    hint = f"pip install nervecore[{extra}]"
    try:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            module = _import_source_checkout(module_name)
            if module is None:
                raise ImportError(f"the {name!r} backend ({module_name}) is not installed: {hint}") from None
    except ModuleNotFoundError as exc:
        missing = (exc.name or "").split(".")[0]
        if framework is None or missing == framework:
            raise ImportError(f"the {name!r} backend needs {missing or 'a missing package'}, which is not installed: {hint}") from None
        raise
    cls = getattr(module, attr or "Model", None)
    if not (isinstance(cls, type) and issubclass(cls, Model)):
        raise ImportError(f"backend {name!r}: {target} is not a nervecore.network.Model subclass")
    return cls


def create_model(backend: str, resolution: int = 32, seed: int = 0, **config) -> Model:
    """An untrained NerVE network of ``backend`` ("torch", "jax"); ``config`` keys of :class:`ModelConfig`."""
    cls = backend_class(backend)
    cfg = ModelConfig.from_dict({"resolution": resolution, **config})
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    return cls(cfg, seed=int(seed))


def default_weights_path(resolution: int = 32) -> Path:
    """Where the packaged default weights of a resolution live: ``nervecore/weights/default-r{r}.npz``."""
    return WEIGHTS_DIR / f"default-r{int(resolution)}.npz"


def load_model(backend: str, weights: Optional[str | os.PathLike] = None) -> Model:
    """A trained network of ``backend`` from a weights file (any backend's; ``None`` = packaged defaults).

    A checkpoint (saved with ``optimizer=True``) also restores the Adam state and counters.
    """
    cls = backend_class(backend)
    if weights is None:
        path = default_weights_path(32)
        if not path.is_file():
            raise FileNotFoundError(
                f"the packaged default weights are missing (looked for {path}; a broken install?): "
                "reinstall nervecore, or train a model with `nervecore train --data DIR --out RUN` "
                "and pass weights='RUN/model.npz'"
            )
    else:
        path = Path(weights)
    config, w, opt, extra = read_weights(path)
    model = cls(config, seed=int(extra.get("seed", 0)), weights=w)
    model.epochs_trained = int(extra.get("epochs_trained", 0))
    model.steps_trained = int(extra.get("steps_trained", 0))
    if opt:
        model.epoch_step = int(extra.get("epoch_step", 0))
        model._set_optimizer_state(opt)
    return model
