"""The library's layering (``docs/architecture.md``): every import runs downward, and no stage
imports another. Read from the code's own imports (function-level and type-only ones too),
so a new module or import that breaks the layering fails here; the checker itself is tested
on an import that breaks it."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

LIBRARY = Path(__file__).resolve().parents[1] / "workflow" / "mexfdi"

#: Layers, lowest first: a module may import its own layer's modules and any layer below.
LAYERS = (
    # The package's own __init__ holds its version and docstring only.
    ("__init__", "errors", "jobenv", "blas", "lineage", "fileio", "tsv", "signals",
     "telemetry"),
    ("spacecraft",),
    ("ident",),
    ("residuals",),
    ("detection",),
    ("files",),
    ("config",),
    ("campaign",),
    ("stages",),
    ("cli", "__main__"),
)
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(LIBRARY.parent).with_suffix("").parts)
    if parts[-1] == "__init__" and len(parts) > 2:
        parts.pop()
    return ".".join(parts)


def imports(path: Path, known: set[str]) -> set[str]:
    """The project modules a file imports (``from mexfdi.x import y`` counts ``mexfdi.x.y``
    where that is a module)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mexfdi"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in known else node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("mexfdi"))
    return out


def graph() -> dict[str, set[str]]:
    files = {module_name(p): p for p in LIBRARY.rglob("*.py")}
    known = set(files)
    return {m: imports(p, known) - {m} for m, p in files.items()}


def layer(module: str) -> str:
    """The layer's name of a module: its package under ``mexfdi`` or its root name."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def violations(edges: dict[str, set[str]]) -> list[str]:
    """Every import against the layering: upward, or from one stage to another."""
    bad = []
    for src, targets in sorted(edges.items()):
        for dst in sorted(targets):
            if dst == "mexfdi":
                dst = "mexfdi.__init__"
            a, b = layer(src), layer(dst)
            if a not in RANK or b not in RANK:
                bad.append(f"{src} -> {dst}: a module of no layer (add it to LAYERS)")
            elif RANK[b] > RANK[a]:
                bad.append(f"{src} ({a}) imports {dst} ({b}), a higher layer")
            elif a == b == "stages" and dst != "mexfdi.stages":
                bad.append(f"{src} imports {dst}: a stage imports another stage")
    return bad


def test_every_import_runs_down_and_no_stage_imports_another() -> None:
    edges = graph()
    assert len(edges) > 60
    assert violations(edges) == []


def test_the_checker_finds_a_stage_importing_a_stage_and_an_upward_import() -> None:
    edges = graph()
    edges["mexfdi.stages.tables"] = edges["mexfdi.stages.tables"] | {"mexfdi.stages.campaign"}
    edges["mexfdi.detection.detector"] = edges["mexfdi.detection.detector"] | {
        "mexfdi.campaign.cells"}
    assert violations(edges) == [
        "mexfdi.detection.detector (detection) imports mexfdi.campaign.cells (campaign), a "
        "higher layer",
        "mexfdi.stages.tables imports mexfdi.stages.campaign: a stage imports another stage",
    ]


def test_every_package_is_in_a_layer() -> None:
    packages = {p.name for p in LIBRARY.iterdir() if (p / "__init__.py").exists()}
    roots = {p.stem for p in LIBRARY.glob("*.py")}
    assert packages | roots <= set(RANK)


def test_the_cli_loads_no_stage_to_catch_errors() -> None:
    code = ("import sys, mexfdi.cli; print(sorted(m for m in sys.modules if m.startswith("
            "('mexfdi.', 'numpy', 'pyarrow', 'scipy'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    # The lineage journal is the standard library and the errors only.
    assert eval(out) == ["mexfdi.cli", "mexfdi.errors", "mexfdi.lineage"]
