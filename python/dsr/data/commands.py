"""``dsr data demos|augment|validate|plot``."""


def register(data_subparsers) -> None:
    """Add the data subcommands to the ``dsr data`` subparser group."""
