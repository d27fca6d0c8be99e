"""The `coghp` command: one subcommand per job, each defined next to the code it runs."""
from __future__ import annotations

import argparse
import importlib
import shlex
import signal
import sys

from coghp_core import __version__
from coghp_core.env_names import env_name_problem, suggest_env_name
from coghp_core.errors import CoGHPError, ConfigError
from coghp_core.parent_death import stop_with_parent

# subcommand -> module that defines `add_arguments(parser)` and `run(args) -> int`.
class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Show defaults (once: not where the help already names one, nor None/False/[]) and keep the
    modules' docstrings as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        # A flag's default (store_true/false) is the state without the flag: "(default: True)" after
        # --no-tensorboard would read as if it were on.
        if "(default" in text or d is None or d is False or d is argparse.SUPPRESS or d == [] or action.nargs == 0:
            return text
        return super()._get_help_string(action)


SUBCOMMANDS = {
    "datagen": ("coghp_core.data.generate", "generate OGBench datasets offline with OGBench's own oracles"),
    "expert": ("coghp_core.expert.train_expert", "train or evaluate a locomotion expert (online SAC) for antmaze data"),
    "train": ("coghp_core.train", "train an agent on an OGBench dataset"),
    "eval": ("coghp_core.evaluate", "evaluate a run or checkpoint with OGBench's protocol"),
    "plot": ("coghp_core.plots", "draw learning curves and maze rollouts with subgoal chains to PNG"),
    "export": ("coghp_core.export", "export a trained run as a self-contained policy for the ROS node"),
    "bench": ("coghp_core.bench", "run a benchmark suite (env x agent x preset x seed) and write the paper's tables"),
    "demo": ("coghp_ros.demo", "run sim_node and policy_node as a closed ROS 2 loop and record it for Rerun"),
    "quickstart": ("coghp_core.quickstart", "the method in minutes: small dataset, brief training, evaluation, "
                   "rollouts with their subgoal chains, export"),
}


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """Only the selected subcommand's module is imported (keeps `coghp --help` fast and torch-free)."""
    parser = argparse.ArgumentParser(
        prog="coghp",
        description="CoGHP (Chain-of-Goals Hierarchical Policy): offline goal-conditioned RL on OGBench "
        "data, from dataset generation to a ROS 2 controller.",
    )
    parser.add_argument("--version", action="version", version=f"coghp {__version__}")
    parser.add_argument("--debug", action="store_true", help="show Python tracebacks instead of one-line errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text,
                           formatter_class=_Formatter)
        if name == selected:
            module = importlib.import_module(module_name)
            p.description = (module.__doc__ or help_text).strip()
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    return parser


def check_env_arguments(args: argparse.Namespace, argv: list[str]) -> None:
    """Every --env of every subcommand, checked once before the command runs (and before it can suggest
    a command built on a misspelt name): a one-line ConfigError with the corrected command line."""
    for dest in ("env_name", "env"):
        name = getattr(args, dest, None)
        problem = env_name_problem(name) if isinstance(name, str) else None
        if problem:
            best = suggest_env_name(name)
            fixed = [best if a == name else a.replace(f"={name}", f"={best}") for a in argv] if best else None
            raise ConfigError(problem + (f" Run: {shlex.join(['coghp', *fixed])}" if fixed else ""))


def main(argv: list[str] | None = None) -> int:
    stop_with_parent()  # a bench cell's process ends with its bench, before the seconds of importing torch
    argv = sys.argv[1:] if argv is None else argv
    selected = next((a for a in argv if a in SUBCOMMANDS), None)
    try:  # building the parser imports the command's module (torch): seconds in which Ctrl-C may come
        parser = build_parser(selected)
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("coghp: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        check_env_arguments(args, argv)
        return int(args._run(args) or 0)
    except KeyboardInterrupt as exc:  # Ctrl-C, or a signal after the command saved its state
        print("coghp: interrupted", file=sys.stderr)
        return 128 + getattr(exc, "signum", signal.SIGINT)
    except CoGHPError as exc:
        if args.debug:
            raise
        print(f"coghp {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # full disk, read-only file system, a file where a folder should be, ...
        if args.debug:
            raise
        where = f" {exc.filename}" if exc.filename else ""
        print(f"coghp {args.command}: error: cannot use{where}: {exc.strerror or exc}; free space, fix the "
              "permissions or choose another path (--debug shows the traceback)", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
