"""Numerics that do not depend on the host's CPU.

- The simulator's only matrix algebra (``J − ΔΔᵀ`` and its inverse) is written out: checked
  against LAPACK's inverse and the identity ``M M⁻¹ = I``, Sylvester's criterion against the
  eigenvalues, and the simulated telemetry bit for bit under two OpenBLAS kernels with the
  pinning switched off, so the simulator needs no pinning at all.
- The job environment pins the rest (``mexfdi.jobenv``): the settings per architecture, and
  ``python -m mexfdi`` applies them before numpy loads, whatever the caller's environment.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mexfdi import jobenv
from mexfdi.spacecraft.dynamics import inverse3, positive_definite3

ROOT = Path(__file__).resolve().parents[1]


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.standard_normal((n, 3, 3))
    return A @ np.swapaxes(A, 1, 2) + 0.5 * np.eye(3)


def test_inverse3_against_lapack_and_the_identity() -> None:
    rng = np.random.default_rng(1)
    M = _spd(rng, 200)
    inv = inverse3(M)
    # cond(M) is at most a few hundred here: LAPACK's and the adjugate's inverses differ by
    # rounding, a few ulp times the condition number.
    np.testing.assert_allclose(inv, np.linalg.inv(M), rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(M @ inv, np.broadcast_to(np.eye(3), M.shape), atol=1e-11)
    # A diagonal matrix's inverse is the reciprocals of its diagonal.
    D = np.diag([2.0, 4.0, 8.0])
    np.testing.assert_array_equal(inverse3(D), np.diag([0.5, 0.25, 0.125]))


def test_positive_definite3_is_sylvesters_criterion() -> None:
    rng = np.random.default_rng(2)
    S = rng.standard_normal((500, 3, 3))
    S = S + np.swapaxes(S, 1, 2)
    want = np.linalg.eigvalsh(S).min(axis=1) > 0.0
    assert 0 < want.sum() < want.size  # both kinds drawn
    np.testing.assert_array_equal(positive_definite3(S), want)


_SIMULATE = """
import hashlib, sys
from mexfdi import config
from mexfdi.spacecraft import Scenario, Spacecraft, simulate
cfg = config.load("config/config.yaml", "config/test.yaml")
sc = Spacecraft.from_config(cfg)
out = []
for name in ("ident", "tune"):
    r = simulate(sc, Scenario.from_config(name, cfg), cfg["seed"], range(2))
    out.append(hashlib.sha256(r.data.tobytes()).hexdigest())
print(" ".join(out))
"""


def _run(code: str, **env: str) -> str:
    full = {**os.environ, **env}
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=full, check=True,
                          capture_output=True, text=True, timeout=600).stdout.strip()


def _kernels() -> tuple[str, str]:
    if not {"avx", "avx2", "fma"} <= jobenv.cpu_flags():
        pytest.skip("needs an x86-64 CPU with AVX2 and FMA to run both OpenBLAS kernels")
    return "Haswell", "Sandybridge"


def test_simulated_telemetry_does_not_depend_on_the_blas_kernel() -> None:
    # Pinning off: the simulator's bits must not need it.
    a, b = (_run(_SIMULATE, MEXFDI_NUMERICS="host", OPENBLAS_CORETYPE=k) for k in _kernels())
    assert a == b


_CORE = """
import ctypes
from numpy._core import _multiarray_umath as m
f = ctypes.CDLL(m.__file__).scipy_openblas_get_corename64_
f.restype = ctypes.c_char_p
print(f().decode())
"""


def test_the_switch_leaves_the_kernel_to_the_host() -> None:
    # The reference: without the pinning the variable a test sets is the kernel OpenBLAS uses
    # (so a test that plays another machine with it really does).
    _, other = _kernels()
    assert _run(_CORE, MEXFDI_NUMERICS="host", OPENBLAS_CORETYPE=other) == other


def test_python_m_mexfdi_applies_the_pinned_numerics_first(tmp_path: Path) -> None:
    _, other = _kernels()
    script = tmp_path / "probe.py"
    script.write_text(_CORE)
    # runpy runs the package's __main__ as `python -m mexfdi` does, then the probe.
    code = ("import runpy, sys; from mexfdi import jobenv; jobenv.apply(); "
            f"exec(open({str(script)!r}).read())")
    assert _run(code, OPENBLAS_CORETYPE=other) == "Haswell"
    main = (ROOT / "workflow" / "mexfdi" / "__main__.py").read_text()
    assert main.index("jobenv.apply()") < main.index("from mexfdi.cli import main")


def test_settings_per_architecture() -> None:
    x86 = jobenv.numerics("x86_64", frozenset({"avx2", "fma", "avx512f"}), env={})
    assert x86["OPENBLAS_CORETYPE"] == "Haswell" and x86["NUMBA_CPU_NAME"] == "generic"
    assert "X86_V4" in x86["NPY_DISABLE_CPU_FEATURES"].split()
    # Without AVX2 the Haswell kernels would not run: the host chooses, one thread still.
    old = jobenv.numerics("x86_64", frozenset({"sse4_2", "avx"}), env={})
    assert old == jobenv.threads(1)
    arm = jobenv.numerics("aarch64", frozenset(), env={})
    assert arm["OPENBLAS_CORETYPE"] == "ARMV8"
    assert jobenv.numerics("x86_64", frozenset({"avx2", "fma"}),
                           env={jobenv.SWITCH: "host"}) == jobenv.threads(1)

