"""The package's layers: every module imports only modules of its own layer or below, and the
import graph has no cycle (imports inside functions included). From the bottom: the leaves and
the pure pieces (``core/``), the envs, the algorithms, the config, the trainer that composes them,
storage, analysis, the run driver, the command."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).parent.parent / "zospi_jax"

LAYERS = [
    ("zospi_jax.quiet_imports", "zospi_jax.plugins", "zospi_jax.presets", "zospi_jax.core"),
    ("zospi_jax.envs",),
    ("zospi_jax.algos",),
    ("zospi_jax.config",),
    ("zospi_jax.trainer",),
    ("zospi_jax.storage",),
    ("zospi_jax.analysis",),
    ("zospi_jax.run",),
    ("zospi_jax.cli",),
]


def layer_of(module: str) -> int:
    for i, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return i
    raise AssertionError(f"{module} is in no layer: add it to LAYERS")


def modules() -> dict[str, Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def imports(module: str, path: Path, known: set[str]) -> set[str]:
    """The package's modules that ``module`` imports anywhere in its file."""
    out = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name != module and name != "zospi_jax":
                out.add(name)
    return out


def test_no_module_imports_a_layer_above_its_own_and_there_is_no_cycle():
    found = modules()
    graph = {m: imports(m, p, set(found)) for m, p in found.items() if m != "zospi_jax"}
    upward = sorted(f"{m} -> {d}" for m, deps in graph.items() for d in deps if layer_of(d) > layer_of(m))
    assert not upward, upward
    # No cycle: a depth-first search finds no edge back into the current path.
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                raise AssertionError(f"import cycle: {' -> '.join(path + [node, dep])}")
            if dep not in state:
                visit(dep, path + [node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
