"""Command-line options checked by the parameter declarations, with one-line errors.

A command's option that sets a declared parameter (``flexhinge-experiment --periods`` sets the
identification's ``n_periods``) is checked by that one declaration (`ParamSpec`), so the option
and the parameter accept the same values and say the same range.  `OneLineParser` reports a bad
command line in one line (``prog: argument --periods: must be in [1, 10000], got 0``) instead of
argparse's usage block.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from flexhinge_runtime.params import ParameterError, ParamSpec

__all__ = ["OneLineParser", "number", "print_error", "spec_type"]


class OneLineParser(argparse.ArgumentParser):
    """An `argparse.ArgumentParser` whose errors are one line: ``prog: message`` (exit 2)."""

    def error(self, message: str) -> NoReturn:
        """Print ``prog: message`` with a pointer to ``--help``, exit with status 2."""
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def spec_type(spec: ParamSpec) -> Callable[[str], Any]:
    """An argparse ``type=`` that converts and checks a value with ``spec``.

    The error names the allowed range (the option's name is added by argparse).
    """

    def parse(text: str) -> Any:
        try:
            return spec.check(text)
        except ParameterError as err:
            reason = err.reason
            if reason.startswith(spec.name + " "):
                reason = reason[len(spec.name) + 1 :]
            raise argparse.ArgumentTypeError(reason) from None

    parse.__name__ = spec.name  # argparse names the type in some messages
    return parse


def number(name: str, default: float, **bounds: Any) -> Callable[[str], Any]:
    """`spec_type` of an ad hoc numeric declaration, for an option that sets no parameter.

    ``default`` is the option's default (its type, int or float, is the option's type);
    ``bounds`` are `ParamSpec`'s ``low``, ``high``, ``low_open``, ``high_open``.
    """
    return spec_type(ParamSpec(name, type(default), default, "", name, **bounds))


def print_error(prog: str, err: Exception) -> int:
    """Print ``prog: err`` on stderr and return the usage-error status 2."""
    print(f"{prog}: {err}", file=sys.stderr)
    return 2
