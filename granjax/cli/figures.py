"""Placeholder until the figures subcommands land."""


def register(commands) -> None:
    pass
