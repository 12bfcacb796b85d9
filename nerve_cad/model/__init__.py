"""The NerVE network, its training and the shipped weights."""

from .network import NerveConfig, NerveNet, NerveOutput, predict_grid

__all__ = ["NerveConfig", "NerveNet", "NerveOutput", "predict_grid"]
