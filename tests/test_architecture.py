"""The rooms of docs/architecture.md, checked: every import of every module, read with ast,
relative imports resolved against the module's own package."""

import ast
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent

# the folder each installed package comes from (pyproject's package-dir)
PACKAGES = {"sphbench": "sphbench", "sphbench.sim": "sim", "sphbench.instruments": "instruments"}

# The floors of docs/architecture.md, bottom first: (room, its packages, the rooms it may
# import). A room imports its own modules and rooms of lower floors only; which of those it
# may reach is its own list (the drivers and the model are neighbours, and neither reaches
# the other).
FLOORS = [
    ("ground", ("sphbench.ground",), ()),
    ("model", ("sphbench.sim.model", "sphbench.sim"), ("ground",)),
    ("drivers", ("sphbench.instruments",), ("ground",)),
    ("twins", ("sphbench.sim.twins",), ("ground", "model")),
    ("runfile", ("sphbench.runfile",), ("ground",)),
    ("analysis", ("sphbench.analysis",), ("ground", "model", "runfile")),
    ("studies", ("sphbench.studies",), ("ground", "model", "runfile")),
    ("acquisition", ("sphbench.acquisition",), ("ground", "drivers", "runfile", "analysis")),
    ("outputs", ("sphbench.outputs",), ("ground", "model", "runfile", "analysis")),
    ("dashboard", ("sphbench.dashboard",), ("ground", "runfile", "analysis", "outputs")),
    ("commands", ("sphbench.commands",),
     ("ground", "model", "drivers", "twins", "runfile", "analysis", "studies", "acquisition",
      "outputs", "dashboard")),
    # the drivers for their error class alone: an instrument failure is exit status 4
    ("cli", ("sphbench.cli", "sphbench.__main__"), ("ground", "drivers", "commands")),
]
RANK = {name: k for k, (name, _, _) in enumerate(FLOORS)}
# the workflow's only doors to the twins: the modules that start the simulated bench
TWIN_STARTERS = ("sphbench.commands.simsession", "sphbench.commands.simfaults")


def module_name(path: pathlib.Path) -> str:
    """The dotted name ``path`` is installed as (``sim/twins/bench.py`` -> ``sphbench.sim.twins.bench``)."""
    rel = path.relative_to(ROOT)
    for pkg, folder in sorted(PACKAGES.items(), key=lambda kv: -len(kv[1])):
        if rel.parts[0] == folder:
            parts = [pkg, *rel.parts[1:]]
            parts[-1] = parts[-1].removesuffix(".py").removesuffix(".pyx")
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
    name = module_name(path)
    if path.suffix == ".pyx":  # Cython: its Python-level imports, read as text
        found = re.findall(r"^\s*(?:from|import)\s+([\w.]+)", path.read_text(), re.M)
        return {m for m in found if m.split(".")[0] in ("sphbench", "sim", "instruments")}
    tree = ast.parse(path.read_text())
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
    return sorted([*(ROOT / folder).rglob("*.py"), *(ROOT / folder).rglob("*.pyx")])


def room_of(module: str) -> str | None:
    """The room a module belongs to: the floor whose package is its longest prefix (the
    package ``sphbench`` itself, which holds only its version, is ground)."""
    if module == "sphbench":
        return "ground"
    best, length = None, -1
    for name, packages, _ in FLOORS:
        for pkg in packages:
            if (module == pkg or module.startswith(pkg + ".")) and len(pkg) > length:
                best, length = name, len(pkg)
    return best


def test_relative_imports_are_resolved():
    """The reader sees ``from ..model import x`` in sim/twins/bench.py as sphbench.sim.model."""
    node = ast.parse("from ..model import dynamics").body[0]
    assert absolute(node, "sphbench.sim.twins.bench", False) == "sphbench.sim.model"
    node = ast.parse("from . import engine").body[0]
    assert absolute(node, "sphbench.acquisition", True) == "sphbench.acquisition"


def test_each_room_may_import_only_rooms_below_it():
    """The picture itself: every room's list names rooms of lower floors."""
    for name, _, allowed in FLOORS:
        assert all(RANK[a] < RANK[name] for a in allowed), name


def test_every_module_is_in_a_room():
    for folder in ("sphbench", "sim", "instruments"):
        for path in modules(folder):
            assert room_of(module_name(path)) is not None, path


@pytest.mark.parametrize("room", [f[0] for f in FLOORS])
def test_each_room_imports_only_what_it_may(room):
    _, _, allowed = FLOORS[RANK[room]]
    bad = []
    for folder in ("sphbench", "sim", "instruments"):
        for path in modules(folder):
            name = module_name(path)
            if room_of(name) != room:
                continue
            for imp in imports(path):
                if imp.split(".")[0] in ("sim", "instruments"):
                    bad.append(f"{path.relative_to(ROOT)}: {imp} (no such top-level package)")
                    continue
                target = room_of(imp) or room_of(imp.rsplit(".", 1)[0])
                if target is None or target == room or target in allowed:
                    continue
                above = " (a room above it)" if RANK[target] > RANK[room] else ""
                bad.append(f"{path.relative_to(ROOT)}: {imp} ({target}{above})")
    assert not bad, "imports across rooms:\n" + "\n".join(sorted(set(bad)))


def test_the_workflow_reaches_the_twins_only_to_start_the_simulated_bench():
    for folder in ("sphbench",):
        for path in modules(folder):
            name = module_name(path)
            if name in TWIN_STARTERS:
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
    real one under the repository (no path through a link). ``python -m pytest`` from the
    root puts the working directory on sys.path (Python does, for -m): that entry is the
    invocation's, not the install's, and is left out of the check."""
    import importlib.machinery
    import os

    finder = importlib.machinery.PathFinder
    invoked = {ROOT} if pathlib.Path(os.getcwd()).resolve() == ROOT else set()
    ours = [p for p in sys.path if pathlib.Path(p or os.getcwd()).resolve() not in invoked | {ROOT / "tests"}]
    for name in ("sim", "instruments"):
        assert finder.find_spec(name, ours) is None
        for meta in sys.meta_path:  # the editable install's finder maps sphbench alone
            if meta is not finder and hasattr(meta, "find_spec"):
                assert meta.find_spec(name, None) is None, meta
    import sphbench.instruments.arduino_counter as drv
    import sphbench.sim.model.dynamics as dyn
    assert pathlib.Path(dyn.__file__) == ROOT / "sim" / "model" / "dynamics.py"
    assert pathlib.Path(drv.__file__) == ROOT / "instruments" / "arduino_counter.py"
    assert str(ROOT) not in ours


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
