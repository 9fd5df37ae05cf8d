"""Issue 28 §5: what the campaign's and the demo's step lines show: each figure with its unit and meaningful
digits (the JSON keeps full precision)."""

from __future__ import annotations

import re

from hexapod_ros.cli.human import figure, summary_line


def test_a_step_summary_reads_with_units_and_no_raw_floats() -> None:
    line = summary_line({"step": "register_station", "nests": ["nest_1", "nest_2", "nest_3"],
                         "residuals_mm": [0.004752667124991614, 0.0031, 0.00611], "rms_mm": 0.00412345678})
    assert line == "nests nest_1, nest_2, nest_3, residuals 0.0048, 0.0031, 0.0061 mm, rms 0.0041 mm"
    line = summary_line({"step": "pose_test", "poses": 150, "cube_side_mm": 318.12956542968743,
                         "cube_tilt_deg": 0.0, "sweep_share": 0.30000000000000004})
    assert line == "poses 150, cube side 318.1296 mm, cube tilt 0.000 deg, sweep share 0.3"
    assert not re.search(r"\d\.\d{6,}", line)


def test_units_by_suffix() -> None:
    assert figure("move_s", 12.3456) == "move 12.3 s"
    assert figure("tracking_um", 0.734) == "tracking 0.7 µm"
    assert figure("ok", True) == "ok True" and figure("error", "lost beam") == "error lost beam"


def test_a_group_of_figures_reads_by_the_same_rule() -> None:
    line = summary_line({"step": "designed_poses", "poses": 10, "budget_s": 600.0,
                         "indices": {"O1": 0.03934369539253526, "condition_number": 223.7016934008856, "rank": 48},
                         "tracker_time_s": 597.912})
    assert line == "poses 10, budget 600.0 s, indices (O1 0.03934, condition number 223.7, rank 48), tracker time 597.9 s"
    assert not re.search(r"\d\.\d{6,}", line)
