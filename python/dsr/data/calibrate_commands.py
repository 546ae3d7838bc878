"""``dsr data calibrate`` and ``dsr data convert-recording``."""


def register(data_subparsers) -> None:
    """Add the calibration subcommands to the ``dsr data`` subparser group."""
