"""``truerail demo``, the main job: two campaigns through the Dagster definitions, a refused
careless export, models per campaign, the closed loop, drift; and a re-run changes nothing."""

from __future__ import annotations

import io

from service.demo import run_demo
from warehouse import Warehouse


def test_demo_end_to_end_and_rerun_is_a_noop(tmp_path):
    home = str(tmp_path / "home")
    text = io.StringIO()
    summary = run_demo(home, n_machines=2, seed=3, out=text)
    printed = text.getvalue()
    assert [r["campaign"] for r in summary["runs"]] == [1, 2]
    assert all(r["failed"] == 0 and r["succeeded"] == 2 for r in summary["runs"])
    assert sorted(summary["machines"]) == ["M001", "M002"]
    for figures in summary["machines"].values():
        assert figures["version"] == 2  # one model per campaign
        assert figures["after_rms_um"] < figures["before_rms_um"]
        assert "diagnosis" in figures
    assert len(summary["rejections"]) == 1 and "no UTC offset" in summary["rejections"][0]["reason"]
    assert summary["drift"] and "largest drift" in printed
    # the simulator's truth is printed with each effect's size, so that a miss can be set against it
    import re

    truth_lines = [ln for ln in printed.splitlines() if "simulator truth, for comparison:" in ln]
    assert len(truth_lines) == 2 and any(not ln.endswith(": none") for ln in truth_lines)
    for ln in truth_lines:
        listed = ln.split(":", 1)[1].strip()
        assert listed == "none" or all(re.search(r"\([-0-9.e]+ (urad|um|um/degC)", part) for part in listed.split("), "))
    assert sorted(r[0] for r in summary["recalibration"]) == ["M001", "M002"]

    wh = Warehouse(home)
    before = wh.sql("SELECT count(*), max(version) FROM model_versions")[1]
    again = run_demo(home, n_machines=2, seed=3, out=io.StringIO())
    assert again["runs"] == []
    assert wh.sql("SELECT count(*), max(version) FROM model_versions")[1] == before
    assert again["machines"] == summary["machines"]


def test_truth_line_marks_effects_under_the_floor_the_diagnosis_is_tested_at():
    """The demo's fleet draws thermal changes from 0.5 um/°C and Abbe errors from 5 urad, under
    issue 4's floors (1.5 um/°C, 10 urad): a miss there is set against the floor, not the
    diagnosis. Sizes at or over the floor, either sign, carry no mark."""
    from service.demo import _truth_size
    from simulator import Abbe, Periodic, Squareness, Thermal

    assert _truth_size(Thermal("YZ", 0.589)) == "0.589 um/degC, under the tested floor 1.5"
    assert _truth_size(Abbe("XY", -7.78)) == "-7.78 urad, under the tested floor 10"
    assert _truth_size(Thermal("ZY", -1.5)) == "-1.5 um/degC"
    assert _truth_size(Squareness("YZ", 60.4)) == "60.4 urad"
    assert _truth_size(Periodic("YZ", 244.0, 2.76, 0.3)) == "2.76 um, period 244 mm"
