"""The command line's help: every default it states is the default the parser applies, and no
option is matched by an abbreviation."""

import argparse
import re

import pytest

from valuewalk.cli import build_parser, main


def _commands(parser, path=()):
    """``(path, parser)`` of every command and subcommand."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _commands(child, (*path, name))


def _shown(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


COMMANDS = list(_commands(build_parser()))


@pytest.mark.parametrize("path, parser", COMMANDS, ids=[" ".join(p) or "valuewalk"
                                                        for p, _ in COMMANDS])
def test_every_stated_default_is_the_applied_one(path, parser):
    """The defaults come from the configs (and a command's own overrides of them): a help line
    that states a number must state the one parsing an empty command line gives."""
    for action in parser._actions:
        if (not action.help or action.help == argparse.SUPPRESS or not action.option_strings
                or isinstance(action, argparse._HelpAction)):
            continue
        stated = re.search(r"\(default: ([^)]*)\)\s*$", action.help)
        if isinstance(action, argparse._StoreTrueAction | argparse._StoreFalseAction):
            assert stated is None, (path, action.dest)
            continue
        if stated is None:
            # no default to state: required, or None, which the help or its group explains,
            # or said in the prose ("auto (default): ...")
            assert (action.required or action.default is None
                    or f"{_shown(action.default)} (default)" in action.help), (
                path, action.option_strings)
            continue
        if action.default is None:  # the help says in words what None means
            assert not re.fullmatch(r"[-+.\deE]+", stated.group(1)), (path, action.dest)
        else:
            assert stated.group(1) == _shown(action.default), (path, action.option_strings)


@pytest.mark.parametrize("path, parser", COMMANDS, ids=[" ".join(p) or "valuewalk"
                                                        for p, _ in COMMANDS])
def test_every_help_renders(path, parser):
    """``--help`` of every command formats (a ``%`` in a config's help text once broke
    ``control run --help`` with a traceback)."""
    text = parser.format_help()
    assert "usage:" in text and "%%" not in text


def test_the_navigation_help_states_the_navigation_defaults(capsys):
    """The defaults navigation overrides (target ESS, budget) are the ones its help shows."""
    from valuewalk.experiments.navigation import NAVIGATION_CHAINS

    with pytest.raises(SystemExit):
        main(["navigation", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default: {NAVIGATION_CHAINS.target_ess:g})" in text
    assert f"at the budget it stops with what it has (default: {NAVIGATION_CHAINS.max_minutes:g})" \
        in text


def test_an_abbreviated_option_is_refused(capsys):
    code = None
    with pytest.raises(SystemExit) as raised:
        main(["gridworld", "--size", "2", "--sample", "10", "--out", "unused"])
    code = raised.value.code
    err = capsys.readouterr().err
    assert code == 2 and "unrecognized arguments: --sample 10" in err
    assert len(err.strip().splitlines()) == 1
