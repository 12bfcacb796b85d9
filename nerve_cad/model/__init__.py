"""The NerVE network, its training, inference and the shipped models.

Names load on first use (PEP 562): ``extract`` runs the numpy network (``infer``) and
never imports torch; ``NerveNet``, ``load_model`` and training do.
"""

from importlib import import_module

_WHERE = {
    "DEFAULT_RESOLUTION": "files",
    "DEFAULT_WEIGHTS": "files",
    "shipped_weights": "files",
    "NerveConfig": "config",
    "InferenceNet": "infer",
    "load_inference_model": "infer",
    "ModelChoice": "choice",
    "predict_grid": "predict",
    "load_model": "checkpoint",
    "NerveNet": "network",
    "NerveOutput": "network",
}

__all__ = sorted(_WHERE)


def __getattr__(name):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f".{_WHERE[name]}", __name__), name)
