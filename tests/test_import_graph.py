"""The layers hold: imports point one way and never in a circle.

Every module of ``transformars``, ``trajectories``, ``flight`` and ``sim_backend`` is parsed with
:mod:`ast` (nothing is imported), every ``import`` statement is read, those inside functions
and ``if TYPE_CHECKING:`` blocks included, and the graph of imports between the modules is
checked:

- no import cycle between modules (a cycle hidden in a function body is still one);
- ``transformars`` imports none of ``trajectories``, ``flight``, ``sim_backend``;
- ``trajectories`` imports neither ``flight`` nor ``sim_backend``;
- ``sim_backend`` never imports ``flight``;
- in ``flight`` only the SITL backend (``backends/zenoh_sim.py``) and the embedded-SITL launcher
  (``backends/embedded.py``) import ``sim_backend``, and only its wire protocol and launchers;
  the real-hardware backends (``cflib_backend``, ``mavlink_backend``) never do.

Modules named by string and imported with :mod:`importlib` (``transformars.cli``'s command
table) are not imports here, by design.
"""

from __future__ import annotations

import ast
import os
from collections.abc import Iterable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("transformars", "trajectories", "flight", "sim_backend")

FORBIDDEN = {
    "transformars": ("trajectories", "flight", "sim_backend"),
    "trajectories": ("flight", "sim_backend"),
    "sim_backend": ("flight",),
}
"""Top-level package -> the packages it must never import."""

SITL_CLIENTS = {"flight.backends.zenoh_sim", "flight.backends.embedded"}
"""The only flight modules that may import sim_backend ..."""
SITL_SURFACE = {"sim_backend.protocol", "sim_backend.ready", "sim_backend.launch",
                "sim_backend.crtp.launch", "sim_backend.mavlink.launch"}
"""... and what of it: the wire protocol and the launchers."""
REAL_HARDWARE = ("flight.backends.cflib_backend", "flight.backends.mavlink_backend")


def module_files(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` file below each package of ``root``."""
    out = {}
    for pkg in packages:
        for dirpath, dirnames, filenames in os.walk(root / pkg):
            dirnames[:] = sorted(d for d in dirnames if not d.startswith((".", "__pycache__")))
            for name in sorted(filenames):
                if not name.endswith(".py"):
                    continue
                path = Path(dirpath) / name
                parts = list(path.relative_to(root).with_suffix("").parts)
                if parts[-1] == "__init__":
                    parts.pop()
                out[".".join(parts)] = path
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The most specific known module that ``name`` (a dotted name) falls in, or None."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in modules:
            return candidate
        parts.pop()
    return None


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The known modules that ``module`` (in file ``path``) imports, anywhere in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            # ``from a.b import c``: the submodule a.b.c where there is one, else a.b
            names = [f"{base}.{alias.name}" for alias in node.names] or [base]
        else:
            continue
        for name in names:
            target = _resolve(name, modules)
            if target is not None and target != module:
                out.add(target)
    return out


def import_graph(root: Path = ROOT, packages: Iterable[str] = PACKAGES) -> dict[str, set[str]]:
    """Module -> the modules of ``packages`` it imports."""
    modules = module_files(root, packages)
    return {m: imports_of(m, p, modules) for m, p in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0

    for start in sorted(graph):
        if start in index:
            continue
        # iterative depth-first search: (node, iterator over its successors)
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, successors = work[-1]
            advanced = False
            for nxt in successors:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                    advanced = True
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    comp.append(member)
                    if member == node:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return sorted(found)


def _top(module: str) -> str:
    return module.split(".")[0]


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """One line per import that breaks a layer rule (see the module docstring)."""
    bad = []
    for module, targets in sorted(graph.items()):
        for target in sorted(targets):
            if _top(target) in FORBIDDEN.get(_top(module), ()):
                bad.append(f"{module} imports {target} ({_top(module)} must not import "
                           f"{_top(target)})")
            if _top(module) == "flight" and _top(target) == "sim_backend":
                if module in REAL_HARDWARE:
                    bad.append(f"{module} imports {target} (a real-hardware backend must not "
                               "import the simulator)")
                elif module not in SITL_CLIENTS or target not in SITL_SURFACE:
                    bad.append(f"{module} imports {target} (only {sorted(SITL_CLIENTS)} may "
                               f"import sim_backend, and only {sorted(SITL_SURFACE)})")
    return bad


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph()


def test_every_module_of_the_four_packages_is_read(graph):
    files = {p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    assert len(graph) == len(files) > 60  # 82 when the layers test was written
    # imports inside function bodies are read (embedded imports its launchers lazily)
    assert "sim_backend.crtp.launch" in graph["flight.backends.embedded"]


def test_no_import_cycle_between_modules(graph):
    assert cycles(graph) == []


def test_imports_point_one_way_and_real_hardware_never_imports_the_simulator(graph):
    assert layer_violations(graph) == []


def test_the_shared_vehicle_facts_are_imported_by_both_sides(graph):
    # the neutral module is what both ends of a protocol import instead of each other
    assert "transformars.vehicle_links.mavlink" in graph["flight.backends.mavlink_backend"]
    assert "transformars.vehicle_links.mavlink" in graph["sim_backend.mavlink.bridge"]
    assert "transformars.vehicle_links.esc_info" in graph["flight.backends.mavlink_backend"]
    assert "transformars.vehicle_links.esc_info" in graph["sim_backend.mavlink.bridge"]
    assert "transformars.vehicle_links.crtp" in graph["flight.backends.cflib_backend"]
    assert "transformars.vehicle_links.crtp" in graph["sim_backend.crtp.firmware"]


def _tree(tmp_path: Path, files: dict[str, str]) -> dict[str, set[str]]:
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return import_graph(tmp_path, sorted({rel.split("/")[0] for rel in files}))


def test_the_checker_finds_a_cycle_hidden_in_a_function_and_a_relative_import(tmp_path):
    g = _tree(tmp_path, {
        "transformars/__init__.py": "",
        "transformars/a.py": "from transformars.b import f\n",
        "transformars/b.py": "def f():\n    from . import a\n    return a\n",
        "transformars/c.py": "import transformars.a\n",
    })
    assert g["transformars.b"] == {"transformars.a"}
    assert cycles(g) == [["transformars.a", "transformars.b"]]


def test_the_checker_names_each_broken_layer(tmp_path):
    g = _tree(tmp_path, {
        "transformars/__init__.py": "",
        "transformars/x.py": "def late():\n    import flight.errors\n",
        "flight/__init__.py": "", "flight/errors.py": "",
        "flight/backends/__init__.py": "",
        "flight/backends/cflib_backend.py": "from sim_backend import protocol\n",
        "flight/backends/zenoh_sim.py": "from sim_backend.server import zenoh_config\n",
        "sim_backend/__init__.py": "", "sim_backend/protocol.py": "",
        "sim_backend/server.py": "from flight.errors import SitlStartError\n",
    })
    bad = layer_violations(g)
    assert len(bad) == 4, bad
    assert bad[0].startswith("flight.backends.cflib_backend imports sim_backend.protocol (a "
                             "real-hardware backend")
    assert bad[1].startswith("flight.backends.zenoh_sim imports sim_backend.server (only")
    assert bad[2].startswith("sim_backend.server imports flight.errors (sim_backend must not")
    assert bad[3].startswith("transformars.x imports flight.errors (transformars must not")
