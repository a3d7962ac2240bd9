"""The rooms of docs/architecture.md, checked: every import of every module, read with ast,
relative imports resolved against the module's own package."""

import ast
import importlib.util
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent

# the folder each installed package comes from (pyproject's package-dir)
PACKAGES = {"sphbench": "sphbench", "sphbench.sim": "sim", "sphbench.instruments": "instruments"}

# room -> (folder, prefixes of sphbench modules it may import)
ROOMS = {
    "model": ("sim/model", ("sphbench.sim.model",)),
    "drivers": ("instruments", ("sphbench.instruments", "sphbench.sim.model.quantities")),
    "twins": ("sim/twins", ("sphbench.sim.model", "sphbench.sim.twins")),
    "workflow": ("sphbench", ("sphbench",)),
}


def module_name(path: pathlib.Path) -> str:
    """The dotted name ``path`` is installed as (``sim/twins/bench.py`` -> ``sphbench.sim.twins.bench``)."""
    rel = path.relative_to(ROOT)
    for pkg, folder in sorted(PACKAGES.items(), key=lambda kv: -len(kv[1])):
        if rel.parts[0] == folder:
            parts = [pkg, *rel.parts[1:]]
            parts[-1] = parts[-1].removesuffix(".py")
            if parts[-1] == "__init__":
                parts.pop()
            return ".".join(parts)
    raise ValueError(path)


def absolute(node: ast.ImportFrom, name: str, is_package: bool) -> str:
    """The absolute module named by ``from ... import`` in module ``name``."""
    if node.level == 0:
        return node.module or ""
    base = name.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    name = module_name(path)
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            mod = absolute(node, name, path.name == "__init__.py")
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return {m for m in out if m.split(".")[0] in ("sphbench", "sim", "instruments")}


def modules(folder: str) -> list[pathlib.Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def test_relative_imports_are_resolved():
    """The reader sees ``from ..model import x`` in sim/twins/bench.py as sphbench.sim.model."""
    node = ast.parse("from ..model import dynamics").body[0]
    assert absolute(node, "sphbench.sim.twins.bench", False) == "sphbench.sim.model"
    node = ast.parse("from . import engine").body[0]
    assert absolute(node, "sphbench.acquisition", True) == "sphbench.acquisition"


@pytest.mark.parametrize("room", ROOMS)
def test_each_room_imports_only_what_it_may(room):
    folder, allowed = ROOMS[room]
    bad = []
    for path in modules(folder):
        for name in imports(path):
            if name.split(".")[0] in ("sim", "instruments"):
                bad.append(f"{path.relative_to(ROOT)}: {name} (no such top-level package)")
            elif not any(name == a or name.startswith(a + ".") for a in allowed):
                module_only = name.rsplit(".", 1)[0]
                if not any(module_only == a or module_only.startswith(a + ".") for a in allowed):
                    bad.append(f"{path.relative_to(ROOT)}: {name}")
    assert not bad, "imports across rooms:\n" + "\n".join(sorted(set(bad)))


def test_the_workflow_reaches_the_twins_only_to_start_the_simulated_bench():
    for path in modules("sphbench"):
        if path.name in ("simsession.py", "simfaults.py"):
            continue
        found = [n for n in imports(path) if n.startswith("sphbench.sim.twins")]
        assert not found, (str(path.relative_to(ROOT)), found)


def test_no_links_in_the_tree():
    """Real folders: git holds no symbolic link (mode 120000) and no wheel."""
    out = subprocess.run(["git", "ls-files", "-s"], cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip("not a git checkout")
    rows = out.stdout.splitlines()
    assert not [r for r in rows if r.startswith("120000")]
    assert not [r for r in rows if r.endswith(".whl")]


def test_the_suite_imports_the_installed_package_from_the_real_folders():
    """In this very process: no top-level sim or instruments, and every module's file is the
    real one under the repository (no path through a link)."""
    assert importlib.util.find_spec("sim") is None
    assert importlib.util.find_spec("instruments") is None
    import sphbench.instruments.arduino_counter as drv
    import sphbench.sim.model.dynamics as dyn
    assert pathlib.Path(dyn.__file__) == ROOT / "sim" / "model" / "dynamics.py"
    assert pathlib.Path(drv.__file__) == ROOT / "instruments" / "arduino_counter.py"
    assert str(ROOT) not in sys.path


def test_installed_namespace_is_sphbench_alone(tmp_path):
    """From another directory: sphbench.sim and sphbench.instruments import from the
    repository's real sim/ and instruments/, and the generic names do not exist."""
    code = ("import importlib.util, sphbench.sim.model as m, sphbench.instruments.keithley2460 as k;"
            "print(m.__file__, k.__file__, importlib.util.find_spec('sim'), importlib.util.find_spec('instruments'))")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    model, driver, sim, instruments = r.stdout.split()
    assert pathlib.Path(model) == ROOT / "sim" / "model" / "__init__.py"
    assert pathlib.Path(driver) == ROOT / "instruments" / "keithley2460.py"
    assert (sim, instruments) == ("None", "None")
