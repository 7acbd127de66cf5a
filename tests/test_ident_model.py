"""StateSpaceModel: responses, python-control equivalence, .npz round trip and bad files."""

from __future__ import annotations

import json
import zipfile

import control
import numpy as np
import pytest

from mexfdi.ident import FILE_FORMAT, IdentificationError, ModelFileError, StateSpaceModel


@pytest.fixture
def model(random_system) -> StateSpaceModel:
    M = random_system(4, 2, 3, np.random.default_rng(5), feedthrough=True)
    return M.replace(x0=np.arange(1.0, 5.0), ts=0.1, meta={"method": "test", "order": 4})


def test_arrays_are_read_only(model) -> None:
    with pytest.raises(ValueError, match="read-only"):
        model.A[0, 0] = 1.0
    with pytest.raises(TypeError):
        model.meta["x"] = 1  # type: ignore[index]


def test_shape_mismatch_rejected() -> None:
    with pytest.raises(IdentificationError, match=r"^H: expected shape \(2, 1\), got \(2, 2\)"):
        StateSpaceModel(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)),
                        np.ones((2, 2)), np.zeros(2))


def test_non_numeric_field_is_an_identification_error() -> None:
    # The model's and the observer's field checks are one function; the model's used to let
    # numpy's own ValueError through for a field that is not a number.
    with pytest.raises(IdentificationError, match=r"^A: not a numeric array"):
        StateSpaceModel([["a", "b"], ["c", "d"]], np.ones((2, 1)), np.ones((1, 2)),
                        np.zeros((1, 1)), np.ones((2, 1)), np.zeros(2))


def test_simulate_matches_python_control(model) -> None:
    rng = np.random.default_rng(0)
    u = rng.normal(size=(200, 2))
    sys = model.to_statespace()
    assert sys.dt == pytest.approx(0.1)
    resp = control.forced_response(sys, U=u.T, X0=np.asarray(model.x0))
    np.testing.assert_allclose(resp.outputs.T, model.simulate(u, model.x0), rtol=1e-10,
                               atol=1e-10)


def test_noise_inputs_statespace_reproduces_innovation_model(model, innovation_data) -> None:
    rng = np.random.default_rng(1)
    u = rng.normal(size=(150, 2))
    e = rng.normal(size=(150, 3))
    y = innovation_data(model, u, e)
    sys = model.to_statespace(noise_inputs=True)
    resp = control.forced_response(sys, U=np.hstack([u, e]).T, X0=np.asarray(model.x0))
    np.testing.assert_allclose(resp.outputs.T, y, atol=1e-9)
    # and the one-step predictor returns the innovations
    np.testing.assert_allclose(y - model.predict(u, y, model.x0), e, atol=1e-9)


def test_markov_matches_impulse_response(model) -> None:
    g = model.markov(6)
    assert g.shape == (6, 3, 2)
    np.testing.assert_array_equal(g[0], model.D)
    np.testing.assert_allclose(g[3], model.C @ model.A @ model.A @ model.B)


def test_explicit_initial_state(model) -> None:
    u = np.zeros((50, 2))
    y0 = model.simulate(u, x0=np.zeros(4))
    assert np.all(y0 == 0)
    np.testing.assert_allclose(model.simulate(u, model.x0)[1], model.C @ model.A @ model.x0)


def test_estimate_initial_state_recovers_x0(model) -> None:
    rng = np.random.default_rng(2)
    u = rng.normal(size=(300, 2))
    y = model.simulate(u, model.x0)
    np.testing.assert_allclose(model.estimate_initial_state(u, y, mode="simulate"),
                               model.x0, atol=1e-8)
    np.testing.assert_allclose(model.estimate_initial_state(u, y, mode="predict"),
                               model.x0, atol=1e-8)


