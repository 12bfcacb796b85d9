"""nerve-cad: sharp feature curves from point clouds as CAD geometry (NerVE on OpenCascade)."""

from .values.curves import BSpline, Circle, Ellipse, Line
from .values.frame import Frame
from .values.grid import CurveSet, NerveGrid, PWLGraph

__version__ = "0.1.0"

__all__ = [
    "BSpline",
    "Circle",
    "CurveSet",
    "Ellipse",
    "Frame",
    "Line",
    "NerveGrid",
    "PWLGraph",
    "__version__",
]
