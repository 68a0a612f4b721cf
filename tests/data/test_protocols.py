from __future__ import annotations

import dataclasses
import json

import pytest

from evo_toolkit.data.protocols import (
    PROTOCOLS,
    EvalProtocol,
    get_protocol,
    list_protocols,
    register_protocol,
)

THESIS = ("dsec_flow", "mvsec_dt1", "mvsec_dt4", "tartanair_vo", "mvsec_vo", "vector_vo")


class TestRegistry:
    def test_smoke(self):
        assert set(THESIS) <= set(list_protocols())
        for name in THESIS:
            p = get_protocol(name)
            assert p.name == name and p.notes
            assert p.key_prefix == f"test/{name}"
            json.dumps(p.to_dict())  # results-file ready

    def test_feature_flow_protocols(self):
        d = get_protocol("dsec_flow")
        assert (d.dataset, d.task, d.dt, d.dt_unit, d.window_us) == ("dsec", "flow", 100_000, "us", 100_000)
        assert d.mask == "valid" and d.crop is None and d.alignment == "none"
        assert d.dt_us() == 100_000 and len(d.split) == 7 and "thun_01_a" in d.split
        for name, dt in (("mvsec_dt1", 1), ("mvsec_dt4", 4)):
            m = get_protocol(name)
            got = (m.dataset, m.dt, m.dt_unit, m.crop, m.mask)
            assert got == ("mvsec", dt, "frames", (256, 256), "events")
            assert m.split == ("indoor_flying1", "indoor_flying2", "indoor_flying3")
            assert m.frame_range("indoor_flying1") == (314, 2199) and m.frame_range("outdoor_day1") is None
            assert m.dt_us(frame_period_us=31_250.0) == dt * 31_250

    def test_feature_vo_protocols(self):
        for name in ("tartanair_vo", "mvsec_vo", "vector_vo"):
            p = get_protocol(name)
            assert p.task == "odometry" and p.alignment == "sim3" and p.scale_from_gt
            assert p.metric_key("ate_sim3_m") == f"test/{name}/ate_sim3_m"
        assert get_protocol("mvsec_vo").split[-1] == "indoor_flying4"

    def test_metric_keys(self):
        p = get_protocol("mvsec_dt1")
        assert p.metric_key("epe") == "test/mvsec_dt1/epe"
        assert p.metric_key("epe", stage="val") == "val/mvsec_dt1/epe"
        with pytest.raises(ValueError, match="stage"):
            p.metric_key("epe", stage="eval")
        with pytest.raises(ValueError, match="metric"):
            p.metric_key("a/b")

    def test_frozen(self):
        with pytest.raises(dataclasses.FrozenInstanceError):
            get_protocol("dsec_flow").dt = 50_000  # type: ignore[misc]
        assert hash(get_protocol("mvsec_dt4")) == hash(get_protocol("mvsec_dt4"))

    def test_register(self):
        p = EvalProtocol(name="sim_flow_test_only", dataset="sim", task="flow", dt=1, dt_unit="frames",
                         crop=[64, 96], metrics=["epe"])  # type: ignore[arg-type]
        try:
            register_protocol(p)
            assert get_protocol("sim_flow_test_only").crop == (64, 96)
            with pytest.raises(ValueError, match="already registered"):
                register_protocol(p)
            register_protocol(dataclasses.replace(p, dt=2), overwrite=True)
            assert get_protocol("sim_flow_test_only").dt == 2
        finally:
            PROTOCOLS.pop("sim_flow_test_only", None)
        with pytest.raises(TypeError):
            register_protocol({"name": "x"})  # type: ignore[arg-type]

    def test_exception(self):
        with pytest.raises(ValueError, match=r"unknown evaluation protocol 'nope'.*dsec_flow"):
            get_protocol("nope")
        base = dict(name="x", dataset="sim", task="flow", dt=1, dt_unit="frames")
        for change, match in (({"name": "Bad-Name"}, "name"), ({"task": "pose"}, "task"), ({"dt": 0}, "dt"),
                              ({"dt_unit": "ms"}, "dt_unit"), ({"mask": "some"}, "mask"),
                              ({"alignment": "sim2"}, "alignment"), ({"crop": (0, 4)}, "crop"),
                              ({"window_us": -1}, "window_us"), ({"alignment": "sim3"}, "flow protocols"),
                              ({"frame_ranges": (("s", 5, 2),)}, "frame range")):
            with pytest.raises(ValueError, match=match):
                EvalProtocol(**{**base, **change})
        with pytest.raises(ValueError, match="frame_period_us"):
            get_protocol("mvsec_dt1").dt_us()
