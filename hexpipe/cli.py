"""The `hexpipe` command line: one subcommand per pipeline stage.

Every Snakemake rule calls one of these, so each stage can be run and debugged without Snakemake.
Each stage's module exposes ``add_arguments(parser)`` and ``run(args) -> int``; only the module of the
chosen subcommand is imported, so ``hexpipe design`` does not pay for importing torch or MuJoCo.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from hexpipe.startup import collector_paused

# subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "config": ("hexpipe.config", "print the effective configuration, or (--markdown) its reference"),
    "sim": ("hexpipe.sim.gait", "run the nominal CPG gait and write a trace + path figure"),
    "train": ("hexpipe.rl.train", "train one DDPG cell (observation set x replicant)"),
    "evaluate": ("hexpipe.rl.evaluate", "run a trained cell's actor on the test paths"),
    "design": ("hexpipe.doe.design", "write the fractional-factorial design and alias table"),
    "collect": ("hexpipe.doe.collect", "collect finished cells into one table"),
    "analyze": ("hexpipe.doe.analysis", "analyse the designed experiment (trim, transform, reduce, predict)"),
    "budgets": ("hexpipe.doe.budgets", "analyse the study at several training budgets from its learning curves"),
    "predict": ("hexpipe.doe.analysis", "rank all factor combinations from a published coefficient table"),
    "calibrate": (
        "hexpipe.doe.calibrate",
        "simulate whole studies to measure every test's level and interval's coverage",
    ),
    "validate": ("hexpipe.doe.validation", "rank the validation sets among the design runs"),
    "follow": ("hexpipe.rl.follow", "path following with the best agent (alternating lines, sweeping turn)"),
    "figures": ("hexpipe.report.figures", "draw the thesis figures"),
    "report": ("hexpipe.report.page", "assemble the HTML report"),
    "compare": ("hexpipe.report.compare", "compare the studies of several scenarios side by side"),
}


class CLIError(Exception):
    """A user error: printed as one line, exit status 2, nothing written."""


def build_parser(command: str | None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hexpipe", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == command:
            mod = importlib.import_module(module)
            adder = getattr(mod, f"add_{name}_arguments", None) or mod.add_arguments
            adder(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv[0] if argv and argv[0] in COMMANDS else None
    with collector_paused():  # the stage module's imports: hexpipe.startup
        parser = build_parser(command)
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        mod = importlib.import_module(COMMANDS[args.command][0])
    runner = getattr(mod, f"run_{args.command}", None) or mod.run
    try:
        return int(runner(args) or 0)
    except (CLIError, ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"hexpipe {args.command}: error: {exc}", file=sys.stderr)
        return 2
