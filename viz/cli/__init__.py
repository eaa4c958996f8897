"""The `memoguard` command line, one module per command group (see app.py for how they assemble);
`main` is the console script's entry point."""

from memoguard.viz.cli.app import ERROR_LINE_CHARS, build_parser, main

__all__ = ["ERROR_LINE_CHARS", "build_parser", "main"]
