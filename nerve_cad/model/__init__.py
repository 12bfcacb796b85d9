"""The NerVE network, its training, inference and the shipped models."""

from .checkpoint import DEFAULT_RESOLUTION, DEFAULT_WEIGHTS, load_model, shipped_weights
from .network import NerveConfig, NerveNet, NerveOutput
from .predict import predict_grid

__all__ = ["DEFAULT_RESOLUTION", "DEFAULT_WEIGHTS", "NerveConfig", "NerveNet", "NerveOutput",
           "load_model", "predict_grid", "shipped_weights"]
