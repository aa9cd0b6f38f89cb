"""The import rules of docs/architecture.md, enforced: every import of every module of the
three packages (lazy ones inside functions included) is parsed with ``ast`` and checked.

- ``onboard_agent`` imports neither ``groundstation`` nor ``batmobility``;
- ``groundstation`` imports no ``batmobility`` and of the agent only its public protocol,
  convention and config modules (:data:`STATION_MAY_IMPORT`);
- inside ``onboard_agent`` each unit (subpackage or top-level module) imports only the units
  :data:`AGENT_LAYERS` allows it, so no package imports one above it; inside
  ``onboard_agent.sim`` its parts (radar, px4, datasets) import each other only as
  :data:`SIM_LAYERS` allows;
- ``torch`` only in ``onboard_agent.learn``; ``ray`` only in ``batmobility.scale`` (and
  :func:`test_the_agent_imports_no_ray` checks that importing the agent loads no Ray);
- no ``importlib`` in the agent or the station (a module loaded by name is an edge this
  check cannot see);
- no cycle between units (``onboard_agent.<x>``, ``groundstation[.<x>]``,
  ``batmobility[.<x>]``).

``python tests/test_architecture.py [ROOT]`` prints the violations of another checkout.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("onboard_agent", "groundstation", "batmobility")

# The agent's bottom layer: no internal imports but each other (see each module's docstring).
AGENT_BASE = frozenset({
    "onboard_agent", "onboard_agent.errors", "onboard_agent.names", "onboard_agent.paths",
    "onboard_agent.tomlio", "onboard_agent.inputs", "onboard_agent.sectors",
    "onboard_agent.protocol", "onboard_agent.heatmap_frame", "onboard_agent.background",
    "onboard_agent.jobs",
})
_B = AGENT_BASE
AGENT_LAYERS: dict[str, frozenset[str]] = {
    **{m: _B for m in AGENT_BASE},
    "onboard_agent.radar": _B,
    "onboard_agent.dsp": _B | {"onboard_agent.radar"},
    "onboard_agent.flight": _B,
    "onboard_agent.inference": _B | {"onboard_agent.radar"},
    "onboard_agent.learn": _B | {"onboard_agent.radar", "onboard_agent.dsp",
                                 "onboard_agent.inference"},
    "onboard_agent.sim": _B | {"onboard_agent.radar", "onboard_agent.dsp",
                               "onboard_agent.flight"},
    "onboard_agent.runtime": _B | {"onboard_agent.radar", "onboard_agent.dsp",
                                   "onboard_agent.flight", "onboard_agent.inference"},
}
"""Unit -> the other agent units it may import."""

SIM_LAYERS: dict[str, frozenset[str]] = {
    "onboard_agent.sim.radar": frozenset(),
    "onboard_agent.sim.px4": frozenset(),
    "onboard_agent.sim.datasets": frozenset({"onboard_agent.sim.radar"}),
}
"""Part of the simulator -> the other parts of it it may import (the radar simulator and the
PX4 stand-in know nothing of each other; datasets are made with the radar simulator)."""

STATION_MAY_IMPORT = frozenset({
    *AGENT_BASE, "onboard_agent.radar.profile", "onboard_agent.radar.cfg",
    "onboard_agent.flight.mission",
})
"""The agent modules the ground station may import: protocol, conventions, config types."""

TORCH_ALLOWED = ("onboard_agent.learn",)
TORCH_EXCEPTIONS = frozenset({"batmobility.cli.train"})  # only asks whether torch is installed
RAY_ALLOWED = ("batmobility.scale",)


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(name: str, root: Path) -> bool:
    p = root.joinpath(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def imports(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the absolute module names it imports (``from a import b`` gives ``a.b`` when
    that is a module); relative imports are resolved against the importing package."""
    out: dict[str, set[str]] = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            mod = _module_name(path, root)
            is_pkg = path.name == "__init__.py"
            found: set[str] = set()
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
                if isinstance(node, ast.Import):
                    found.update(a.name for a in node.names)
                elif isinstance(node, ast.ImportFrom):
                    base = node.module or ""
                    if node.level:
                        here = mod.split(".") if is_pkg else mod.split(".")[:-1]
                        up = here[: len(here) - node.level + 1]
                        base = ".".join([*up, base] if base else up)
                    for a in node.names:
                        sub = f"{base}.{a.name}"
                        found.add(sub if _is_module(sub, root) else base)
            out[mod] = found
    return out


def unit(name: str) -> str:
    """The unit a module belongs to: ``onboard_agent.<x>``, ``groundstation.<x>`` or
    ``batmobility.<x>`` (the package itself for its own ``__init__``), else the top name."""
    parts = name.split(".")
    return ".".join(parts[:2]) if parts[0] in PACKAGES else parts[0]


