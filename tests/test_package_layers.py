"""The package's layers (docs/architecture.md, "Package layers"): every module of python/dsr imports only its own
package and packages of lower layers, and no packages import each other in a cycle.

The modules are parsed with ``ast``, never imported: every ``import dsr.X...``, ``from dsr.X... import``,
``from dsr import X`` and relative import counts, at module level or inside a function."""
import ast
from pathlib import Path

import pytest

from tests.conftest import REPO_ROOT

PACKAGE = REPO_ROOT / "python" / "dsr"

#: Lowest first. A package (a folder or a module directly under python/dsr) may import the packages of its own
#: layer and of the layers below it, never of a layer above.
LAYERS = (
    ("foundation", {"_core", "paths", "io_utils", "config_loader"}),
    ("robot, kernels, tasks, data", {"robot", "kernels", "torch_kernels", "warp_kernels", "tasks", "data"}),
    ("simulation, prior, references", {"sim", "prior", "references", "assets"}),
    ("teacher", {"rl"}),
    ("student", {"student"}),
    ("evaluation", {"evaluation"}),
    # reference: the NumPy oracles of the kernels for the parity tests; it re-exports deploy's NumPy safety filter
    ("applications", {"demo", "demo_commands", "reproduce", "retrain", "deploy", "reference"}),
    ("command line", {"cli"}),
)
LAYER_OF = {pkg: i for i, (_, pkgs) in enumerate(LAYERS) for pkg in pkgs}

#: the boundaries the layers exist for, checked by name so that a failure says which one broke
FORBIDDEN = (("rl", "student"), ("rl", "evaluation"), ("student", "evaluation"), ("references", "rl"),
             ("sim", "references"), ("prior", "references"), ("prior", "rl"))


def _module_parts(path: Path) -> list:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def _package(dotted: str) -> str | None:
    """The package (first component below ``dsr``) of a dotted module name, None outside dsr."""
    parts = dotted.split(".")
    return parts[1] if parts[0] == "dsr" and len(parts) > 1 else None


def imports(source: str, module: str, is_init: bool = False) -> list:
    """[(line, imported dsr package)] of the module ``module`` (dotted) with source ``source``, relative imports
    resolved (``is_init``: the module is a package's ``__init__.py``)."""
    here = module.split(".")
    out = []
    for node in ast.walk(ast.parse(source, filename=module)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here if is_init else here[:-1]
                base = base[:len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names = [f"{module}.{a.name}" for a in node.names] if module == "dsr" else [module]
        else:
            continue
        out += [(node.lineno, pkg) for pkg in map(_package, names) if pkg]
    return out


def package_imports() -> dict:
    """{package: {imported package: [where, "dsr/x/y.py:line"]}} over every module, own package left out."""
    graph: dict = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        own = _module_parts(path)[1] if len(_module_parts(path)) > 1 else None
        if own is None:
            continue  # dsr/__init__.py
        edges = graph.setdefault(own, {})
        for line, pkg in imports(path.read_text(), ".".join(_module_parts(path)), path.name == "__init__.py"):
            if pkg != own:
                edges.setdefault(pkg, []).append(f"{path.relative_to(PACKAGE.parent)}:{line}")
    return graph


GRAPH = package_imports()


def test_every_package_has_a_layer():
    found = {p.stem for p in PACKAGE.glob("*.py") if p.name != "__init__.py"}
    found |= {p.name for p in PACKAGE.iterdir() if p.is_dir() and any(p.rglob("*.py"))}
    assert not found - set(LAYER_OF), f"packages without a layer (add them to LAYERS): {sorted(found - set(LAYER_OF))}"
    missing = set(LAYER_OF) - found - {"_core"}  # _core: the compiled module
    assert not missing, f"LAYERS names packages that do not exist: {sorted(missing)}"


def test_no_package_imports_a_higher_layer():
    violations = [f"{where}: {pkg} ({LAYERS[LAYER_OF[pkg]][0]}) imports {dep} ({LAYERS[LAYER_OF[dep]][0]})"
                  for pkg, deps in sorted(GRAPH.items()) for dep, wheres in sorted(deps.items())
                  for where in wheres if LAYER_OF.get(dep, -1) > LAYER_OF.get(pkg, len(LAYERS))]
    assert not violations, "imports of a higher layer:\n" + "\n".join(violations)


@pytest.mark.parametrize("low, high", FORBIDDEN, ids=[f"{a}-not-{b}" for a, b in FORBIDDEN])
def test_a_lower_package_does_not_import_a_higher_one(low, high):
    where = GRAPH.get(low, {}).get(high, [])
    assert not where, f"{low} imports {high}: " + ", ".join(where)


def test_no_package_level_cycles():
    """Tarjan's strongly connected components of the package graph: each must be a single package."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                scc.append(w)
                if w == v:
                    break
            if len(scc) > 1:
                cycles.append(sorted(scc))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    where = [f"{' <-> '.join(c)}: " + "; ".join(f"{a} -> {b} ({GRAPH[a][b][0]})" for a in c for b in c
                                                if b in GRAPH.get(a, {})) for c in cycles]
    assert not where, "package cycles:\n" + "\n".join(where)


def test_the_parser_sees_every_import_form():
    """The checks above would pass vacuously if ``imports`` missed an import form."""
    src = ("import dsr.sim.env\nfrom dsr import kernels\nfrom ..student import distill\nfrom . import train\n"
           "import numpy\ndef f():\n    from dsr.evaluation.harness import evaluate\n")
    found = [p for _, p in imports(src, "dsr.rl.probe")]
    assert sorted(found) == ["evaluation", "kernels", "rl", "sim", "student"]
    assert [p for _, p in imports("from .. import sim\nfrom .env import DexEnv\n", "dsr.sim", is_init=True)] \
        == ["sim", "sim"]
