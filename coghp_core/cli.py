"""The `coghp` command: one subcommand per job, each defined next to the code it runs."""
from __future__ import annotations

import argparse
import importlib
import sys

from coghp_core.errors import CoGHPError

# subcommand -> module that defines `add_arguments(parser)` and `run(args) -> int`.
SUBCOMMANDS = {
    "datagen": ("coghp_core.data.generate", "generate OGBench datasets offline with OGBench's own oracles"),
    "train": ("coghp_core.train", "train an agent on an OGBench dataset"),
    "eval": ("coghp_core.evaluate", "evaluate a run or checkpoint with OGBench's protocol"),
    "plot": ("coghp_core.plots", "draw learning curves and maze rollouts with subgoal chains to PNG"),
    "export": ("coghp_core.export", "export a trained run as a self-contained policy for the ROS node"),
    "quickstart": ("coghp_core.quickstart", "generate a small dataset, train briefly, evaluate and export"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coghp",
        description="CoGHP (Chain-of-Goals Hierarchical Policy): offline goal-conditioned RL on OGBench "
        "data, from dataset generation to a ROS 2 controller.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=help_text, description=(module.__doc__ or help_text).strip(),
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("coghp: interrupted", file=sys.stderr)
        return 130
    except CoGHPError as exc:
        print(f"coghp {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
