"""Fault signatures (mexfdi.detection.signatures), residual-set choice, isolability and isolation
decisions (mexfdi.detection.isolation).

The structural-vs-simulated tests use a known linear "spacecraft": three decoupled axes
(one gyro output each) driven by four on/off thrusters through a known incidence pattern,
with independent innovations per axis, so the dedicated and generalised observers built
from it are exact innovation-form predictors of their output subsets.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mexfdi import config, signals
from mexfdi.campaign.cells import simulate_scenario
from mexfdi.config import Study
from mexfdi.detection.evaluation import Band, th_band
from mexfdi.detection.isolation import (
    AMBIGUOUS,
    NO_ALARM,
    choose_residual_set,
    isolability_report,
    isolate,
    isolate_signature,
    isolate_voting,
)
from mexfdi.detection.signatures import (
    FaultEntryPoint,
    IsolationError,
    Signature,
    fault_entry_point,
    read_lecture_signature,
    simulated_signature,
    structural_signature,
)
from mexfdi.residuals.generation import residual_norms, residuals
from mexfdi.residuals.observer import Observer, ResidualBank
from mexfdi.spacecraft import Fault
from mexfdi.stages.design import identical_readings, signatures_tsv

# The lecture's tables ("Analytical Performance Analysis (13)–(14)"), as in workflow/lecture/*.tsv.
LECTURE_3RES = """fault_case\tr1\tr2\tr3\tdetection_delay
Thruster 2 Open\t1\t1\t0\t~ 0.1 s.
Thruster 2 Closed\t0\t1\t0\t~ 20 s.
Thruster 4 Open\t0\t1\t1\t~ 0.6 s.
Thruster 4 Closed\t1\t0\t1\t~ 50 s.
"""
LECTURE_4RES = """fault_case\tr1\tr2\tr3\tr4\tdetection_delay
Thruster 2 Open\t0\t1\t0\t1\t~ 0.4 s.
Thruster 2 Closed\t1\t0\t1\t0\t~ 10 s.
Thruster 4 Open\t0\t1\t0\t1\t~ 0.8 s.
Thruster 4 Closed\t1\t0\t0\t1\t~ 30 s.
"""
THRUSTER_FAULTS = ("Thruster2Open", "Thruster2Closed", "Thruster4Open", "Thruster4Closed")

# ------------------------------------------------------------------- the known linear plant

INS = tuple(f"thruster.t{k}" for k in range(1, 5))
OUTS = ("gyro.g1", "gyro.g2", "gyro.g3")
# Which thruster drives which axis (rows: axes = outputs, columns: thrusters).
INCIDENCE = np.array([[1, 0, 0, 1],
                      [1, 1, 1, 0],
                      [0, 0, 1, 1]])


def plant() -> tuple[np.ndarray, ...]:
    """Block-diagonal innovation model: axis i has two states, one output, one innovation."""
    rng = np.random.default_rng(21)
    A, B, C, H = np.zeros((6, 6)), np.zeros((6, 4)), np.zeros((3, 6)), np.zeros((6, 3))
    for i in range(3):
        s = slice(2 * i, 2 * i + 2)
        p = 0.6 + 0.1 * i
        A[s, s] = [[p, 0.2], [-0.2, p]]
        C[i, 2 * i] = 1.0
        H[s, i] = [0.4, 0.1]
        B[s] = rng.uniform(0.5, 1.5, size=(2, 4)) * INCIDENCE[i]
    return A, B, C, np.zeros((3, 4)), H


def observer(name: str, outputs: tuple[str, ...], inputs: tuple[str, ...] = INS) -> Observer:
    A, B, C, D, H = plant()
    rows = [OUTS.index(o) for o in outputs]
    cols = [INS.index(c) for c in inputs]
    return Observer(name, A, B[:, cols], C[rows], D[np.ix_(rows, cols)], H[:, rows],
                    np.eye(len(rows)), inputs, outputs, np.full(len(cols), 0.5),
                    np.zeros(len(rows)))


def dos_bank() -> ResidualBank:
    return ResidualBank(tuple(observer(f"r{i + 1}", (o,)) for i, o in enumerate(OUTS)), "dos")


def gos_bank() -> ResidualBank:
    return ResidualBank(tuple(observer(f"r{i + 1}", tuple(x for x in OUTS if x != o))
                              for i, o in enumerate(OUTS)), "gos")


def gis_bank() -> ResidualBank:
    return ResidualBank(tuple(observer(f"r{i + 1}", OUTS, tuple(x for x in INS if x != c))
                              for i, c in enumerate(INS)), "gis")


@pytest.fixture(scope="module")
def records(simulate_innovation):
    """``records(fault, mode, seed, *, runs=4, N=1500, onset=500)``: telemetry (runs, N, 7),
    the measured thruster commands (0/1) and the gyro outputs."""

    def make(fault: FaultEntryPoint | None, mode: str, seed: int, *, runs: int = 4, N: int = 1500,
             onset: int = 500) -> np.ndarray:
        rng = np.random.default_rng(seed)
        A, B, C, D, H = plant()
        u_cmd = (rng.uniform(size=(runs, N, 4)) < 0.5).astype(float)
        u_act, u_meas = u_cmd.copy(), u_cmd.copy()
        e = 0.01 * rng.normal(size=(runs, N, 3))
        if fault is not None and fault.kind == "actuator":
            c = INS.index(fault.column)
            if mode == "Bias":
                u_act[:, onset:, c] += 3.0  # an actuator error beyond the fault-free range
            else:
                u_act[:, onset:, c] = 1.0 if mode == "Open" else 0.0  # the valve, not the command
        if fault is not None and fault.kind == "input_sensor":
            u_meas[:, onset:, INS.index(fault.column)] += 3.0
        y, _ = simulate_innovation(A, B, C, D, H, u_act - 0.5, e)
        if fault is not None and fault.kind == "output":
            y[:, onset:, OUTS.index(fault.column)] += 0.5
        return np.concatenate([u_meas, y], axis=2)

    return make


@pytest.fixture(scope="module")
def simulated(records):
    """``simulated(bank, faults, *, scalar)``: the simulated signature on the plant of
    ``faults``, pairs (fault, mode), from ``"signed"`` residuals or their ``"norm"``."""

    def make(bank: ResidualBank, faults: list[tuple[FaultEntryPoint, str]], *,
             scalar: str) -> Signature:
        cols = INS + OUTS

        def scal(r):
            return r if scalar == "signed" else residual_norms(bank, r)

        band = th_band(scal(residuals(bank, records(None, "", 1, runs=6), cols)), 0.5)
        faulty = {f"{point.name}": scal(residuals(bank, records(point, mode, 2 + k), cols))
                  for k, (point, mode) in enumerate(faults)}
        return simulated_signature(faulty, band, 500, residual_names=bank.labels)

    return make


# ----------------------------------------------------- structural vs simulated on the plant


def test_dos_thruster_faults_excite_exactly_the_structural_residuals(simulated) -> None:
    bank = dos_bank()
    points = [fault_entry_point(f) for f in THRUSTER_FAULTS]
    s = structural_signature(bank, points)
    # DOS residual i sees thruster c iff c drives axis i.
    for f, point in enumerate(points):
        c = INS.index(point.column)
        np.testing.assert_array_equal(s.matrix[f], INCIDENCE[:, c])
        assert np.all(s.gain[f][INCIDENCE[:, c] == 0] == 0.0)  # exact zeros stay exact
    sim = simulated(bank, [(point, f.removeprefix("Thruster")[1:]) for point, f
                           in zip(points, THRUSTER_FAULTS, strict=True)], scalar="signed")
    np.testing.assert_array_equal(sim.matrix, s.matrix)
    # Open and Closed of one thruster share one entry point: structurally identical rows.
    assert ("Thruster2Open", "Thruster2Closed") in choose_residual_set(s).non_isolable_pairs


def test_gos_and_dos_gyro_fault_signatures(simulated) -> None:
    point = fault_entry_point("Gyro1Drift")
    assert (point.kind, point.column) == ("output", "gyro.g1")
    for bank, expected in ((dos_bank(), [1, 0, 0]), (gos_bank(), [0, 1, 1])):
        s = structural_signature(bank, [point])
        np.testing.assert_array_equal(s.matrix[0], expected)
        sim = simulated(bank, [(point, "")], scalar="norm")
        np.testing.assert_array_equal(sim.matrix, s.matrix)


def test_gos_thruster_faults(simulated) -> None:
    bank = gos_bank()
    points = [FaultEntryPoint(f"T{k}", "actuator", c) for k, c in enumerate(INS, 1)]
    s = structural_signature(bank, points)
    for f in range(4):
        # GOS residual i reads every axis but i.
        expect = [int(INCIDENCE[[j for j in range(3) if j != i], f].any()) for i in range(3)]
        np.testing.assert_array_equal(s.matrix[f], expect)
    sim = simulated(bank, [(point, "Open") for point in points], scalar="norm")
    np.testing.assert_array_equal(sim.matrix, s.matrix)


def test_input_bank_decouples_measured_input_errors_not_actuator_faults(simulated) -> None:
    bank = gis_bank()
    full = observer("plant", OUTS)
    sensor = [FaultEntryPoint(f"S{k}", "input_sensor", c) for k, c in enumerate(INS, 1)]
    act = [FaultEntryPoint(f"T{k}", "actuator", c) for k, c in enumerate(INS, 1)]
    s_sensor = structural_signature(bank, sensor)
    np.testing.assert_array_equal(s_sensor.matrix, 1 - np.eye(4, dtype=int))
    assert np.all(np.diag(s_sensor.gain) == 0.0)
    s_act = structural_signature(bank, act, plant=full)
    np.testing.assert_array_equal(s_act.matrix, np.ones((4, 4), dtype=int))
    assert "plant: unknown input" in s_act.why[0][0]
    assumed = structural_signature(bank, act)
    assert np.isnan(assumed.gain[0, 0]) and assumed.matrix[0, 0] == 1
    sim_sensor = simulated(bank, [(point, "") for point in sensor], scalar="norm")
    np.testing.assert_array_equal(sim_sensor.matrix, s_sensor.matrix)
    sim_act = simulated(bank, [(point, "Bias") for point in act], scalar="norm")
    np.testing.assert_array_equal(sim_act.matrix, s_act.matrix)
    # Structurally nonzero is not the same as detectable: for observer i, thruster i is an
    # unknown input whose fault-free on/off excitation already spans the band, so a valve
    # stuck open (input held at 1) stays inside it, while the others see it.
    stuck = simulated(bank, [(point, "Open") for point in act], scalar="norm")
    np.testing.assert_array_equal(stuck.matrix, 1 - np.eye(4, dtype=int))


def test_rtol_drops_negligible_paths_and_bad_plant() -> None:
    o = observer("r1", ("gyro.g1",))
    B = np.array(o.B)
    B[:, 1] = 1e-14  # thruster 2 -> axis 1 "numerically nothing"
    bank = ResidualBank((o.replace(B=B), observer("r2", ("gyro.g2",))))
    s = structural_signature(bank, [FaultEntryPoint("T2", "actuator", "thruster.t2")])
    np.testing.assert_array_equal(s.matrix, [[0, 1]])
    assert 0 < s.gain[0, 0] and "rtol" in s.why[0][0]
    gis = gis_bank()
    with pytest.raises(IsolationError, match=r"plant.inputs: 'thruster.t1'"):
        structural_signature(gis, [FaultEntryPoint("T1", "actuator", "thruster.t1")],
                             plant=observer("p", OUTS, INS[1:]))
    with pytest.raises(IsolationError, match="unknown fault name 'Thruster9Open'"):
        fault_entry_point("Thruster9Open")
    with pytest.raises(IsolationError, match=r"T\.kind"):
        FaultEntryPoint("T", "valve", "thruster.t1")


# ---------------------------------------------------------------- choice and isolability


@pytest.fixture
def lecture(tmp_path) -> tuple[Signature, Signature, object]:
    p3, p4 = tmp_path / "sig3.tsv", tmp_path / "sig4.tsv"
    p3.write_text(LECTURE_3RES)
    p4.write_text(LECTURE_4RES)
    return read_lecture_signature(p3), read_lecture_signature(p4), p3


def test_lecture_four_residuals_cannot_separate_open_faults(lecture) -> None:
    _, s4, _ = lecture
    assert s4.faults == THRUSTER_FAULTS
    choice = choose_residual_set(s4)
    assert not choice.isolable
    assert choice.non_isolable_pairs == (("Thruster2Open", "Thruster4Open"),)
    assert choice.undetectable == ()
    # The unavoidable defect kept, with the fewest residuals: r1 and r4 separate the rest.
    assert choice.signature.residuals == ("r1", "r4")
    report = isolability_report(s4)
    assert ("**Thruster2Open** and **Thruster4Open** cannot be told apart: same residuals "
            "fire (r2, r4)") in report
    assert "No subset isolates every fault" in report


def test_lecture_three_residuals_are_all_needed(lecture) -> None:
    s3, s4, _ = lecture
    choice = choose_residual_set(s3)
    assert choice.isolable and choice.indices == (0, 1, 2) and choice.min_distance == 1
    # Four faults need three binary residuals (two give only three nonzero patterns). Pooling
    # both tables, the chooser finds three whose rows differ in two residuals, not one.
    pooled = Signature(np.hstack([s3.matrix, s4.matrix]), s3.faults,
                       ("a1", "a2", "a3", "b1", "b2", "b3", "b4"))
    both = choose_residual_set(pooled)
    assert both.isolable and len(both.indices) == 3 and both.min_distance == 2
    assert brute_force(pooled.matrix) == (3, 2)
    assert "None: every pair of rows differs" in isolability_report(pooled)


def brute_force(M: np.ndarray) -> tuple[int, int] | None:
    """(size, best min distance) of the smallest isolating subsets, or None."""
    nf, nr = M.shape
    for k in range(1, nr + 1):
        dists = []
        for ix in itertools.combinations(range(nr), k):
            sub = M[:, ix]
            if sub.any(axis=1).all() and len({tuple(r) for r in sub}) == nf:
                dists.append(min((int(np.sum(sub[a] != sub[b]))
                                  for a, b in itertools.combinations(range(nf), 2)), default=k))
        if dists:
            return k, max(dists)
    return None


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 5).flatmap(lambda nf: st.integers(1, 6).flatmap(
    lambda nr: st.lists(st.lists(st.integers(0, 1), min_size=nr, max_size=nr),
                        min_size=nf, max_size=nf))))
def test_chooser_is_minimal_and_maximises_distance(rows) -> None:
    M = np.array(rows, dtype=np.int8)
    choice = choose_residual_set(M)
    ref = brute_force(M)
    assert choice.isolable == (ref is not None)
    if ref is not None:
        assert (len(choice.indices), choice.min_distance) == ref
        sub = M[:, list(choice.indices)]
        assert len({tuple(r) for r in sub}) == M.shape[0] and sub.any(axis=1).all()
    else:
        assert choice.non_isolable_pairs or choice.undetectable


def test_chooser_greedy_beyond_exhaustive_limit() -> None:
    # 14 residuals: 4 copies of the lecture's 3-residual table plus two all-zero columns.
    base = np.array([[1, 1, 0], [0, 1, 0], [0, 1, 1], [1, 0, 1]])
    M = np.hstack([base] * 4 + [np.zeros((4, 2), int)])
    choice = choose_residual_set(M)
    assert choice.search == "greedy" and choice.isolable
    sub = M[:, list(choice.indices)]
    assert len(choice.indices) == 3 and len({tuple(r) for r in sub}) == 4
    twins = np.hstack([M, np.zeros((4, 1), int)])
    twins[3] = twins[0]
    bad = choose_residual_set(twins)
    assert not bad.isolable and bad.non_isolable_pairs == (("f1", "f4"),)


def test_report_explains_undetectable_and_shared_entry_point() -> None:
    bank = dos_bank()
    points = [fault_entry_point(f) for f in ("Thruster2Open", "Thruster2Closed")]
    points.append(FaultEntryPoint("Gyro4Null", "output", "gyro.g4"))  # read by no observer
    s = structural_signature(bank, points)
    report = isolability_report(s, title="DOS bank")
    assert report.startswith("# DOS bank\n")
    assert "both act on `thruster.t2`" in report
    assert "**Gyro4Null**: no residual responds (all-zero row): r1: does not read output " \
           "gyro.g4" in report
    assert "| Thruster2Open | 0 | 1 | 0 |" in report


# ------------------------------------------------------------------------------ decisions


def test_isolate_signature_on_hand_made_alarms() -> None:
    sig = Signature(np.array([[1, 1, 0], [0, 1, 1], [1, 0, 1], [1, 0, 1]]),
                    ("A", "B", "C", "C2"), ("r1", "r2", "r3"))
    alarms = np.array([[[0, 0, 0], [1, 1, 0], [0, 1, 1], [0, 1, 0], [1, 0, 1], [1, 1, 1]]],
                      dtype=bool)
    out = isolate_signature(alarms, sig.subset([0, 1, 2]))
    # none, exact A, exact B, one bit from A and B (tie), C = C2 (identical rows), all on.
    np.testing.assert_array_equal(out, [[NO_ALARM, 0, 1, AMBIGUOUS, AMBIGUOUS, AMBIGUOUS]])
    three = Signature(sig.matrix[:3], sig.faults[:3], sig.residuals)
    np.testing.assert_array_equal(isolate_signature(alarms[0], three), [-1, 0, 1, -2, 2, -2])
    np.testing.assert_array_equal(
        isolate_signature(np.array([[1, 0, 0]], bool), three, max_distance=0), [AMBIGUOUS])
    np.testing.assert_array_equal(
        isolate("signature", alarms=alarms, signature=three), isolate_signature(alarms, three))
    with pytest.raises(IsolationError, match="alarms: 2 residuals"):
        isolate_signature(np.zeros((4, 2), bool), three)


@pytest.mark.parametrize("k", [1, 4, 9, 16, 17])
def test_isolate_signature_is_the_nearest_row_whatever_the_number_of_residuals(k) -> None:
    # Up to 16 residuals the decision of every alarm pattern is tabulated once; beyond, each
    # sample is matched directly. Both against a plain loop over samples and rows.
    rng = np.random.default_rng(k)
    M = rng.integers(0, 2, (5, k)).astype(bool)
    M[4] = M[3]  # two identical rows: always ambiguous
    alarms = rng.random((3, 40, k)) < 0.3
    alarms[0, :5] = False
    for max_distance in (None, 1):
        out = isolate_signature(alarms, M.astype(int), max_distance=max_distance)
        for r, t in np.ndindex(alarms.shape[:2]):
            d = (alarms[r, t] != M).sum(axis=1)
            best = np.flatnonzero(d == d.min())
            if not alarms[r, t].any():
                want = NO_ALARM
            elif best.size > 1 or (max_distance is not None and d.min() > max_distance):
                want = AMBIGUOUS
            else:
                want = int(best[0])
            assert out[r, t] == want, (r, t)


def test_isolate_voting_on_hand_made_residuals() -> None:
    rng = np.random.default_rng(0)
    r = 0.1 * rng.normal(size=(2, 100, 3))
    r[0, 40:60, 2] += 3.0
    r[1, 10:30, 0] -= 2.0
    r[1, 80:, :] = np.nan  # run stopped
    w = 5
    out = isolate_voting(r, w)
    # Reference: explicit windowed sums of squares.
    ref = np.empty((2, 100), int)
    for k in range(2):
        for t in range(100):
            seg = r[k, max(0, t - w + 1): t + 1]
            ref[k, t] = -1 if np.isnan(r[k, t]).any() else int(np.argmax(np.nansum(seg**2, 0)))
    np.testing.assert_array_equal(out, ref)
    assert (out[0, 44:60] == 2).all() and (out[1, 14:30] == 0).all()
    assert (out[1, 80:] == NO_ALARM).all()
    mapped = isolate_voting(r, w, residual_to_fault=[5, -1, 7])
    assert (mapped[0, 44:60] == 7).all() and (mapped[1, 14:30] == 5).all()
    alarms = np.zeros((2, 100), bool)
    alarms[0, 50] = True
    gated = isolate("voting", r=r, window=w, alarms=alarms)
    assert gated[0, 50] == 2 and (np.delete(gated.ravel(), 50) == NO_ALARM).all()
    with pytest.raises(IsolationError, match="window"):
        isolate_voting(r, 0)
    with pytest.raises(IsolationError, match="method: expected one of"):
        isolate("majority", r=r)


# ------------------------------------------------------------------------- bands, tables


def test_simulated_signature_per_fault_onset_and_fraction() -> None:
    band = Band(np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    r = np.zeros((4, 50, 2))
    r[:3, 10, 0] = 2.0  # before fault B's onset, after fault A's
    r[:1, 40, 1] = -2.0  # one run of four
    sig = simulated_signature({"A": r, "B": r}, band, {"A": 5, "B": 20})
    np.testing.assert_array_equal(sig.matrix, [[1, 0], [0, 0]])
    np.testing.assert_allclose(sig.gain, [[0.75, 0.25], [0.0, 0.25]])
    loose = simulated_signature({"A": r}, band, 0, min_fraction=0.25, residual_names=["x", "y"])
    assert loose.residuals == ("x", "y") and loose.matrix.tolist() == [[1, 1]]
    with pytest.raises(IsolationError, match=r"onset\['A'\]: 50 outside"):
        simulated_signature({"A": r}, band, 50)


def test_signatures_tsv_is_one_long_table(lecture) -> None:
    s3, _, path = lecture
    structural = Signature(np.array([[1, 0], [1, 0], [0, 1]]),
                           ("Thruster2Open", "Thruster2Closed", "Gyro1Null"), ("r1", "r2"))
    sim = Signature(np.array([[1, 1], [0, 1]]), ("Thruster2Open", "Gyro1Null"), ("r1", "r2"))
    design = SimpleNamespace(detector=SimpleNamespace(name="thruster"), structural=structural,
                             simulated=sim)
    text = signatures_tsv([design], {"thruster": str(path)})
    lines = [ln.split("\t") for ln in text.splitlines()]
    assert lines[0] == ["detector", "source", "fault_case", "residual", "responds"]
    assert all(len(ln) == 5 for ln in lines)
    rows = {(src, f, r): v for _, src, f, r, v in lines[1:]}
    assert len(rows) == 6 + 4 + 12  # 3 × 2 structural, 2 × 2 simulated, 4 × 3 lecture
    assert rows[("structural", "Thruster2Closed", "r1")] == "1"
    assert rows[("simulated", "Gyro1Null", "r1")] == "0"
    assert [rows[("lecture", "Thruster2Open", r)] for r in ("r1", "r2", "r3")] == ["1", "1", "0"]
    np.testing.assert_array_equal(s3.matrix, [[1, 1, 0], [0, 1, 0], [0, 1, 1], [1, 0, 1]])


def test_a_sensor_frozen_at_zero_is_reported_as_the_null_fault_it_reads_as() -> None:
    # Simulated on the plant: the reading frozen at the onset is the quantised rate there,
    # and wherever it is exactly 0 the faulty telemetry is the null gyro's bit for bit.
    root = Path(__file__).resolve().parents[1]
    cfg = config.load(root / "config" / "config.yaml", root / "config" / "test.yaml")
    st = Study.of(cfg)
    onset_s, runs = 60.0, range(6)
    tel = {f: simulate_scenario(st, "tune", Fault(f, onset_s), runs)
           for f in ("Gyro1Null", "Gyro1Const")}
    k0 = Fault("Gyro1Const", onset_s).onset_sample(float(cfg["ts"]))
    g1 = signals.index("gyro.g1")
    frozen = tel["Gyro1Const"].data[:, k0, g1]
    zero = frozen == 0.0
    assert zero.any() and not zero.all()  # both kinds of run in six (the quantum is 1″)
    after = slice(k0, int(min(tel["Gyro1Const"].n_valid.min(), tel["Gyro1Null"].n_valid.min())))
    for r in np.flatnonzero(zero):
        np.testing.assert_array_equal(tel["Gyro1Const"].data[r, after, g1],
                                      tel["Gyro1Null"].data[r, after, g1])
    got = identical_readings(["Gyro1Null", "Gyro1Drift", "Gyro1Const"],
                             {f: t.data for f, t in tel.items()}, k0)
    assert got == (("Gyro1Const", "Gyro1Null", int(zero.sum()), 6),)
    assert identical_readings(["Gyro1Drift", "Gyro1Const"], {}, k0) == ()
