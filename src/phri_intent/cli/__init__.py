"""The ``phri-intent`` command: a thin argparse front end over the library.

Every command parses its arguments, builds configs, calls the library and prints where it
wrote what. Errors of the user's making (bad names, bad files) are printed as one line and
exit with status 2; nothing half-written is left behind.

Layout: :mod:`~phri_intent.cli.parser` builds the parser from the command groups
(:mod:`~phri_intent.cli.data`: simulate, inspect, subjects; :mod:`~phri_intent.cli.train`;
:mod:`~phri_intent.cli.finetune`; :mod:`~phri_intent.cli.tune`;
:mod:`~phri_intent.cli.evaluate`: evaluate, predict, memory;
:mod:`~phri_intent.cli.experiment`: sim-base, iterate, reproduce;
:mod:`~phri_intent.cli.runtime`: export, serve, ros), and :mod:`~phri_intent.cli.common`
holds what they share. The handlers import the library inside their bodies on purpose
(lazy imports, not to dodge a cycle): ``import phri_intent.cli`` stays light and each
command loads only the modules it uses.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from phri_intent.cli.common import CLIError, flag_message
from phri_intent.cli.parser import build_parser

__all__ = ["CLIError", "build_parser", "main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``phri-intent`` console script."""
    parser = build_parser()
    try:
        a = parser.parse_args(argv)
    except SystemExit as e:  # argparse printed the usage error (2) or the help (0)
        return e.code if isinstance(e.code, int) else 2
    try:
        a.func(a)
    except CLIError as e:
        print(f"phri-intent {a.command}: error: {e}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, KeyError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"phri-intent {a.command}: error: {flag_message(str(msg), a)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"phri-intent {a.command}: interrupted", file=sys.stderr)
        return 130
    return 0
