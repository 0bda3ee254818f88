"""The documentation stays true to the code.

* every relative link in README.md and docs/ points to a file that exists (and to a heading
  that exists, where it names one), and every repository path the pages name exists; every
  test named by its function exists;
* every parameter the running node declares appears in docs/node.md (the names come from a
  real brake_sim_node, not from a list kept here);
* every command and option of ``crane-brake-sim`` (from its argument parser, what ``--help``
  prints) appears in that command's section of docs/cli.md;
* the generated parts of docs/configuration.md and docs/node.md match the schema
  (tools/gen_config_docs.py);
* README.md is a first screen: at most 300 lines, the two commands and the controller test in
  its first 120, the test being examples/quickstart/test_quickstart.py and the test command
  the one .ci/run runs;
* the version is the same in package.xml, setup.py, the package and CHANGELOG.rst.
"""
from __future__ import annotations

import glob
import importlib.util
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", REPO / "bench" / "README.md", *sorted((REPO / "docs").glob("*.md"))]
NODE_PAGE = REPO / "docs" / "node.md"
CLI_PAGE = REPO / "docs" / "cli.md"

FENCE = re.compile(r"^\s*(```|~~~)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
# a path into the repository: a top-level folder, or a subpackage of crane_brake_sim
_FOLDERS = (r"\.ci|crane_brake_sim|config|docs|test|bench|tools|examples|launch|resource|"
            r"model|numerics|ros|runtime|recording|sensors|studies|testing|cli")
PATH = re.compile(rf"(?<![\w./$<>~-])((?:{_FOLDERS})/[\w.*/-]*)")
FILE_SUFFIXES = (".py", ".md", ".yaml", ".json", ".sh", ".png", ".xml", ".rst", ".cfg", ".txt",
                 ".launch.py")
TEST_ID = re.compile(r"((?:test|examples)/[\w/]+\.py)::(\w+)")
TEST_NAME = re.compile(r"`(test_\w+)`")


def _outside_fences(text: str) -> list[str]:
    """The lines of a Markdown text that are not in fenced code blocks."""
    lines, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            lines.append(line)
    return lines


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"`|\*\*|\*", "", heading).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in _outside_fences(path.read_text(encoding="utf-8")):
        m = HEADING.match(line)
        if m:
            base = slug(m.group(2))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def _relative(page: Path) -> str:
    return str(page.relative_to(REPO))


@pytest.mark.parametrize("page", PAGES, ids=_relative)
def test_relative_links_point_to_files_and_headings_that_exist(page):
    missing = []
    for line in _outside_fences(page.read_text(encoding="utf-8")):
        for target in LINK.findall(line):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
                continue
            file_part, _, anchor = target.partition("#")
            dest = (page.parent / file_part).resolve() if file_part else page
            if not dest.exists():
                missing.append(f"{target}: no file {dest}")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                missing.append(f"{target}: no heading #{anchor} in {_relative(dest)}")
    assert not missing, f"{_relative(page)}:\n" + "\n".join(missing)


def _exists(path: str, page: Path) -> bool:
    for base in (REPO, REPO / "crane_brake_sim", page.parent):
        if glob.glob(str(base / path)):
            return True
    return False


def named_paths(text: str) -> set[str]:
    """The repository paths a page names (in text, code spans and code blocks)."""
    out = set()
    for m in PATH.finditer(text):
        path = m.group(1).rstrip(".,;:")
        if path.endswith("/") or path.endswith(FILE_SUFFIXES) or "*" in path.rsplit("/", 1)[-1]:
            out.add(path)
    return out


@pytest.mark.parametrize("page", PAGES, ids=_relative)
def test_every_file_a_page_names_exists(page):
    text = page.read_text(encoding="utf-8")
    paths = named_paths(text)
    assert paths, "the page names no file at all: the path pattern no longer matches"
    missing = sorted(p for p in paths if not _exists(p, page))
    assert not missing, f"{_relative(page)} names files that do not exist: {missing}"


def _test_functions() -> set[str]:
    names = set()
    for path in [*REPO.glob("test/**/*.py"), *REPO.glob("examples/**/*.py")]:
        names.update(re.findall(r"^\s*def (test_\w+)", path.read_text(encoding="utf-8"), re.M))
    return names


