"""The rooms of docs/architecture.md, checked: every import of every module, read with ast."""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent

# room -> (folder, prefixes of sphbench modules it may import)
ROOMS = {
    "model": ("sim/model", ("sphbench.sim.model",)),
    "drivers": ("instruments", ("sphbench.instruments", "sphbench.sim.model.quantities")),
    "twins": ("sim/twins", ("sphbench.sim.model", "sphbench.sim.twins")),
    "workflow": ("sphbench", ("sphbench",)),
}


def imports(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return {m for m in out if m.split(".")[0] in ("sphbench", "sim", "instruments")}


def modules(folder: str) -> list[pathlib.Path]:
    """The room's own modules (for sphbench/, not those behind the links sim and instruments)."""
    base = ROOT / folder
    out = []
    for p in base.rglob("*.py"):
        inner = p.relative_to(base).parts
        if folder == "sphbench" and inner[0] in ("sim", "instruments"):
            continue
        out.append(p)
    return out


@pytest.mark.parametrize("room", ROOMS)
def test_each_room_imports_only_what_it_may(room):
    folder, allowed = ROOMS[room]
    bad = []
    for path in modules(folder):
        for name in imports(path):
            if name.split(".")[0] in ("sim", "instruments"):
                bad.append(f"{path.relative_to(ROOT)}: {name} (the old top-level package)")
            elif not any(name == a or name.startswith(a + ".") for a in allowed):
                module_only = name.rsplit(".", 1)[0]
                if not any(module_only == a or module_only.startswith(a + ".") for a in allowed):
                    bad.append(f"{path.relative_to(ROOT)}: {name}")
    assert not bad, "imports across rooms:\n" + "\n".join(sorted(set(bad)))


def test_the_workflow_reaches_the_twins_only_to_start_the_simulated_bench():
    for path in modules("sphbench"):
        if path.name == "simsession.py":
            continue
        found = [n for n in imports(path) if n.startswith("sphbench.sim.twins")]
        assert not found, (str(path.relative_to(ROOT)), found)


def test_installed_namespace_is_sphbench_alone(tmp_path):
    """From another directory: sphbench.sim and sphbench.instruments import, and the generic
    names sim and instruments do not exist."""
    code = ("import importlib.util, sphbench.sim.twins.session, sphbench.instruments.keithley2460;"
            "print(importlib.util.find_spec('sim'), importlib.util.find_spec('instruments'))")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["None", "None"]
