"""The provenance record: every field, no absolute path, and the kernels it reports are those
the process really uses (the pin of ``python -m mexfdi`` wins over the caller's
``OPENBLAS_CORETYPE``; ``MEXFDI_NUMERICS=host`` leaves it to the caller)."""

from __future__ import annotations

import _ctypes
import json
import os
import platform
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mexfdi import config as cfgmod
from mexfdi import jobenv
from mexfdi.stages import provenance

ROOT = Path(__file__).resolve().parents[1]

KEYS = {"mexfdi", "git", "config", "python", "packages", "platform", "cpu", "blas", "numpy",
        "numba", "numerics"}

#: The variables a caller could set that steer the numerics: cleared for a plain run.
_STEERING = (jobenv.SWITCH, "OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "NUMBA_CPU_NAME",
             *jobenv.THREAD_VARIABLES)

avx2_x86 = pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64") or not {"avx2", "fma"} <= jobenv.cpu_flags(),
    reason="the Haswell pin applies to x86-64 CPUs with AVX2 and FMA only",
)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with ``results/config.json``, the resolved test config."""
    work = tmp_path_factory.mktemp("provenance")
    cfg = cfgmod.load(ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
    cfgmod.write_resolved(cfg, work / "results" / "config.json")
    return work


def _run(work: Path, out: str, **env: str) -> subprocess.CompletedProcess[str]:
    clean = {k: v for k, v in os.environ.items() if k not in _STEERING}
    return subprocess.run(
        [sys.executable, "-m", "mexfdi", "provenance", "--config", "results/config.json",
         "--out", out, "--root", str(ROOT)],
        cwd=work, env={**clean, **env}, capture_output=True, text=True, timeout=120)


def _record(work: Path, out: str, **env: str) -> dict[str, Any]:
    proc = _run(work, out, **env)
    assert proc.returncode == 0, proc.stderr
    return json.loads((work / out).read_text())


def _strings(node: Any) -> Iterator[str]:
    if isinstance(node, dict):
        for k, v in node.items():
            yield k
            yield from _strings(v)
    elif isinstance(node, list):
        for v in node:
            yield from _strings(v)
    elif isinstance(node, str):
        yield node


@pytest.fixture(scope="module")
def plain(workdir: Path) -> dict[str, Any]:
    return _record(workdir, "results/provenance.json")


def test_record_has_every_field(workdir: Path, plain: dict[str, Any]) -> None:
    assert KEYS <= plain.keys()
    assert set(plain["git"]) >= {"commit", "dirty"}
    assert plain["config"]["path"] == "results/config.json"
    assert len(plain["config"]["sha256"]) == 64
    cfg = cfgmod.load(workdir / "results" / "config.json")
    assert plain["config"]["config_hash"] == cfgmod.config_hash(cfg)
    assert set(plain["python"]) == {"version", "implementation"}
    assert plain["packages"]["numpy"] and plain["packages"]["scipy"]
    assert set(plain["platform"]) == {"system", "machine", "release"}
    assert set(plain["cpu"]) == {"model", "count", "flags", "isa"}
    assert set(plain["cpu"]["isa"]) <= set(provenance.ISA) & set(plain["cpu"]["flags"])
    for lib in ("numpy", "scipy"):
        assert {"library", "config", "core", "threads"} <= plain["blas"][lib].keys()
    assert {"version", "baseline", "dispatch", "features"} <= plain["numpy"].keys()
    assert {"version", "cpu_name", "host_cpu_name"} <= plain["numba"].keys()
    assert {"requested", "in_effect", "pinned"} <= plain["numerics"].keys()


def test_file_is_sorted_indented_json_with_a_newline(workdir: Path) -> None:
    text = (workdir / "results" / "provenance.json").read_text()
    assert text.endswith("}\n")
    doc = json.loads(text)
    assert list(doc) == sorted(doc)
    assert text.startswith("{\n ")


def test_record_names_no_absolute_path(workdir: Path, plain: dict[str, Any]) -> None:
    text = (workdir / "results" / "provenance.json").read_text()
    assert str(ROOT) not in text and str(workdir) not in text
    assert not [s for s in _strings(plain) if s.startswith(("/", "\\")) or s[1:3] == ":\\"]


@avx2_x86
def test_plain_run_is_pinned_to_haswell(plain: dict[str, Any]) -> None:
    for lib in ("numpy", "scipy"):
        blas = plain["blas"][lib]
        assert blas["core"] == "Haswell", blas
        assert "Haswell" in blas["config"]
        assert blas["threads"] == 1
    assert plain["numerics"]["pinned"] is True
    assert plain["numba"]["cpu_name"] == "generic"


@avx2_x86
def test_pin_wins_over_the_callers_coretype(workdir: Path) -> None:
    rec = _record(workdir, "sandybridge.json", OPENBLAS_CORETYPE="Sandybridge")
    assert rec["blas"]["numpy"]["core"] == "Haswell"
    assert rec["blas"]["scipy"]["core"] == "Haswell"
    assert rec["numerics"]["pinned"] is True


@avx2_x86
def test_host_numerics_report_the_kernel_really_used(workdir: Path) -> None:
    # OpenBLAS takes the caller's kernel here, and the record must say so, not the pin.
    rec = _record(workdir, "host.json", MEXFDI_NUMERICS="host", OPENBLAS_CORETYPE="Sandybridge")
    assert rec["blas"]["numpy"]["core"] == "Sandybridge"
    assert rec["numerics"]["pinned"] is False
    assert rec["numerics"]["switch"] == "host"
    assert rec["numerics"]["environment"]["OPENBLAS_CORETYPE"] == "Sandybridge"


def test_missing_config_is_a_one_line_error(workdir: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "mexfdi", "provenance", "--config", "results/nothing.json",
         "--out", "results/p.json"], cwd=workdir, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "nothing.json" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (workdir / "results" / "p.json").exists()


# Pure helpers.

def test_dirty_ignores_untracked_results_and_snakemake_state() -> None:
    assert not provenance.dirty("")
    assert not provenance.dirty("?? results/\n?? .snakemake/\n?? results/data/x.parquet\n")
    assert provenance.dirty(" M workflow/mexfdi/cli.py\n")
    assert provenance.dirty("?? notes.txt\n")
    # A tracked file under results/ (results/README.md) that changed is a change.
    assert provenance.dirty(" M results/README.md\n")
    assert provenance.dirty("?? resultsx/\n")


def test_dirty_takes_the_ignored_folders_relative_to_the_root() -> None:
    assert not provenance.dirty("?? sub/results/a.tsv\n", prefix="sub/")
    assert provenance.dirty("?? results/a.tsv\n", prefix="sub/")


CPUINFO_X86 = """processor\t: 0
vendor_id\t: GenuineIntel
model name\t: Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz
flags\t\t: fpu sse4_2 avx avx2 fma avx512f

