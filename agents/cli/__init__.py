"""The ``stepstone`` command (entry point :func:`main`)."""

from agents.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
