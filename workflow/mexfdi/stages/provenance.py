"""What computed a study: ``results/provenance.json``.

The record names the code (mexfdi's version, the git commit and whether the checkout had
changes), the config (its bytes' and its content's hashes), the interpreter and every
installed distribution, the host (system, CPU model, count and instruction sets), and what the
numerical libraries of this process really use: the OpenBLAS kernel and thread count of
numpy's and of scipy's libraries, as each reports it; numpy's compiled and enabled CPU
features; numba's target CPU; and whether the numerics of :mod:`mexfdi.jobenv` are in effect
(``pinned``). A study whose record says ``pinned: true`` computed with the kernels and code
paths its checksums (:mod:`mexfdi.files.checksums`) were taken with.

The libraries report what they loaded with, so the record is taken in the process that runs
the study's stages the same way (``python -m mexfdi provenance`` sets the numerics before
numpy loads, as every stage does). Nothing here fails for a missing library or symbol: the
field is null and a ``reason`` says why. The record holds no absolute path of the machine.
"""

from __future__ import annotations

import ctypes
import importlib
import importlib.metadata
import json
import os
import platform
import subprocess
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from mexfdi import __version__, jobenv
from mexfdi import config as cfgmod
from mexfdi.fileio import write_text
from mexfdi.files.telemetry_sources import dataset_files
from mexfdi.lineage import sha256_file

__all__ = [
    "IGNORED_UNTRACKED",
    "ISA",
    "collect",
    "cpu_model",
    "dirty",
    "git_record",
    "write",
]

#: The instruction sets the record lists under ``cpu.isa`` when the CPU has them (the ones
#: the numerical libraries pick kernels by).
ISA = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl", "asimd",
       "sve")

#: Folders (relative to the root) whose untracked files do not make a checkout dirty: the
#: study's own outputs and Snakemake's state.
IGNORED_UNTRACKED = ("results/", ".snakemake/")

#: Name prefixes and suffixes of OpenBLAS's informational functions, by library: numpy's
#: wheels link scipy-openblas with 64-bit integers (``64_`` suffix), scipy's the 32-bit one
#: (none); a plain OpenBLAS has ``openblas_`` names.
_NUMPY_SYMBOLS = (("scipy_openblas_", "64_"), ("scipy_openblas_", ""), ("openblas_", "64_"),
                  ("openblas_", ""))
_SCIPY_SYMBOLS = (("scipy_openblas_", ""), ("scipy_openblas_", "64_"), ("openblas_", ""),
                  ("openblas_", "64_"))