@pytest.mark.parametrize("page", PAGES, ids=_relative)
def test_every_test_a_page_names_exists(page):
    text = page.read_text(encoding="utf-8")
    defined = _test_functions()
    missing = []
    for path, name in TEST_ID.findall(text):
        source = (REPO / path).read_text(encoding="utf-8")
        if not re.search(rf"^\s*def {name}\b", source, re.M):
            missing.append(f"{path}::{name}")
    missing += [n for n in TEST_NAME.findall(text) if n not in defined]
    assert not missing, f"{_relative(page)} names tests that do not exist: {missing}"


def test_the_path_pattern_finds_what_it_should():
    text = ("see `crane_brake_sim/model/crane.py`, `numerics/events.py: locate_root`, "
            "config/scenarios/*.yaml and `docs/`; not share/crane_brake_sim/config/, "
            "`sensors/load_cell`, `brakes/<brake>/release` or crane_brake_sim_runs/x.mcap")
    assert named_paths(text) == {"crane_brake_sim/model/crane.py", "numerics/events.py",
                                 "config/scenarios/*.yaml", "docs/"}
    assert slug("8. Parameters: Table 1 and the values") == "8-parameters-table-1-and-the-values"
    assert slug("The `crane_sim` plugin") == "the-crane_sim-plugin"


# --------------------------------------------------------------------------- node parameters

def declared_node_parameters(tmp_path) -> list[str]:
    """Every parameter a real brake_sim_node (shipped configuration) declares."""
    from rcl_interfaces.srv import ListParameters

    from crane_brake_sim.ros import messages as M
    from crane_brake_sim.testing import CraneSim

    with CraneSim(tmp_path / "node", {"record": False}) as sim:
        request = ListParameters.Request()   # no prefixes, depth 0: every parameter
        result = sim.peer.call(ListParameters, f"{sim.peer.ns}/{M.NODE_NAME}/list_parameters",
                               request, timeout=120.0).result
    return list(result.names)


def documented(name: str, text: str) -> bool:
    if f"`{name}`" in text:
        return True
    m = re.match(r"^brakes\.[^.]+\.(\w+)$", name)
    return bool(m) and f"`brakes.<brake>.{m.group(1)}`" in text


def test_every_parameter_the_node_declares_is_in_node_md(tmp_path):
    names = declared_node_parameters(tmp_path)
    assert "motor_speed_rpm" in names and "clock_mode" in names, names
    text = NODE_PAGE.read_text(encoding="utf-8")
    missing = sorted(n for n in names if not documented(n, text))
    assert not missing, f"docs/node.md does not document these parameters: {missing}"


# --------------------------------------------------------------------------- the CLI

def cli_commands() -> dict[str, list[str]]:
    """{command: its option strings} of crane-brake-sim, as its parser (--help) has them."""
    import argparse

    from crane_brake_sim.cli.main import build_parser

    parser = build_parser()
    commands = {"": [s for a in parser._actions for s in a.option_strings
                     if s not in ("-h", "--help")]}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                commands[name] = [s for a in sub._actions for s in a.option_strings
                                  if s not in ("-h", "--help")]
    return commands


