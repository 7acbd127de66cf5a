"""A setting kind is one module and one line of the registry: a toy kind, registered so and
nothing else, is fitted by the thresholds stage, written to and read back from
``thresholds.json``, judged like the band it equals, and gets its own table."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np
import pytest
from numpy.typing import NDArray

from mexfdi import cli
from mexfdi.campaign.cells import judge_cell, simulate_cell
from mexfdi.config import Study
from mexfdi.detection import evaluation as ev
from mexfdi.detection import kinds
from mexfdi.detection.detector import load_configured
from mexfdi.detection.setting import ChannelSetting, Inputs, Tuning
from mexfdi.detection.setting_fields import json_field
from mexfdi.files import lecture
from mexfdi.files.thresholds import read_thresholds, settings


@dataclass(frozen=True)
class PeakBand(ChannelSetting):
    """``|r_i| ≤ margin · max |r_i|`` of the fault-free tuning residuals: a symmetric band."""

    kind: ClassVar[str] = "peak"
    upper: NDArray[np.float64] = json_field("vec")
    margin: float = json_field("num")

    def channel_alarms(self, channels: NDArray[np.float64], selected: Sequence[int],
                       inputs: Inputs) -> NDArray[np.bool_]:
        sel = list(selected)
        return ev.outside(channels[..., sel], -np.inf, np.concatenate((self.upper,) * 2)[sel])

    @classmethod
    def tune(cls, tuning: Tuning) -> dict[str, PeakBand]:
        flat = ev.fault_free_samples(tuning.free)
        return {"peak": cls(1.5 * np.abs(flat).max(axis=0), 1.5)}

    def describe(self) -> str:
        return f"Peak band: {self.margin:g} × the fault-free peak."


@pytest.fixture
def toy_kind(monkeypatch: pytest.MonkeyPatch) -> type[PeakBand]:
    monkeypatch.setitem(kinds.KINDS, "peak", PeakBand)  # the one line of registration
    return PeakBand


def test_fields_are_declared_once_and_read_off_in_order() -> None:
    assert "peak" not in lecture.our_settings(["Gyro1Null"])  # not registered here
    assert PeakBand.FIELDS == {"upper": "vec", "margin": "num", "text": "str"}
    assert list(ev.Band.FIELDS) == ["kind", "parameter", "lower", "upper", "text"]
    for cls in kinds.classes():  # every declared field is stored, and nothing else
        stored = {f.name for f in fields(cls) if "json" in f.metadata}
        assert stored == set(cls.FIELDS) - {"text"} == {f.name for f in fields(cls)}


def test_a_toy_kind_is_tabled_and_round_trips(toy_kind, tmp_path) -> None:
    assert lecture.our_settings(["Gyro1Null"])["peak"] == "peak"
    s = toy_kind(np.array([1.0, 2.0]), 1.5)
    back = toy_kind.from_dict(json.loads(json.dumps(s.to_dict())))
    np.testing.assert_array_equal(back.upper, s.upper)
    assert back.margin == 1.5 and s.to_dict()["kind"] == "peak"


def test_a_toy_kind_runs_through_the_thresholds_stage_and_the_judging(toy_kind, study,
                                                                      tmp_path) -> None:
    res = study / "results"
    cfg_path = res / "config.json"
    out = tmp_path / "thresholds.json"
    assert cli.main(["thresholds", "--config", str(cfg_path),
                     "--tune", str(res / "data" / "tune.parquet"),
                     "--detectors", str(res / "design" / "gyro.json"),
                     "--out-dir", str(tmp_path), "--out", str(out)]) == 0
    entry = json.loads(out.read_text())["gyro"]["settings"]["peak"]
    assert entry["kind"] == "peak" and entry["text"].startswith("Peak band")
    peak = settings(read_thresholds(out)["gyro"])["peak"]
    assert isinstance(peak, toy_kind)
    # Judged in a campaign cell, it decides as the band it is.
    cfg = json.loads(cfg_path.read_text())
    st = Study.of(cfg)
    det = load_configured(cfg, res / "design" / "gyro.json")
    cell = simulate_cell(st, st.scenario("campaign"), det.faults[0],
                         float(cfg["campaign"]["fault_times"][0]), range(4))
    band = ev.Band(-peak.upper, peak.upper)
    got, _, _ = judge_cell(det, cell, {"peak": peak, "band": band}, float(cfg["ts"]))
    for f in fields(got["peak"]):
        np.testing.assert_array_equal(getattr(got["peak"], f.name), getattr(got["band"], f.name))
