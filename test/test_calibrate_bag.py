"""`hexapod calibrate` on bags: the committed sample campaign gives the committed numbers; a
truncated or damaged bag gives a clear error and the results of the steps complete in it."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG, VENV_BIN
from hexapod_ros.bag.campaign_reader import read_campaign
from hexapod_ros.bag.store import BagWriter
from hexapod_ros.core.errors import BagError
from hexapod_ros.core.model.calibrated_model import load_calibrated

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "bags" / "sample-campaign"
COMMITTED_JSON = ROOT / "bags" / "sample-campaign-calibration.json"
COMMITTED_MODEL = ROOT / "bags" / "sample-campaign-calibrated.yaml"


def _calibrate(*args: str, cwd: Path) -> tuple[int, dict]:
    res = subprocess.run([str(VENV_BIN / "hexapod"), "calibrate", *args, "--json"], capture_output=True, text=True,
                         timeout=120, cwd=cwd)
    assert res.stdout.strip(), res.stderr[-2000:]
    return res.returncode, json.loads(res.stdout.strip().splitlines()[-1])


def test_the_sample_bag_reprocessed_gives_the_committed_numbers(tmp_path: Path) -> None:
    code, out = _calibrate(str(SAMPLE), "--out", str(tmp_path / "cal.yaml"), "--report", str(tmp_path / "report"),
                           "--truth", str(CONFIG / "as_built_sim.yaml"), cwd=tmp_path)
    assert code == 0, out.get("errors")
    ref = json.loads(COMMITTED_JSON.read_text())
    for key in ("best_method", "poses"):
        assert out[key] == ref[key]
    for name, acc in ref["accuracy"].items():
        assert out["accuracy"][name]["position_rms_mm"] == pytest.approx(acc["position_rms_mm"], abs=1e-4)
    for table in ("table2_base_joint_errors", "table3_platform_joint_errors"):
        got = [r["error_mm"] for r in out["direct"][table]]
        assert np.allclose(got, [r["error_mm"] for r in ref["direct"][table]], atol=1e-4)
    assert np.allclose(out["direct"]["actuators"]["offset_mm"], ref["direct"]["actuators"]["offset_mm"], atol=1e-4)
    # the targets, on the sample (default tracker noise; 23 identification and 8 validation poses)
    assert out["accuracy"]["direct"]["position_rms_mm"] <= 0.03
    assert out["accuracy"][out["best_method"]]["position_rms_mm"] <= 0.02
    assert out["accuracy"]["before (nominal model)"]["position_rms_mm"] > 1.0
    assert out["analysis_s"] <= 10.0
    # the written geometry is the committed one, and every loader reads it
    mine, theirs = load_calibrated(tmp_path / "cal.yaml"), load_calibrated(COMMITTED_MODEL)
    assert np.allclose(mine.geometry.base_joints, theirs.geometry.base_joints, atol=1e-9)
    assert np.allclose(mine.actuators.gain, theirs.actuators.gain, atol=1e-9)
    report = (tmp_path / "report" / "report.md").read_text()
    assert "Table 4" in report and "pose_errors.png" in report and (tmp_path / "report" / "pose_errors.png").stat().st_size


def _multi_chunk_copy(src: Path, dst: Path, every: int = 40) -> int:
    """The sample's messages rewritten in small chunks (as a long live run writes them)."""
    from rosbags.highlevel import AnyReader

    from hexapod_ros.bag.store import make_typestore

    store = make_typestore()
    n = 0
    with AnyReader([src], default_typestore=store) as reader, BagWriter(dst, store) as w:
        for c in reader.connections:
            w.add_topic(c.topic, c.msgtype)
        for c, t, raw in reader.messages():
            w.write(c.topic, t, raw)
            n += 1
            if n % every == 0:
                w.writer.storage.close_chunk()  # type: ignore[attr-defined]
    return n


