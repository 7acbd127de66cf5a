"""Load a plain script of the project (``benchmarks/``, ``docs/``) as a module, by its path:
they are not packages, and nothing is added to ``sys.path``."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def load(relpath: str, name: str) -> ModuleType:
    """The script ``ROOT / relpath`` as module ``name`` (registered in ``sys.modules``, where
    its dataclasses look their module up)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / relpath)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