def _git(root: Path, *args: str) -> str | None:
    """Standard output of ``git -C root args``, or None when git is missing or fails."""
    try:
        proc = subprocess.run(["git", "-C", os.fspath(root), *args], capture_output=True,
                              text=True, timeout=30, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout if proc.returncode == 0 else None


def dirty(porcelain: str, prefix: str = "", ignored: Iterable[str] = IGNORED_UNTRACKED) -> bool:
    """Whether ``git status --porcelain`` output shows changes that count.

    Parameters
    ----------
    porcelain : str
        The output of ``git status --porcelain`` (v1): ``XY path`` lines, paths relative to
        the repository's top level.
    prefix : str
        The root's folder inside the repository (``git rev-parse --show-prefix``: ``""`` at
        the top level, ``"sub/"`` below it); the ignored folders are relative to the root.
    ignored : iterable of str
        Folders, ending in ``/``, whose untracked (``??``) entries are not changes.

    Returns
    -------
    bool
        True when any line is a change of a tracked file or an untracked file elsewhere.
    """
    skip = tuple(prefix + d for d in ignored)
    for line in porcelain.splitlines():
        if not line.strip():
            continue
        status, path = line[:2], line[3:]
        # git quotes paths with unusual characters; the folder test needs the bare path.
        path = path.strip('"')
        if status == "??" and (path.startswith(skip) or path + "/" in skip):
            continue
        return True
    return False


def git_record(root: str | os.PathLike[str]) -> dict[str, Any]:
    """The checkout's commit and whether it has changes (``dirty``); both None outside a git
    checkout or without git."""
    root = Path(root)
    commit = _git(root, "rev-parse", "HEAD")
    prefix = _git(root, "rev-parse", "--show-prefix")
    porcelain = _git(root, "status", "--porcelain")
    if commit is None or prefix is None or porcelain is None:
        return {"commit": None, "dirty": None}
    return {"commit": commit.strip(), "dirty": dirty(porcelain, prefix.strip())}


def _relative(path: Path, root: Path) -> str:
    """``path`` as given when relative, else relative to ``root`` when inside it, else its
    name: the record names no absolute path of the machine."""
    if not path.is_absolute():
        return path.as_posix()
    try:
        return path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return path.name


def _config_record(config_path: Path, root: Path) -> dict[str, Any]:
    # load() first: it names the file in its error when the config is missing or invalid.
    content_hash = cfgmod.config_hash(cfgmod.load(config_path))
    try:
        digest = sha256_file(config_path)
    except OSError as exc:
        raise cfgmod.ConfigError(f"cannot read config file {os.fspath(config_path)!r}: "
                                 f"{exc.strerror}") from exc
    return {"path": _relative(config_path, root), "sha256": digest,
            "config_hash": content_hash}


def _inputs_record(config_path: Path, root: Path) -> dict[str, list[dict[str, str]]]:
    """The user's telemetry files a study read (``datasets.source: files``), each dataset's by
    path and SHA-256; empty when the study simulates."""
    cfg = cfgmod.load(config_path)
    return {s: [{"path": _relative(p, root), "sha256": sha256_file(p)}
                for p in dataset_files(cfg, s)]
            for s in ("ident", "valid", "tune") if dataset_files(cfg, s)}


def _packages() -> dict[str, str]:
    out: dict[str, str] = {}
    for dist in importlib.metadata.distributions():
        name = dist.metadata["Name"]
        # The first of several installs of one name is the one imports find (sys.path order).
        if name and name not in out:
            out[name] = dist.version
    return dict(sorted(out.items(), key=lambda kv: kv[0].lower()))


def cpu_model(cpuinfo: str) -> str | None:
    """The CPU model of the first processor in ``/proc/cpuinfo`` text (its ``model name``
    line, x86), or None when there is none (aarch64 kernels print no model name)."""
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() == "model name":
            return value.strip() or None
    return None


def _cpu_record() -> dict[str, Any]:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            model = cpu_model(f.read())
    except OSError:
        model = None
    flags = jobenv.cpu_flags()
    return {"model": model or platform.processor() or None, "count": os.cpu_count(),
            "flags": sorted(flags), "isa": [f for f in ISA if f in flags]}


class _DlInfo(ctypes.Structure):
    _fields_ = [("dli_fname", ctypes.c_char_p), ("dli_fbase", ctypes.c_void_p),
                ("dli_sname", ctypes.c_char_p), ("dli_saddr", ctypes.c_void_p)]


def _library_of(function: Any) -> str | None:
    """The file name (no folder) of the shared library that defines a ctypes function."""
    info = _DlInfo()
    for lib in (None, "libdl.so.2"):
        try:
            dladdr = ctypes.CDLL(lib).dladdr
        except (OSError, AttributeError):
            continue
        dladdr.argtypes = [ctypes.c_void_p, ctypes.POINTER(_DlInfo)]
        dladdr.restype = ctypes.c_int
        if dladdr(ctypes.cast(function, ctypes.c_void_p), ctypes.byref(info)) and info.dli_fname:
            return Path(os.fsdecode(info.dli_fname)).name
    return None


def _openblas(module_file: str | None, symbols: tuple[tuple[str, str], ...]) -> dict[str, Any]:
    """What the OpenBLAS a compiled module is linked with reports: its library's name, config
    string, kernel (core) in use and thread count; nulls and a reason where it cannot tell.

    ``dlsym`` on the module's handle searches the module and the libraries it depends on, so
    the functions found are those of the library this module calls.
    """
    out: dict[str, Any] = {"library": None, "config": None, "core": None, "threads": None}
    if module_file is None:
        return {**out, "reason": "the extension module could not be imported"}
    try:
        handle = ctypes.CDLL(module_file)
    except OSError as exc:
        return {**out, "reason": f"cannot load the extension module ({exc})"}
    for prefix, suffix in symbols:
        try:
            corename = getattr(handle, f"{prefix}get_corename{suffix}")
        except AttributeError:
            continue
        corename.restype = ctypes.c_char_p
        corename.argtypes = []
        out["core"] = (corename() or b"").decode(errors="replace") or None
        out["library"] = _library_of(corename)
        try:
            config = getattr(handle, f"{prefix}get_config{suffix}")
            config.restype, config.argtypes = ctypes.c_char_p, []
            out["config"] = (config() or b"").decode(errors="replace").strip() or None
            threads = getattr(handle, f"{prefix}get_num_threads{suffix}")
            threads.restype, threads.argtypes = ctypes.c_int, []
            out["threads"] = int(threads())
        except AttributeError as exc:
            return {**out, "reason": f"no such symbol ({exc})"}
        return out
    names = ", ".join(f"{p}get_corename{s}" for p, s in symbols)
    return {**out, "reason": f"none of {names} is exported (not an OpenBLAS)"}


def _module_file(name: str) -> str | None:
    try:
        return importlib.import_module(name).__file__
    except ImportError:
        return None


def _blas_record() -> dict[str, Any]:
    return {"numpy": _openblas(_module_file("numpy._core._multiarray_umath"), _NUMPY_SYMBOLS),
            "scipy": _openblas(_module_file("scipy.linalg.cython_blas"), _SCIPY_SYMBOLS)}


def _numpy_record() -> dict[str, Any]:
    import numpy as np
    from numpy._core import _multiarray_umath as umath

    return {"version": np.__version__, "baseline": list(umath.__cpu_baseline__),
            "dispatch": list(umath.__cpu_dispatch__),
            "features": sorted(k for k, v in umath.__cpu_features__.items() if v)}


def _numba_record() -> dict[str, Any]:
    try:
        import llvmlite.binding as llvm
        import numba
    except ImportError as exc:
        return {"version": None, "cpu_name": None, "host_cpu_name": None,
                "reason": f"numba cannot be imported ({exc})"}
    host = llvm.get_host_cpu_name()
    return {"version": numba.__version__, "cpu_name": numba.config.CPU_NAME or host,
            "host_cpu_name": host}


def _numerics_variables() -> list[str]:
    """Every variable jobenv may set on any host (those the pinned architectures take)."""
    names: set[str] = set()
    for machine, flags in (("x86_64", frozenset({"avx2", "fma"})), ("aarch64", frozenset())):
        names |= set(jobenv.numerics(machine=machine, flags=flags, env={}))
    return sorted(names)


def _numerics_record(env: Mapping[str, str]) -> dict[str, Any]:
    requested = jobenv.numerics(env=env)
    in_effect = {k: env.get(k) == v for k, v in requested.items()}
    switch = env.get(jobenv.SWITCH)
    # Thread counts alone pin no kernel: a CPU without AVX2 and FMA is left to the host.
    has_choices = set(requested) > set(jobenv.THREAD_VARIABLES)
    return {"requested": requested, "in_effect": in_effect, "switch": switch,
            "environment": {k: env.get(k) for k in _numerics_variables()},
            "pinned": all(in_effect.values()) and switch != "host" and has_choices}


def collect(config_path: str | os.PathLike[str], root: str | os.PathLike[str] = ".") -> dict:
    """The provenance record of a study computed in this process (module notes).

    Parameters
    ----------
    config_path : path-like
        The study's resolved config (``results/config.json``); recorded by its path as given
        when relative, else relative to ``root`` or by its name.
    root : path-like
        The project's checkout, for the git commit and state.

    Returns
    -------
    dict
        JSON-serialisable: ``mexfdi``, ``git``, ``config``, ``inputs`` (the user's
        telemetry files of ``datasets.files`` by dataset: path and SHA-256), ``python``,
        ``packages``, ``platform``, ``cpu``, ``blas``, ``numpy``, ``numba``, ``numerics``
        (``requested``: :func:`mexfdi.jobenv.numerics`; ``in_effect``: whether each is so in
        ``os.environ``; ``environment``: what every numerics variable is there, null when
        unset; ``pinned``: all in effect, ``MEXFDI_NUMERICS`` not ``host``, and the host has
        pinned choices).

    Raises
    ------
    mexfdi.config.ConfigError
        When the config cannot be read or is invalid.
    """
    config_path, root = Path(config_path), Path(root)
    return {
        "mexfdi": __version__,
        "git": git_record(root),
        "config": _config_record(config_path, root),
        "inputs": _inputs_record(config_path, root),
        "python": {"version": platform.python_version(),
                   "implementation": platform.python_implementation()},
        "packages": _packages(),
        "platform": {"system": platform.system(), "machine": platform.machine(),
                     "release": platform.release()},
        "cpu": _cpu_record(),
        "blas": _blas_record(),
        "numpy": _numpy_record(),
        "numba": _numba_record(),
        "numerics": _numerics_record(os.environ),
    }


def write(path: str | os.PathLike[str], record: Mapping[str, Any]) -> None:
    """Write a record atomically as indented, key-sorted JSON ending in a newline."""
    write_text(path, json.dumps(record, indent=1, sort_keys=True, allow_nan=False) + "\n")
