"""The docs are for a new user: every command and option they show exists, every file they
name is in the repository, and the notebook example of docs/api.md runs."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from sphbench.cli import app

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "data_samples" / "README.md"]


def commands() -> set[str]:
    import typer.main

    click_app = typer.main.get_command(app)
    names = set(click_app.commands)
    names |= {f"sim {n}" for n in click_app.commands["sim"].commands}
    return names


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_command_a_doc_names_exists(doc):
    known = commands()
    text = doc.read_text()
    named = set(re.findall(r"`sphbench ([a-z][a-z-]*(?: serve)?)", text))
    # in code blocks: a line that starts with the command
    for block in re.findall(r"```(?:sh|bash|console)?\n(.*?)```", text, flags=re.S):
        named |= set(re.findall(r"^\s*(?:\$ )?sphbench ([a-z][a-z-]*)", block, flags=re.M))
    unknown = {n for n in named if n not in known and n.split()[0] not in known}
    assert not unknown, f"{doc.name} names commands that do not exist: {sorted(unknown)}"


PATH = re.compile(r"(?<![\w/.-])((?:sim|instruments|sphbench|tests|docs|benchmarks|firmware|"
                  r"data_samples)/[\w./-]*\w)")


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_file_a_doc_names_is_in_the_repository(doc):
    missing = []
    for m in PATH.findall(doc.read_text()):
        path = m.rstrip(".")
        if any(c in path for c in "*{<"):
            continue
        if not (ROOT / path).exists() and not path.startswith(("firmware/build-", "firmware/harness/sphbench-avr")):
            missing.append(path)
    assert not missing, f"{doc.name} names files that do not exist: {sorted(set(missing))}"


def test_the_notebook_example_of_docs_api_runs(tmp_path):
    text = (ROOT / "docs" / "api.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, flags=re.S).group(1)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "complete" in r.stdout


def test_the_exit_statuses_documented_are_the_codes():
    from sphbench.ground import errors

    text = (ROOT / "docs" / "api.md").read_text()
    for name in ("EXIT_OK", "EXIT_INTERNAL", "EXIT_USAGE", "EXIT_DATA", "EXIT_INSTRUMENT",
                 "EXIT_INTERRUPTED"):
        assert f"| {getattr(errors, name)} |" in text, name


def _defined_names() -> set[str]:
    """Every module, class, function and module-level name of sphbench, sim and instruments."""
    import ast

    names = set()
    for folder in ("sphbench", "sim", "instruments"):
        for path in (ROOT / folder).rglob("*.py*"):
            if path.suffix not in (".py", ".pyx"):
                continue
            names.add(path.stem)
            text = path.read_text()
            if path.suffix == ".pyx":
                names |= set(re.findall(r"^(?:cdef\s+\w+\s+|cpdef\s+|def\s+|class\s+)(\w+)", text, re.M))
                continue
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                    names.add(node.name)
                elif isinstance(node, ast.Assign):
                    names |= {t.id for t in node.targets if isinstance(t, ast.Name)}
                    names |= {t.attr for t in node.targets if isinstance(t, ast.Attribute)}
    return names


def test_the_architecture_page_names_only_what_exists():
    """docs/architecture.md's picture stays true: every path it names exists, and every
    code name in backticks (a module, class, function, constant or attribute) is defined."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    defined = _defined_names()
    missing = []
    for token in re.findall(r"`([^`]+)`", text):
        if "/" in token:
            if not (ROOT / token.split(" ")[0].rstrip("/")).exists():
                missing.append(token)
        elif re.fullmatch(r"[\w.-]+\.(?:py|pyx|toml|md|c|ino)", token):
            # a bare file name in a room's row: a file of that room's folder (any folder)
            if not any(p for p in ROOT.rglob(token) if ".venv" not in p.parts):
                missing.append(token)
        elif re.fullmatch(r"[A-Za-z_][\w.]*", token) and not token.startswith("sphbench"):
            parts = [p for p in token.split(".") if p not in ("py", "pyx")]
            if not all(p in defined for p in parts):
                missing.append(token)
        elif token.startswith("sphbench."):
            import importlib

            try:
                importlib.import_module(token)
            except ImportError:
                missing.append(token)
    assert not missing, f"docs/architecture.md names what does not exist: {missing}"