def sections(text: str, level: int = 2) -> dict[str, str]:
    """{heading: its text up to the next heading of the same or a higher level}."""
    out: dict[str, str] = {}
    current, lines, fenced = "", [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
        m = None if fenced else HEADING.match(line)
        if m and len(m.group(1)) <= level:
            out[current] = "\n".join(lines)
            current, lines = m.group(2).strip("` "), []
        else:
            lines.append(line)
    out[current] = "\n".join(lines)
    return out


def test_every_command_and_option_of_the_cli_is_in_cli_md():
    commands = cli_commands()
    assert {"simulate", "sweep", "report", "watch"} <= set(commands)
    text = CLI_PAGE.read_text(encoding="utf-8")
    parts = sections(text)
    missing = []
    for command, options in commands.items():
        if command and command not in parts:
            missing.append(f"a section '## {command}'")
            continue
        section = text if not command else parts[command]
        missing += [f"{command or 'crane-brake-sim'} {opt}" for opt in options
                    if not re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", section)]
    assert not missing, "docs/cli.md lacks: " + ", ".join(missing)


def test_the_help_lists_the_commands_the_parser_has(capsys):
    from crane_brake_sim.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    listed = set(re.findall(r"^    (\S+)", capsys.readouterr().out, re.M))
    assert set(cli_commands()) - {""} <= listed


# --------------------------------------------------------------------------- generated pages

def _generator():
    spec = importlib.util.spec_from_file_location("gen_config_docs",
                                                  REPO / "tools" / "gen_config_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_pages_match_the_schema():
    stale = [str(path.relative_to(REPO)) for path, text in _generator().generated_pages().items()
             if path.read_text(encoding="utf-8") != text]
    assert not stale, (f"{stale} differ from the schema: run "
                       ".venv/bin/python tools/gen_config_docs.py")


def test_the_key_reference_has_every_schema_key_with_a_unit_default_and_range():
    from crane_brake_sim.model.parameters import BRAKE_FIELDS, SCHEMA

    gen = _generator()
    text = (REPO / "docs" / "configuration.md").read_text(encoding="utf-8")
    rows = {m.group(1): m.group(0) for m in re.finditer(r"^\| `([^`]+)`.*$", text, re.M)}
    for key in [*SCHEMA, *(f"brakes.<brake>.{s}" for s in BRAKE_FIELDS)]:
        assert key in rows, key
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", rows[key].strip("|"))]
        assert len(cells) == 7, rows[key]
    assert gen.unit_of("drive.accel_rpm_per_s") == "rpm/s"
    assert gen.unit_of("drive.speed_loop_bandwidth_rad_s") == "rad/s"
    assert gen.unit_of("crane.drivetrain.inertia_kgm2.J2") == "kg m²"
    assert gen.unit_of("brakes.<brake>.capacity_Nm") == "N m"


# --------------------------------------------------------------------------- README

def _code_blocks(text: str) -> list[tuple[int, str]]:
    """(first line number, text) of each fenced code block."""
    blocks, current, start = [], None, 0
    for number, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            if current is None:
                current, start = [], number + 1
            else:
                blocks.append((start, "\n".join(current) + "\n"))
                current = None
        elif current is not None:
            current.append(line)
    return blocks


def test_the_readme_is_a_first_screen_with_the_commands_and_the_test_early():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) <= 300
    head = "\n".join(lines[:120])
    node_command = "bash tools/install.sh && .venv/bin/brake_sim_node"
    test_command = "bash tools/install.sh && .venv/bin/python -m pytest -q"
    assert node_command in head and test_command in head
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8")
    assert "bash tools/install.sh" in ci and ".venv/bin/python -m pytest -q" in ci
    quickstart = (REPO / "examples" / "quickstart" / "test_quickstart.py").read_text()
    blocks = [(start, block) for start, block in _code_blocks(text) if block == quickstart]
    assert blocks, "README.md's controller test is not examples/quickstart/test_quickstart.py"
    start, block = blocks[0]
    assert start + block.count("\n") <= 120
    assert "crane_sim" in block and len(block.strip().splitlines()) <= 12


def test_the_readme_simulate_example_is_a_real_command():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    m = re.search(r"\$ \.venv/bin/crane-brake-sim simulate (\S+)", text)
    assert m and (REPO / m.group(1)).is_file()


# --------------------------------------------------------------------------- versions

def test_the_version_is_the_same_everywhere_and_has_a_changelog_section():
    import crane_brake_sim

    xml = ET.parse(REPO / "package.xml").getroot().find("version").text.strip()
    setup = re.search(r'version="([^"]+)"', (REPO / "setup.py").read_text()).group(1)
    changelog = (REPO / "CHANGELOG.rst").read_text(encoding="utf-8")
    sections_ = re.findall(r"^(\d+\.\d+\.\d+) \((\d{4}-\d\d-\d\d)\)\n-+$", changelog, re.M)
    assert xml == setup == crane_brake_sim.__version__
    assert sections_ and sections_[0][0] == xml, sections_
    assert changelog.startswith("^^^") and "Changelog for package crane_brake_sim" in changelog


# --------------------------------------------------------------------------- citations in code

CITATION = re.compile(r"docs/(\w+)\.md(?:, sections? (\d+))?")


def test_citations_of_the_manual_in_the_code_point_to_pages_and_sections_that_exist():
    sources = [p for d in ("crane_brake_sim", "test", "bench", "examples", "tools")
               for p in (REPO / d).rglob("*.py")]
    cited, missing = 0, []
    for path in sources:
        for page, section in CITATION.findall(path.read_text(encoding="utf-8")):
            cited += 1
            target = REPO / "docs" / f"{page}.md"
            if not target.is_file():
                missing.append(f"{path.relative_to(REPO)}: docs/{page}.md")
            elif section and not re.search(rf"^## {section}\. ", target.read_text(), re.M):
                missing.append(f"{path.relative_to(REPO)}: docs/{page}.md, section {section}")
    assert cited >= 4, "the code cites the manual nowhere: the pattern no longer matches"
    assert not missing, missing
