"""The NerVE network's backend-neutral half: a backend supplies only its layers.

- :mod:`.config`: :class:`ModelConfig`;
- :mod:`.weights`: the shared weight layout and the weights file;
- :mod:`.inputs`: :class:`NetworkInputs` of a cloud (normalisation, input policy, kNN, M_o);
- :mod:`.targets`: :class:`Targets` of a shape's curves, the cubes each decoder is trained on;
- :mod:`.outputs`: :class:`NetworkOutputs` and their conversion to a :class:`~nervecore.NerveGrid`;
- :mod:`.base`: :class:`Model`, prediction and the forward flow every backend shares;
- :mod:`.training`: the ``fit`` loop (batches, ranks, resuming, warm-up, EMA);
- :mod:`.registry`: backends by name, ``create_model``, ``load_model``, the packaged weights.
"""

from .base import AUTO_TTA, AUTO_TTA_POINTS, MAX_TTA, Model, check_tta, resolve_tta
from .config import CONFIG_LIMITS, ModelConfig
from .inputs import NetworkInputs, check_points, lower_neighbours, prepare_inputs
from .outputs import NetworkOutputs, check_mask, outputs_to_grid
from .registry import (BUILTIN_BACKENDS, ENTRY_POINT_GROUP, available_backends, backend_class, create_model,
                       default_weights_path, load_model)
from .targets import PreparedSample, Targets, TrainingCubes, check_curves_input, prepare_targets, training_cubes
from .weights import (MAX_WEIGHTS_BYTES, WEIGHTS_FORMAT, WEIGHTS_VERSION, average_weights, check_weights,
                      check_weights_file, init_weights, read_weights, weight_shapes, write_weights)

__all__ = [
    "ModelConfig",
    "Model",
    "NetworkInputs",
    "Targets",
    "NetworkOutputs",
    "PreparedSample",
    "available_backends",
    "backend_class",
    "create_model",
    "load_model",
    "default_weights_path",
    "prepare_inputs",
    "prepare_targets",
    "TrainingCubes",
    "training_cubes",
    "init_weights",
    "weight_shapes",
    "read_weights",
    "average_weights",
    "check_weights_file",
    "check_weights",
    "write_weights",
    "lower_neighbours",
    "outputs_to_grid",
    "check_points",
    "check_tta",
    "resolve_tta",
    "AUTO_TTA",
    "AUTO_TTA_POINTS",
    "check_mask",
    "check_curves_input",
    "CONFIG_LIMITS",
    "MAX_TTA",
    "MAX_WEIGHTS_BYTES",
    "WEIGHTS_FORMAT",
    "WEIGHTS_VERSION",
    "BUILTIN_BACKENDS",
    "ENTRY_POINT_GROUP",
]
