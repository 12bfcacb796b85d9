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


def add_coarse_gate_argument(parser) -> None:
    """--coarse-gate, for the commands that take --resolution auto."""
    parser.add_argument("--coarse-gate", type=float, default=None, metavar="P",
                        help="with --resolution auto, where the 64^3 model reads the cloud: "
                        "drop its cubes inside 32^3 cubes that the 32^3 model gives a "
                        "probability below P (default 0.2, chosen on real parts; 0: off)")


def gated_choice(choice, gate: float | None):
    """``choice`` (a ModelChoice) with --coarse-gate's value, a bad one as a one-line input
    error."""
    from ..errors import NerveInputError

    if gate is not None:
        if not 0.0 <= gate <= 1.0:
            raise NerveInputError(None, f"--coarse-gate {gate} is not in [0, 1]; give a "
                                  "probability (0 turns the gate off)")
        choice.gate = float(gate)
    return choice


def check_no_gate(args) -> None:
    """Refuse --coarse-gate where no ModelChoice runs (a resolution or --model given)."""
    from ..errors import NerveInputError

    if getattr(args, "coarse_gate", None) is not None:
        raise NerveInputError(None, "--coarse-gate works with --resolution auto only (the "
                              "32^3 model gating the 64^3 one); drop it or the resolution")
