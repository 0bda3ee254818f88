"""The command line imports only what the chosen command needs (the figures: bench/cli_startup.py).

``crane-brake-sim --help`` lists the commands from the static table in cli/main.py without
importing them; a command line builds only its command's parser. These tests check that the
table says what the commands' modules register, that every command's ``--help`` is the one the
full parser gives, and which modules a process loads (no timing: the modules it imports).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from crane_brake_sim.cli import main as M

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "matplotlib", "rclpy", "dask", "distributed", "pyarrow", "numba",
         "mcap", "yaml")


def _subparsers(parser):
    return next(a for a in parser._actions if a.dest == "command").choices


def test_the_listing_is_the_full_parsers():
    assert M.build_parser([]).format_help() == M.build_parser(None).format_help()


@pytest.mark.parametrize("name", list(M.COMMANDS))
def test_each_command_has_its_full_parser_and_help(name):
    full = _subparsers(M.build_parser(None))[name]
    lazy = _subparsers(M.build_parser([name, "--help"]))[name]
    assert lazy.format_help() == full.format_help()
    assert "--help" in lazy.format_help()
    # the others are placeholders of the same help line
    others = _subparsers(M.build_parser([name]))
    assert set(others) == set(M.COMMANDS)


def test_the_command_is_the_first_word_that_is_no_option():
    assert M.chosen_command(["--version"]) is None
    assert M.chosen_command(["-h", "sweep", "--help"]) == "sweep"
    assert M.chosen_command(["simulate", "report"]) == "simulate"
    assert M.chosen_command(["bogus", "simulate"]) is None


def _modules_after(*argv: str) -> list[str]:
    code = ("import json, sys\n"
            "from crane_brake_sim.cli.main import main\n"
            "try:\n"
            f"    rc = main({list(argv)!r})\n"
            "except SystemExit as exc:\n"
            "    rc = exc.code\n"
            "print(json.dumps([rc, sorted(sys.modules)]), file=sys.stderr)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=600)
    rc, modules = json.loads(done.stderr.strip().splitlines()[-1])
    assert rc in (0, None), done.stderr
    return modules


def _top_levels(modules):
    return {m.split(".")[0] for m in modules}


def test_help_imports_no_command_and_nothing_heavy():
    modules = _modules_after("--help")
    assert not [m for m in modules if m.startswith("crane_brake_sim.cli.")
                and m not in ("crane_brake_sim.cli.main", "crane_brake_sim.cli.common")]
    assert not _top_levels(modules) & set(HEAVY)


def test_a_commands_help_imports_that_command_only():
    modules = _modules_after("montecarlo", "--help")
    assert "crane_brake_sim.cli.montecarlo" in modules
    assert "crane_brake_sim.cli.simulate" not in modules
    assert "scipy" not in _top_levels(modules)  # scipy.stats only once a study is reported


def test_simulate_imports_no_study_plot_or_ros_code():
    modules = _modules_after("simulate", str(REPO / "config/scenarios/scenario_a.yaml"),
                             "--duration", "0.05", "-q")
    assert "crane_brake_sim.numerics.simulator" in modules  # it did run the model
    assert not _top_levels(modules) & {"matplotlib", "rclpy", "dask", "distributed", "pyarrow"}
    assert not [m for m in modules if m.startswith(("scipy.stats", "crane_brake_sim.studies."))]
