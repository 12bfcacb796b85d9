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
