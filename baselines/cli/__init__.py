"""The ``ffire`` command: thin subcommands over library functions.

Each subcommand lives in its own module of this package, which provides
``add_arguments(parser)`` and ``main(args) -> int``; a module is imported only when its
command runs (or ``ffire --help`` lists them all).
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "show": ("baselines.cli.show", "run one short scripted episode, print it and save it as a GIF"),
    "baseline": ("baselines.cli.baseline", "evaluate the clockwise scripted agent or the team heuristic"),
    "demos": ("baselines.cli.demos", "generate demonstration episodes to a .npz file"),
    "train": ("baselines.cli.train", "train one of the four value-based learners over several seeds"),
    "evaluate": ("baselines.cli.evaluate", "evaluate the greedy policy of a training checkpoint"),
    "reproduce": ("baselines.cli.reproduce", "run the paper's experiment grid (resumable)"),
    "benchmark": ("baselines.cli.benchmark", "run the multi-bulldozer benchmark (resumable)"),
    "report": ("baselines.cli.report", "the report of a reproduce folder (beside the paper's) "
               "or, with --suite multi, of a benchmark folder"),
    "plot": ("baselines.cli.plot", "the learning curve of an `ffire train` folder as a PNG"),
    "early": ("baselines.cli.early", "early learning beside the authors' logged runs"),
    "authors": ("baselines.cli.authors", "the authors' logged runs as compact results for the report"),
}


# what the `baselines` extra installs: without it the commands cannot run
EXTRA_MODULES = ("torch", "scipy", "matplotlib", "PIL", "tqdm")


class MissingExtra(Exception):
    pass


def _command(module_name: str):
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name in EXTRA_MODULES:
            raise MissingExtra(f"ffire needs {e.name}, which the 'baselines' extra installs: "
                               f"pip install 'ffire_marl[baselines]'") from None
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ffire", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        # argument definitions live with the command; import lazily
        _command(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        # only the module of the command that runs is imported
        if argv and argv[0] in COMMANDS:
            module_name, help_text = COMMANDS[argv[0]]
            module = _command(module_name)
            parser = argparse.ArgumentParser(prog=f"ffire {argv[0]}", description=help_text)
            module.add_arguments(parser)
            args = parser.parse_args(argv[1:])
            return int(module.main(args) or 0)
        args = build_parser().parse_args(argv)
        return int(_command(args._module).main(args) or 0)
    except MissingExtra as e:
        print(f"ffire: error: {e}", file=sys.stderr)
        return 2
