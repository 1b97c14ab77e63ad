"""Placeholder until the simulate subcommands land."""


def register(commands) -> None:
    pass