processor\t: 1
model name\t: Another CPU
"""

CPUINFO_ARM = """processor\t: 0
BogoMIPS\t: 243.75
Features\t: fp asimd evtstrm aes sve
CPU implementer\t: 0x41
"""


def test_cpu_model_is_the_first_model_name() -> None:
    assert provenance.cpu_model(CPUINFO_X86) == "Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz"
    assert provenance.cpu_model(CPUINFO_ARM) is None
    assert provenance.cpu_model("") is None


def test_isa_is_the_listed_subset_of_the_flags(tmp_path: Path) -> None:
    info = tmp_path / "cpuinfo"
    info.write_text(CPUINFO_ARM)
    flags = jobenv.cpu_flags(str(info))
    assert [f for f in provenance.ISA if f in flags] == ["asimd", "sve"]


def test_git_fields_are_null_outside_a_checkout(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    assert provenance.git_record(tmp_path) == {"commit": None, "dirty": None}


def test_git_fields_are_null_without_git(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    assert provenance.git_record(ROOT) == {"commit": None, "dirty": None}


def test_a_library_without_openblas_gives_nulls_and_a_reason() -> None:
    if getattr(_ctypes, "__file__", None) is None:
        pytest.skip("_ctypes is built into this interpreter: no library to load")
    rec = provenance._openblas(_ctypes.__file__, (("scipy_openblas_", "64_"),))
    assert rec["core"] is None and rec["config"] is None and rec["threads"] is None
    assert "scipy_openblas_get_corename64_" in rec["reason"]
    assert provenance._openblas(None, ())["reason"]


def test_config_path_outside_the_root_is_recorded_by_name(tmp_path: Path) -> None:
    assert provenance._relative(tmp_path / "a" / "config.json", ROOT) == "config.json"
    assert provenance._relative(ROOT / "results" / "config.json", ROOT) == "results/config.json"
    assert provenance._relative(Path("results/config.json"), ROOT) == "results/config.json"


def test_write_is_atomic_sorted_json(tmp_path: Path) -> None:
    out = tmp_path / "p.json"
    provenance.write(out, {"b": 1, "a": {"d": None, "c": [1, 2]}})
    assert out.read_text() == ('{\n "a": {\n  "c": [\n   1,\n   2\n  ],\n  "d": null\n },\n'
                               ' "b": 1\n}\n')
    assert [p.name for p in tmp_path.iterdir()] == ["p.json"]