def _offset_of_step(mcap: Path, step: str) -> int:
    """The byte offset of the first chunk whose messages start after step `step` started (a cut there
    keeps every step before it whole)."""
    from mcap.reader import make_reader

    started = next(e.stamp for e in read_campaign(SAMPLE).events if e.step == step and e.event == "started")
    with open(mcap, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return min(c.chunk_start_offset for c in summary.chunk_indexes if c.message_start_time > started * 1e9)


def test_a_truncated_bag_gives_the_results_of_its_complete_steps(tmp_path: Path) -> None:
    bag = tmp_path / "cut"
    _multi_chunk_copy(SAMPLE, bag)
    mcap = next(bag.glob("*.mcap"))
    raw = mcap.read_bytes()
    cut = _offset_of_step(mcap, "accuracy_check") + 3000  # the crash, in the accuracy check's first chunks
    mcap.write_bytes(raw[:cut])  # the end of the file and the summary gone
    (bag / "metadata.yaml").unlink()
    data = read_campaign(bag)
    assert data.partial and "damaged or incomplete" in data.warnings[0] and "torn" in data.warnings[0]
    full = read_campaign(SAMPLE)
    assert 0 < len(data.poses) < len(full.poses)
    code, out = _calibrate(str(bag), "--out", str(tmp_path / "cut.yaml"), cwd=tmp_path)
    assert code == 3  # partial
    assert "accuracy_check" in out["errors"] or out["accuracy"]["direct"]["poses"] < 8
    assert out["direct"]["table2_base_joint_errors"]  # the base joints were complete before the cut


def test_the_committed_sample_cut_at_60_percent_gives_the_steps_before_the_cut(tmp_path: Path) -> None:
    """Issue 29 §5: the sample as committed (its own chunks, compressed, closed every second), cut at 60 %: the
    steps completed before the cut give their results, exit 3 (a partial result), never 2."""
    bag = tmp_path / "cut60"
    shutil.copytree(SAMPLE, bag)
    mcap = next(bag.glob("*.mcap"))
    raw = mcap.read_bytes()
    mcap.write_bytes(raw[: int(0.6 * len(raw))])
    (bag / "metadata.yaml").unlink()
    full, data = read_campaign(SAMPLE), read_campaign(bag)
    assert data.partial and "damaged or incomplete" in data.warnings[0]
    assert data.steps_completed == full.steps_completed[: len(data.steps_completed)]  # the steps before the cut
    assert set(data.steps_completed) < set(full.steps_completed) and "accuracy_check" in data.steps_completed
    assert 0 < len(data.continuous) < len(full.continuous)  # the cut is in the ISO tests' samples
    code, out = _calibrate(str(bag), "--out", str(tmp_path / "cut60.yaml"), cwd=tmp_path)
    assert code == 3, out
    assert out["direct"]["table2_base_joint_errors"]  # the first steps were complete before the cut


def test_a_damaged_or_foreign_file_is_refused_clearly(tmp_path: Path) -> None:
    bag = tmp_path / "damaged"
    _multi_chunk_copy(SAMPLE, bag)
    mcap = next(bag.glob("*.mcap"))
    raw = bytearray(mcap.read_bytes())
    mid = len(raw) // 2
    raw[mid: mid + 4000] = b"\x00" * 4000
    mcap.write_bytes(bytes(raw))
    data = read_campaign(bag)  # up to the damage
    assert data.warnings and "damaged" in data.warnings[0] and data.poses
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk.mcap").write_bytes(b"not a bag at all" * 100)
    with pytest.raises(BagError, match="no readable"):
        read_campaign(junk)
    code, out = _calibrate(str(junk), cwd=tmp_path)
    assert code == 2 and "no readable" in out["error"]
    code, out = _calibrate(str(tmp_path / "missing"), cwd=tmp_path)
    assert code == 2 and "does not exist" in out["error"]
    shutil.rmtree(junk)


def test_an_existing_model_is_not_replaced_without_force(tmp_path: Path) -> None:
    """Issue 29 §5: `hexapod calibrate BAG` with BAG-calibrated.yaml there (the default output, or --out) exits 2
    naming the file, before any work, and leaves it as it was; --force replaces it."""
    import shutil

    bag = tmp_path / "sample-campaign"
    shutil.copytree(SAMPLE, bag)
    model = tmp_path / "sample-campaign-calibrated.yaml"
    model.write_text("# the model in use\n")
    code, out = _calibrate(str(bag), cwd=tmp_path)
    assert code == 2 and str(model) in out["error"] and "--force" in out["error"], out
    assert model.read_text() == "# the model in use\n"
    res = subprocess.run([str(VENV_BIN / "hexapod"), "calibrate", str(bag), "--out", str(model)], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    assert res.returncode == 2 and str(model) in res.stderr and len(res.stderr.strip().splitlines()) == 1
    code, out = _calibrate(str(bag), "--force", cwd=tmp_path)
    assert code == 0 and load_calibrated(model).actuators.gain.any()
