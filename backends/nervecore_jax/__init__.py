"""The NerVE network in JAX: the layers, forward pass, losses and optax Adam step, nothing else.

Inputs, masks, weights files and the conversion to a :class:`nervecore.NerveGrid` come from
:mod:`nervecore.network`; use ``nervecore.create_model("jax", ...)`` rather than this package.
Weights are the shared layout, so a torch model's file loads here and back.
"""

import jax  # noqa: F401  (fail here, with ModuleNotFoundError name='jax', when it is missing)
try:
    import optax  # noqa: F401
except ModuleNotFoundError as exc:  # jax without optax: name the extra that brings both
    raise ImportError("the 'jax' backend needs optax, which is not installed: pip install nervecore[jax]") from exc

from .model import JaxModel, cube_bucket, point_bucket, trace_counts

__all__ = ["JaxModel", "cube_bucket", "point_bucket", "trace_counts"]
