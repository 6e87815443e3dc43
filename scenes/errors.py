"""The error taxonomy of every rastray command, and the one error type of scene input.

Every command (``rastray.harness.cli.main``) turns these into one line on stderr and an exit
status, so a subcommand raises them and never prints a traceback for bad input:

==================  ====  ==================================================================
error               exit  meaning
==================  ====  ==================================================================
``InputError``      2     the user's input is wrong: a scene or suite file, a flag, a --set
``SceneError``      2     an ``InputError`` of scene input; it names the file and the field
``UnusableData``    3     data rastray wrote or reads is unusable: a corrupt run directory,
                          an unreadable results table or frame
==================  ====  ==================================================================

They live in ``scenes`` because it is the lowest layer: every other layer may raise them.
"""
from __future__ import annotations

EXIT_INPUT = 2
EXIT_UNUSABLE = 3


class RastrayError(Exception):
    """Base of the taxonomy; ``exit_code`` is what a command exits with."""

    exit_code = EXIT_INPUT


class InputError(RastrayError, ValueError):
    """Bad user input (exit 2). The message names the file or flag and the field."""

    exit_code = EXIT_INPUT


class UnusableData(RastrayError):
    """Data that cannot be used as it is (exit 3): a corrupt run directory, results or frames."""

    exit_code = EXIT_UNUSABLE


class SceneError(InputError):
    """Bad scene input. ``source`` is the file (or generator) and ``field`` the key at fault."""

    def __init__(self, message: str, *, source: str = "", field: str = ""):
        self.source = source
        self.field = field
        self.message = message  # without the "source: [field]" prefix
        where = " ".join(p for p in (source and f"{source}:", field and f"[{field}]") if p)
        super().__init__(f"{where} {message}".strip())
