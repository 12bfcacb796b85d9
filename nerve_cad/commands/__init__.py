"""Subcommands of the nerve-cad CLI, one module each."""


def resolution_arg(text: str):
    """--resolution's value: "auto" or a whole number (argparse's ``type``)."""
    import argparse

    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'auto' or a whole number, not {text!r}") from None


def _timeout(text: str) -> float | None:
    """A --timeout value: seconds > 0, or None for 0 (no limit)."""
    import argparse
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return v or None


def add_timeout_argument(parser, what: str,
                         then: str = "it is stopped with a one-line error") -> None:
    """``--timeout S`` (default ``WORKER_TIMEOUT_S``, 0 for no limit, read as None): how long
    ``what`` may run in its worker process before it is killed (``then`` says what
    follows)."""
    from ..constants import WORKER_TIMEOUT_S

    parser.add_argument("--timeout", type=_timeout, default=WORKER_TIMEOUT_S, metavar="S",
                        help=f"seconds {what} may take before {then}; 0 for no limit "
                             f"(default: {WORKER_TIMEOUT_S:g})")


def checked_thresholds(model, threshold: float | None, low_threshold: float | None):
    """``model.predict.occupancy_thresholds`` for --threshold / --low-threshold, a bad pair
    as a one-line input error."""
    from ..errors import NerveInputError
    from ..model.predict import occupancy_thresholds

    try:
        return occupancy_thresholds(model, threshold, low_threshold)
    except ValueError as err:
        raise NerveInputError(None, f"{err}: give --threshold and --low-threshold in [0, 1], "
                              "the low one at most the other") from None
