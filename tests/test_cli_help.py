"""The `coghp` command as a newcomer meets it: --version, --help for every option, LICENSE and CITATION.cff."""
from __future__ import annotations

import argparse
import importlib.metadata
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from coghp_core import __version__, cli

REPO = Path(__file__).resolve().parents[1]


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _leaf_parsers() -> dict[str, argparse.ArgumentParser]:
    """Every subcommand's parser (and `expert train` / `expert eval`), arguments loaded."""
    out = {}
    for name in cli.SUBCOMMANDS:
        p = _subparsers(cli.build_parser(name))[name]
        nested = _subparsers(p)
        out.update({f"{name} {k}": v for k, v in nested.items()} if nested else {name: p})
    return out


def test_version_is_the_installed_package_version():
    proc = subprocess.run([sys.executable, "-m", "coghp_core.cli", "--version"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"coghp {__version__}"
    assert __version__ == importlib.metadata.version("coghp_ros")
    assert ET.parse(REPO / "package.xml").getroot().findtext("version") == __version__


@pytest.mark.parametrize("command", sorted(_leaf_parsers()))
def test_every_option_has_help_and_prints_its_default_once(command):
    parser = _leaf_parsers()[command]
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        assert action.help, f"coghp {command} {'/'.join(action.option_strings) or action.dest} has no help"
    text = parser.format_help()
    assert "(default: None)" not in text and "(default: False)" not in text and "(default: [])" not in text
    # One option's help is the text between its flag and the next flag: at most one "default".
    for block in re.split(r"\n  (?=-)", text):
        assert block.count("(default") <= 1, block


def test_help_prints_real_defaults():
    text = _leaf_parsers()["train"].format_help()
    assert re.search(r"--log-every.*?\(default:\s+100\)", text, re.S)
    assert re.search(r"--threads THREADS.*?\(default:\s+0\)", text, re.S)  # a 0 default is still shown


def test_agent_help_lists_every_agent_and_rejects_others():
    from coghp_core.agents import AGENTS

    parser = _leaf_parsers()["train"]
    agent = next(a for a in parser._actions if a.dest == "agent")
    assert all(name in agent.help for name in AGENTS) and list(agent.choices) == list(AGENTS)
    proc = subprocess.run([sys.executable, "-m", "coghp_core.cli", "train", "--agent", "dqn", "--env", "x"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "invalid choice: 'dqn'" in proc.stderr and "Traceback" not in proc.stderr


def test_license_and_citation_match_the_package_and_the_paper():
    setup_py = (REPO / "setup.py").read_text()
    assert 'license="MIT"' in setup_py
    assert (REPO / "LICENSE").read_text().startswith("MIT License\n")
    cff = yaml.safe_load((REPO / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT" and cff["version"] == __version__
    paper = (REPO.parent / "shared" / "paper" / "coghp-paper.tex")
    cited = cff["preferred-citation"]
    assert cited["title"] == "Chain-of-Goals Hierarchical Policy for Long-Horizon Offline Goal-Conditioned RL"
    names = [f"{a['given-names']} {a['family-names']}" for a in cited["authors"]]
    assert names == ["Jinwoo Choi", "Sang-Hyun Lee", "Seung-Woo Seo"]
    if paper.exists():  # the paper sits beside the repository on the project machine
        tex = paper.read_text()
        assert all(f"\\icmlauthor{{{n}}}" in tex for n in names)
        assert cited["title"].replace("for Long", "for\\\\Long") in tex


@pytest.mark.parametrize("command", ["eval", "plot", "quickstart"])
def test_commands_that_run_the_model_share_one_thread_policy(command):
    from coghp_core.threads import THREADS_HELP

    threads = next(a for a in _leaf_parsers()[command]._actions if a.dest == "threads")
    assert threads.default == 0 and threads.help == THREADS_HELP


def test_flags_do_not_print_the_state_they_turn_off():
    text = _leaf_parsers()["train"].format_help()
    block = text.split("\n  --no-tensorboard ", 1)[1].split("\n  -", 1)[0]
    assert "write no TensorBoard event files" in block and "(default" not in block


def test_ctrl_c_while_the_command_module_imports_exits_130_without_a_traceback(monkeypatch, capsys):
    """`coghp train` spends its first seconds importing torch, before the command runs: Ctrl-C there too."""
    def interrupted(selected=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["train", "--env", "pointmaze-medium-navigate-v0"]) == 130
    assert capsys.readouterr().err.strip() == "coghp: interrupted"
