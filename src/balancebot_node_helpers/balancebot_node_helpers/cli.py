"""One-line errors for every balancebot command-line tool: ``<prog>: error: <message>``, exit 2.

A bad argument or a run that cannot start is reported as ONE line on stderr and exit code 2,
never as a traceback (exit 1 stays for "ran, but the result failed", e.g. a fall).

* :class:`ArgumentParser`: ``argparse.ArgumentParser`` whose usage errors are that one line
  (``... (see <prog> --help)``) instead of the usage block plus the error.
* :func:`run_cli`: runs a CLI body; the given exception classes (the callers' core-module
  errors: ``GraphError``, ``ScenarioError``, ...) plus :class:`CliError` and ``OSError`` become
  that one line.

This package sits below every other one, so it knows none of their error classes: each CLI
passes its own.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterable
from typing import NoReturn

EXIT_USAGE = 2


class CliError(ValueError):
    """A bad command-line value or combination (the message names it)."""


def error_line(prog: str, error: BaseException | str) -> str:
    """``<prog>: error: <message>`` with the message's whitespace (newlines too) collapsed."""
    text = ' '.join(str(error).split()) or type(error).__name__
    return f'{prog}: error: {text}'


def fail(prog: str, error: BaseException | str) -> int:
    """Print the error as :func:`error_line` on stderr and return :data:`EXIT_USAGE`."""
    print(error_line(prog, error), file=sys.stderr, flush=True)
    return EXIT_USAGE


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr and exit code 2 (no usage block)."""

    def error(self, message: str) -> NoReturn:
        """Report a usage error in one line and exit 2."""
        self.exit(EXIT_USAGE, error_line(self.prog, f'{message} (see {self.prog} --help)') + '\n')


def run_cli(prog: str, body: Callable[[], int],
            errors: Iterable[type[BaseException]] = ()) -> int:
    """Return ``body()``; the expected errors become one line on stderr and exit code 2.

    ``errors`` are the exception classes of the core modules the CLI drives; :class:`CliError`,
    ``OSError`` (a missing file or port) and ``ModuleNotFoundError`` (an optional dependency)
    are always included. Any other exception is a bug and keeps its traceback.
    """
    expected = (CliError, OSError, *errors)
    try:
        return body()
    except ModuleNotFoundError as exc:
        return fail(prog, f'a required module is not available: {exc}')
    except expected as exc:
        return fail(prog, exc)
