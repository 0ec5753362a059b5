"""The ``valuewalk`` command line.

``valuewalk sample``    posterior over rewards of an MDP file given a demonstrations file
                        (``--method``: the registry in :mod:`valuewalk.tabular.methods`).
``valuewalk gridworld`` the paper's gridworld: files, posterior and figures in one directory
                        (``--compare``: the baselines, Figure 1 complete and the KS table).
``valuewalk demos generate`` scripted-expert demonstrations for gymnasium environments.
``valuewalk control run|sweep`` continuous-state imitation: ValueWalk, AVRIL, BC.

Each command parses its options into configuration dataclasses and makes one library call.
Bad input exits with status 2 and one line naming the problem (no traceback, no output file);
valuewalk's warnings print as one line each, and dependencies' warnings not at all.
"""

import os

# The CLI entry owns the process: measured on 2-core machines, multithreaded OpenBLAS stalled
# JAX's dense linear algebra 30x under load. Set before NumPy loads OpenBLAS; a user's own
# setting wins. (The library never sets it.)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402

__all__ = ["OneLineParser", "build_parser", "main", "run"]


class OneLineParser(argparse.ArgumentParser):
    """argparse, with usage errors as one line (``valuewalk: error: ...``) and status 2, and
    no abbreviated options (``--sample 10`` is an error, not ``--samples 10``). Subcommands'
    parsers are of this class too (argparse makes them of the parent's class)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message):  # noqa: D102
        self.exit(2, f"valuewalk: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from valuewalk.cli import active, continuous, tabular

    parser = OneLineParser(
        prog="valuewalk",
        description="Bayesian inverse reinforcement learning by MCMC in value space.",
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    tabular.add_commands(commands)
    continuous.add_commands(commands)
    active.add_commands(commands)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """A warning as one line of its own: through tqdm, which clears a progress bar being
    drawn, prints the line and draws the bar again below it."""
    from tqdm import tqdm

    tqdm.write(f"valuewalk: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    from valuewalk.core.errors import InputError, ValueWalkWarning

    with warnings.catch_warnings():
        # Dependencies' warnings (ArviZ's refactor notice, deprecations) are not the user's
        # business on the command line; valuewalk's own are, as one line each.
        warnings.simplefilter("ignore")
        warnings.simplefilter("always", ValueWalkWarning)
        warnings.showwarning = _one_line_warning
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.version:
            from valuewalk import __version__

            print(f"valuewalk {__version__}")
            return 0
        if args.command is None:
            parser.print_help()
            return 2
        import arviz

        from valuewalk.core.precision import enable_x64

        # ArviZ logs through its own Logger object (not registered with logging.getLogger),
        # e.g. "Shape validation failed" for the R-hat of one chain, which the summary shows.
        getattr(arviz, "_log", logging.getLogger("arviz")).setLevel(logging.ERROR)
        enable_x64()
        try:
            args.handler(args)
        except InputError as error:
            from valuewalk.cli.options import for_command_line

            flags = getattr(args, "field_flags", None) or {}
            print(f"valuewalk: error: {for_command_line(str(error), error.field, flags)}",
                  file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("valuewalk: interrupted; rerun the same command to resume from the checkpoint",
                  file=sys.stderr)
            return 130
    return 0


def run() -> int:
    """The ``valuewalk`` command: one JAX CPU device per usable core, so that the driver can
    split chains over them (:mod:`valuewalk.core.devices`; a device count in the user's
    ``XLA_FLAGS`` wins), then :func:`main`. Set before JAX starts; ``main`` alone (as the
    tests call it) leaves the process's devices as they are."""
    from valuewalk.core.devices import set_host_device_count, usable_cores

    set_host_device_count(usable_cores())
    return main()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(run())
