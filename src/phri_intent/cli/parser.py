"""The argument parser: the top-level ``phri-intent`` and each command group's subcommands.

Each group module registers its own subcommands (flags, defaults, help and handler); this
module only fixes their order, which is the order ``phri-intent --help`` lists them in,
and gives every command the one help formatter (:class:`~phri_intent.cli.common.HelpFormatter`:
each flag's default after its text).
"""

from __future__ import annotations

import argparse

from phri_intent.cli.common import HelpFormatter
from phri_intent.cli.data import add_inspect_parser, add_simulate_parser, add_subjects_parser
from phri_intent.cli.evaluate import add_evaluate_parsers, add_memory_parser
from phri_intent.cli.experiment import (
    add_iterate_parser,
    add_reproduce_parser,
    add_sim_base_parser,
)
from phri_intent.cli.finetune import add_finetune_parser
from phri_intent.cli.runtime import add_ros_parser, add_runtime_parsers
from phri_intent.cli.train import add_train_parser
from phri_intent.cli.tune import add_tune_parser


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = argparse.ArgumentParser(
        prog="phri-intent",
        description="Human motion-intention prediction and assistive game-theoretic control "
        "for physical human-robot interaction.",
        formatter_class=HelpFormatter,
    )
    sub = p.add_subparsers(dest="command", required=True)
    add_simulate_parser(sub)
    add_train_parser(sub)
    add_evaluate_parsers(sub)
    add_memory_parser(sub)
    add_sim_base_parser(sub)
    add_finetune_parser(sub)
    add_iterate_parser(sub)
    add_reproduce_parser(sub)
    add_inspect_parser(sub)
    add_subjects_parser(sub)
    add_tune_parser(sub)
    add_runtime_parsers(sub)
    add_ros_parser(sub)
    for command in sub.choices.values():  # one formatter for every group's --help
        command.formatter_class = HelpFormatter
        for action in command._actions:  # a flag without text still shows its default
            if action.option_strings and not action.help and action.default is not None:
                if not isinstance(action.default, bool) and action.default != argparse.SUPPRESS:
                    action.help = "(default: %(default)s)"
    return p