def test_save_load_round_trip(model, tmp_path) -> None:
    path = model.save(tmp_path / "m.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]  # no temp file left
    back = StateSpaceModel.load(path)
    for name in ("A", "B", "C", "D", "H", "x0"):
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
    assert back.ts == model.ts
    assert dict(back.meta) == {"method": "test", "order": 4}
    with np.load(path, allow_pickle=False) as z:
        assert str(z["format"]) == FILE_FORMAT
        assert json.loads(str(z["meta"])) == {"method": "test", "order": 4}


def test_save_overwrites_atomically(model, tmp_path) -> None:
    path = tmp_path / "m.npz"
    model.save(path)
    model.replace(ts=0.5).save(path)
    assert StateSpaceModel.load(path).ts == 0.5
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


def test_meta_with_numpy_values_is_saved(model, tmp_path) -> None:
    m2 = model.replace(meta={"sv": np.array([1.0, 2.0]), "k": np.int64(3)})
    back = StateSpaceModel.load(m2.save(tmp_path / "m.npz"))
    assert back.meta["sv"] == [1.0, 2.0] and back.meta["k"] == 3


def _write(path, **arrays) -> None:
    np.savez(path, **arrays)


def _fields(model) -> dict:
    return {
        "A": model.A, "B": model.B, "C": model.C, "D": model.D, "H": model.H, "x0": model.x0,
        "ts": np.float64(0.1), "format": np.str_(FILE_FORMAT), "meta": np.str_("{}"),
    }


@pytest.mark.parametrize("field", ["A", "B", "C", "D", "H", "x0", "ts", "meta"])
def test_missing_field(model, tmp_path, field) -> None:
    f = _fields(model)
    del f[field]
    _write(tmp_path / "bad.npz", **f)
    with pytest.raises(ModelFileError, match=rf"missing field '{field}'"):
        StateSpaceModel.load(tmp_path / "bad.npz")


@pytest.mark.parametrize(
    ("field", "value", "pattern"),
    [
        ("H", np.ones((4, 2)), r"field 'H' must have shape \(4, 3\), got \(4, 2\)"),
        ("x0", np.ones(3), r"field 'x0' must have shape \(4,\), got \(3,\)"),
        ("A", np.ones((4, 3)), r"field 'A' must be square, got shape \(4, 3\)"),
        ("B", np.ones((3, 2)), r"field 'B' must have shape \(4, m\), got \(3, 2\)"),
        ("ts", np.float64(-1.0), r"field 'ts' must be positive and finite, got -1.0"),
        ("meta", np.str_("{not json"), r"field 'meta' is not valid JSON"),
        ("meta", np.str_("[1, 2]"), r"field 'meta' must be a JSON object"),
        ("format", np.str_("other/1"), r"field 'format' is .*other/1"),
        ("C", np.array([["a"] * 4] * 3), r"field 'C' has non-numeric dtype"),
    ],
)
def test_malformed_field(model, tmp_path, field, value, pattern) -> None:
    f = _fields(model)
    f[field] = value
    _write(tmp_path / "bad.npz", **f)
    with pytest.raises(ModelFileError, match=pattern):
        StateSpaceModel.load(tmp_path / "bad.npz")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_entry(model, tmp_path, bad) -> None:
    f = _fields(model)
    A = np.array(model.A)
    A[1, 2] = bad
    f["A"] = A
    _write(tmp_path / "bad.npz", **f)
    with pytest.raises(ModelFileError, match=r"field 'A' has a non-finite entry .* index \(1, 2\)"):
        StateSpaceModel.load(tmp_path / "bad.npz")


def test_not_a_model_file(tmp_path) -> None:
    (tmp_path / "x.npz").write_bytes(b"garbage")
    with pytest.raises(ModelFileError, match=r"not a readable \.npz model file"):
        StateSpaceModel.load(tmp_path / "x.npz")
    with pytest.raises(ModelFileError, match=r"no such model file"):
        StateSpaceModel.load(tmp_path / "missing.npz")


def test_pickled_object_arrays_are_refused(model, tmp_path) -> None:
    f = _fields(model)
    f["meta"] = np.array([{"a": 1}], dtype=object)
    np.savez(tmp_path / "obj.npz", **f)
    with pytest.raises(ModelFileError):
        StateSpaceModel.load(tmp_path / "obj.npz")
    assert zipfile.is_zipfile(tmp_path / "obj.npz")


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 13, 20, 41, 90])
def test_compiled_state_recursion_is_numpys_loop_bit_for_bit(n) -> None:
    # The compiled loop calls numpy's own dgemv as `x @ Ft` does, so it must round exactly
    # as the numpy loop; a different BLAS build or call convention shows in the last bits of
    # a long, slowly decaying recursion.
    from mexfdi import blas
    from mexfdi.ident.model import run_state_recursion, state_recursion_numpy

    assert blas.gemv() is not None, "numpy's dgemv is not bound: the compiled loop is off"
    rng = np.random.default_rng(n)
    F = rng.standard_normal((n, n))
    F *= 0.995 / np.max(np.abs(np.linalg.eigvals(F)))
    W = rng.standard_normal((3000, 2 * n))[:, ::2]  # a strided drive term is copied first
    x0 = rng.standard_normal(n)
    ref = state_recursion_numpy(F, W, x0)
    got = run_state_recursion(np.asfortranarray(F), W, x0)
    assert got.shape == (3000, n)
    np.testing.assert_array_equal(got.view(np.uint64), ref.view(np.uint64))


def test_state_recursion_of_no_states_or_samples() -> None:
    from mexfdi.ident.model import run_state_recursion

    assert run_state_recursion(np.zeros((0, 0)), np.zeros((5, 0)), np.zeros(0)).shape == (5, 0)
    assert run_state_recursion(np.eye(2), np.zeros((0, 2)), np.ones(2)).shape == (0, 2)


def test_state_recursion_is_the_closed_form_of_a_scalar_system() -> None:
    # x(t) = a^t x0 + Σ_{s<t} a^(t-1-s) w(s) with a = 1/2 and w = 1: x(t) = 2 - a^t (x0 = 1).
    from mexfdi.ident.model import run_state_recursion

    X = run_state_recursion(np.array([[0.5]]), np.ones((40, 1)), np.array([1.0]))
    np.testing.assert_allclose(X[:, 0], 2.0 - 0.5 ** np.arange(40), rtol=0, atol=1e-15)
