"""The NerVE network in PyTorch: the layers, forward pass, losses and Adam step, nothing else.

Inputs, masks, weights files and the conversion to a :class:`nervecore.NerveGrid` come from
:mod:`nervecore.network`; use ``nervecore.create_model("torch", ...)`` rather than this package.
"""

import torch  # noqa: F401  (fail here, with ModuleNotFoundError name='torch', when it is missing)

from .model import TorchModel
from .network import NerveNet

__all__ = ["TorchModel", "NerveNet"]
