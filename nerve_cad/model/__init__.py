"""The NerVE network, its training and the shipped weights."""

from .network import NerveConfig, NerveNet, NerveOutput, predict_grid
from .train import DEFAULT_WEIGHTS, load_model

__all__ = ["DEFAULT_WEIGHTS", "NerveConfig", "NerveNet", "NerveOutput", "load_model",
           "predict_grid"]
