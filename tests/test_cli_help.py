"""Every command explains itself: a description, at least one example, and help (with the default where there is
one) for every option, in both tools and the transfer script."""

from __future__ import annotations

import argparse

import pytest


def _parsers():
    from r4dyn.cli import build_parser as r4dyn_parser
    from r4dyn.transfer.eval_kitti import build_parser as transfer_parser
    from simradar.cli.main import build_parser as simradar_parser

    for name, top in (("simradar", simradar_parser()), ("r4dyn", r4dyn_parser())):
        yield name, top
        for action in top._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub, parser in action.choices.items():
                    yield f"{name} {sub}", parser
    yield "transfer/eval_kitti.py", transfer_parser()


@pytest.mark.parametrize("name, parser", list(_parsers()), ids=lambda x: x if isinstance(x, str) else "")
def test_help_has_description_examples_and_option_help(name, parser):
    assert parser.description and len(parser.description) > 20, name
    assert parser.epilog and "example" in parser.epilog, f"{name}: no example"
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
            continue
        assert action.help and action.help.strip(), f"{name} {action.option_strings or action.dest}: no help"
    fmt = parser._get_formatter()
    for action in parser._actions:  # a default worth showing is shown
        if action.option_strings and action.default not in (None, False, argparse.SUPPRESS, [], ()) \
                and not isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            assert "default" in fmt._get_help_string(action), f"{name} {action.option_strings}: default not shown"