def violations(root: Path = ROOT) -> list[str]:
    """Every broken rule, one line each (empty: the code follows the rules)."""
    bad: list[str] = []
    graph: dict[str, set[str]] = defaultdict(set)
    for mod, targets in sorted(imports(root).items()):
        top, u = mod.split(".")[0], unit(mod)
        for t in sorted(targets):
            ttop, tu = t.split(".")[0], unit(t)
            if ttop == "torch" and not mod.startswith(TORCH_ALLOWED) \
                    and mod not in TORCH_EXCEPTIONS:
                bad.append(f"{mod} imports torch (only onboard_agent.learn may)")
            if ttop == "ray" and not mod.startswith(RAY_ALLOWED):
                bad.append(f"{mod} imports ray (only batmobility.scale may)")
            if ttop == "importlib" and top != "batmobility":
                bad.append(f"{mod} imports importlib (modules loaded by name hide edges)")
            if ttop not in PACKAGES:
                continue
            if tu != u:
                graph[u].add(tu)
            if top == "onboard_agent" and ttop != "onboard_agent":
                bad.append(f"{mod} imports {t}: the agent imports no {ttop}")
            elif top == "groundstation" and ttop == "batmobility":
                bad.append(f"{mod} imports {t}: the station imports no batmobility")
            elif top == "groundstation" and ttop == "onboard_agent" \
                    and t not in STATION_MAY_IMPORT:
                bad.append(f"{mod} imports {t}: not one of the agent's public modules")
            elif top == "onboard_agent" and tu != u and tu not in AGENT_LAYERS.get(u, ()):
                bad.append(f"{mod} imports {t}: {u} may not import {tu}")
            elif u == tu == "onboard_agent.sim":
                su, tsu = ".".join(mod.split(".")[:3]), ".".join(t.split(".")[:3])
                if su != tsu and tsu not in SIM_LAYERS.get(su, ()):
                    bad.append(f"{mod} imports {t}: {su} may not import {tsu}")
    bad += [f"import cycle: {' -> '.join(c)}" for c in cycles(graph)]
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle through each strongly connected group of more than one unit."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    groups: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [[*g, g[0]] for g in groups]


def test_the_import_rules_hold() -> None:
    assert violations() == []


def test_the_checker_sees_forbidden_edges_and_cycles(tmp_path: Path) -> None:
    files = {
        "onboard_agent/__init__.py": "",
        "onboard_agent/dsp/__init__.py": "from onboard_agent.runtime import agent\n",
        "onboard_agent/runtime/__init__.py": "",
        "onboard_agent/runtime/agent.py": "def f():\n    from onboard_agent.dsp import x\n",
        "onboard_agent/dsp/x.py": "import groundstation.app\nimport torch\nimport importlib\n"
                                  "import ray\n",
        "groundstation/__init__.py": "",
        "groundstation/app.py": "from onboard_agent.runtime.agent import f\n"
                                "from batmobility import cli\n",
        "batmobility/__init__.py": "",
        "batmobility/cli.py": "from . import __name__ as n\n",
        "onboard_agent/sim/__init__.py": "",
        "onboard_agent/sim/px4/__init__.py": "",
        "onboard_agent/sim/px4/b.py": "",
        "onboard_agent/sim/radar/__init__.py": "",
        "onboard_agent/sim/radar/a.py": "from onboard_agent.sim.px4 import b\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    found = "\n".join(violations(tmp_path))
    for want in ("onboard_agent.dsp.x imports groundstation.app",
                 "onboard_agent.dsp.x imports torch",
                 "onboard_agent.dsp.x imports importlib",
                 "onboard_agent.dsp.x imports ray",
                 "groundstation.app imports onboard_agent.runtime.agent",
                 "groundstation.app imports batmobility.cli",
                 "onboard_agent.dsp imports onboard_agent.runtime.agent",
                 "onboard_agent.sim.radar.a imports onboard_agent.sim.px4.b"):
        assert want in found, found
    cycle = [line for line in found.splitlines() if line.startswith("import cycle:")]
    assert len(cycle) == 1 and "onboard_agent.dsp -> " in cycle[0] \
        and "onboard_agent.runtime" in cycle[0], found
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


AGENT_ENTRY_MODULES = (
    "onboard_agent.runtime.agent", "onboard_agent.runtime.pipeline", "onboard_agent.flight",
    "onboard_agent.inference", "onboard_agent.jobs", "onboard_agent.sim.datasets.dataset",
    "onboard_agent.sim.datasets.visibility", "onboard_agent.learn.sweep",
)
"""Imported together in a fresh interpreter by :func:`test_the_agent_imports_no_ray`: the
flight path, and the agent's modules whose jobs run on Ray from ``batmobility``."""


def test_the_agent_imports_no_ray() -> None:
    """Ray is installed here (the dev extra includes ``scale``), so this would see an import
    of it anywhere below the agent's modules, third-party ones included."""
    import subprocess

    code = ("import importlib, sys\n"
            f"for m in {AGENT_ENTRY_MODULES!r}:\n    importlib.import_module(m)\n"
            "print(sorted(n for n in sys.modules if n == 'ray' or n.startswith('ray.')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout
    probe = subprocess.run([sys.executable, "-c", "import batmobility.scale.ray_runner, sys; "
                            "print('ray' in sys.modules)"], capture_output=True, text=True,
                           check=True, cwd=ROOT)
    assert probe.stdout.strip() == "True"  # the probe sees a module that does import it


if __name__ == "__main__":
    problems = violations(Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else ROOT)
    print("\n".join(problems) or "no violations")
    sys.exit(1 if problems else 0)
