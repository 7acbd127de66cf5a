"""Sizes a reader can hold: modules, functions and parameter lists of the library over their
limits (prints them; exit status 1 when any is over).

Usage (from the project root)::

    python benchmarks/sizes.py            # the limits: 600 lines, 80 lines, 10 parameters
    python benchmarks/sizes.py --all      # every module's and the longest functions' sizes

A module's size is its line count; a function's, the lines from its ``def`` (decorators
excluded) to its last line, docstring included; its parameters, every named one (``self``
and ``cls`` excepted). Compiled kernels (decorated with numba's ``njit``) are exempt from
the function limits: a sample loop that numba compiles may keep its length.
"""

from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "workflow" / "mexfdi"
MODULE_LINES, FUNCTION_LINES, PARAMETERS = 600, 80, 10


@dataclass(frozen=True)
class Function:
    module: str
    name: str
    lines: int
    parameters: int
    compiled: bool


def _compiled(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    for d in node.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name in ("njit", "jit", "vectorize", "guvectorize"):
            return True
    return False


def _parameters(a: ast.arguments) -> int:
    named = [*a.posonlyargs, *a.args, *a.kwonlyargs]
    return sum(p.arg not in ("self", "cls") for p in named)


def functions(path: Path) -> list[Function]:
    """Every function and method of a module, nested ones included."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    rel = path.relative_to(LIBRARY).as_posix()
    return [Function(rel, node.name, node.end_lineno - node.lineno + 1,
                     _parameters(node.args), _compiled(node))
            for node in ast.walk(tree)
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--all", action="store_true", help="print every module's size too")
    args = ap.parse_args()
    over = 0
    modules = sorted(LIBRARY.rglob("*.py"))
    for path in modules:
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MODULE_LINES or args.all:
            flag = "OVER " if n > MODULE_LINES else "     "
            print(f"{flag}module   {path.relative_to(LIBRARY).as_posix():<40} {n:>5} lines")
            over += n > MODULE_LINES
    for f in (f for p in modules for f in functions(p) if not f.compiled):
        where = f"{f.module}:{f.name}"
        if f.lines > FUNCTION_LINES:
            print(f"OVER function  {where:<40} {f.lines:>5} lines")
            over += 1
        if f.parameters > PARAMETERS:
            print(f"OVER function  {where:<40} {f.parameters:>5} parameters")
            over += 1
    print(f"{over} over the limits ({MODULE_LINES} lines a module, {FUNCTION_LINES} a function, "
          f"{PARAMETERS} parameters; compiled kernels exempt from the function limits)")
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
