"""The shape of the code: layers that point one way, no import cycle, an env package that
imports on its own, short functions, and docs that stand alone."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ffire_marl", "baselines")

# lowest first; a module may import from its own layer or any layer below
LAYERS = [
    ("ffire_marl.rng", "ffire_marl.config"),
    ("ffire_marl.terrain",),
    ("ffire_marl.rules", "ffire_marl.views"),
    ("ffire_marl.core",),
    ("ffire_marl.info", "ffire_marl.validate", "ffire_marl.render", "ffire_marl.spaces"),
    ("ffire_marl.forest_fire_v0", "ffire_marl.vector_env"),
    ("ffire_marl.gym_env",),  # re-exports the vector env
    ("ffire_marl",),
    ("ffire_marl.integrations",),  # each imports its library: only when used
    ("baselines.formats",),
    ("baselines.agents",),
    ("baselines.learning",),
    ("baselines.runs",),
    ("baselines.experiments",),  # what both suites share: the skeleton, statistics, ...
    ("baselines.experiments.paper", "baselines.experiments.multi"),  # the two suites
    ("baselines.cli",),
    ("baselines",),
]


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def imports_of(path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules ``path`` imports, anywhere in it (function bodies too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in known
                     else node.module for a in node.names]
        else:
            continue
        for name in names:
            while name and name not in known:  # `import a.b.c` of an attribute: its module
                name = name.rpartition(".")[0]
            if name:
                found.add(name)
    return found


def layer_of(module: str) -> int:
    best = None
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if module == p or module.startswith(p + "."):
                if best is None or len(p) > best[1]:
                    best = (i, len(p))
    assert best is not None, f"{module} is in no layer of tests/test_layers.py"
    return best[0]


def graph() -> dict[str, set[str]]:
    known = modules()
    return {m: imports_of(p, known) - {m} for m, p in known.items()}


def upward_imports(g: dict[str, set[str]]) -> list[str]:
    """The imports of ``g`` that point up the layers, one sentence each."""
    return [f"{m} (layer {layer_of(m)}) imports {t} (layer {layer_of(t)})"
            for m, targets in g.items() for t in sorted(targets) if layer_of(t) > layer_of(m)]


def import_cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of ``g``, each as the path from a module back to it."""
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done
    cycles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for t in sorted(g[m]):
            if state.get(t) == 1:
                cycles.append(path[path.index(t):] + [t])
            elif t not in state:
                visit(t, path + [t])
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m, [m])
    return cycles


def test_every_import_points_down_the_layers():
    assert upward_imports(graph()) == []


def test_there_is_no_import_cycle():
    assert import_cycles(graph()) == []


# a project with both faults: a cycle inside one layer, which no layer rule forbids, and an
# upward import (in a function body, where the lazy ones are) that closes a second cycle
FAULTY = {
    "ffire_marl/__init__.py": "",
    "ffire_marl/core.py": "",
    "baselines/__init__.py": "",
    "baselines/agents/__init__.py": "",
    "baselines/agents/scripted.py": "from ffire_marl.core import FireCore\n"
                                    "import baselines.agents.team\n",
    "baselines/agents/team.py": "from baselines.agents.scripted import E\n",
    "baselines/runs/__init__.py": "",
    "baselines/runs/workers.py": "def train():\n    from baselines.cli.train import main\n",
    "baselines/cli/__init__.py": "",
    "baselines/cli/train.py": "from baselines.runs import workers\n",
}


def test_the_checks_see_an_upward_import_and_a_cycle(tmp_path, monkeypatch):
    for name, text in FAULTY.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    monkeypatch.setitem(globals(), "ROOT", tmp_path)  # modules() reads the faulty project
    g = graph()
    assert g["baselines.agents.scripted"] == {"ffire_marl.core", "baselines.agents.team"}
    assert upward_imports(g) == [
        f"baselines.runs.workers (layer {layer_of('baselines.runs.workers')}) imports "
        f"baselines.cli.train (layer {layer_of('baselines.cli.train')})"]
    assert import_cycles(g) == [
        ["baselines.agents.scripted", "baselines.agents.team", "baselines.agents.scripted"],
        ["baselines.cli.train", "baselines.runs.workers", "baselines.cli.train"]]


def test_importing_the_env_package_imports_no_heavy_dependency():
    code = ("import sys, gymnasium, ffire_marl\n"
            "from ffire_marl import forest_fire_v0\n"
            "gymnasium.make('ffire_marl/ForestFire-v0').reset(seed=0)\n"
            "forest_fire_v0.parallel_env().reset(seed=0)\n"
            "print(' '.join(sorted(m.split('.')[0] for m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.split()
    # (numba imports scipy itself where it is installed)
    heavy = {"torch", "matplotlib", "supersuit", "PIL", "tqdm", "pygame", "ray", "baselines",
             "benchmarl", "torchrl", "tensordict", "stable_baselines3", "tianshou"}
    assert heavy.isdisjoint(out), heavy & set(out)


def test_the_env_package_imports_only_its_four_dependencies_at_module_level():
    allowed = {"numpy", "numba", "gymnasium", "pettingzoo", "ffire_marl"} | set(sys.stdlib_module_names)
    found = set()
    for path in sorted((ROOT / "ffire_marl").rglob("*.py")):
        if "integrations" in path.parts:  # imported only when used, each behind an extra
            continue
        for node in ast.parse(path.read_text()).body:  # module level only; lazy imports may differ
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                found.add(node.module.split(".")[0])
    assert found - allowed == set()


@pytest.mark.parametrize("package", PACKAGES)
def test_no_function_is_longer_than_80_lines(package):
    long = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > 80:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    assert long == []


def _project_texts():
    for pattern in ("ffire_marl/**/*.py", "baselines/**/*.py", "benchmarks/*.py", "docs/*.md",
                    "README.md"):
        yield from sorted(ROOT.glob(pattern))


def test_the_docs_and_code_cite_only_the_project_itself():
    # the project's docs are its specification: no outside document, no machine path
    spec = re.compile(r"\bSPEC\b")
    absolute = re.compile(r"(?<![\w.~])/(?:work|tmp|home|root|Users|mnt|opt)/")
    found = [f"{p.relative_to(ROOT)}:{i}: {line.strip()[:80]}"
             for p in _project_texts() for i, line in enumerate(p.read_text().splitlines(), 1)
             if spec.search(line) or absolute.search(line)]
    assert found == []
