"""Subcommands of the `dronelight` CLI that belong to the reader. Each module has `register(subparsers)`."""
