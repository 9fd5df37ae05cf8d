"""Bad and hostile files for every loader (issue 12): each is refused with the project's error, by the
core, by every node's service and by the CLI, and nothing goes down."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CALIBRATED = ROOT / "bags" / "sample-campaign-calibrated.yaml"
NOMINAL = ROOT / "config" / "moog_5000e.yaml"


#: the inputs that once never ended (issue 25 §5): expanded to gigabytes or read forever
ENDLESS = ("alias_bomb_min", "alias_bomb_name", "dev_zero", "fifo")


def _alias_bomb(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, levels):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def rss_mb(pid: int) -> float:
    """Resident memory of process `pid`, MB (from /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return 0.0


def write_hostile_geometries(d: Path) -> dict[str, Path]:
    """name -> path of a file that no geometry loader may accept (or crash on)."""
    d.mkdir(parents=True, exist_ok=True)
    cal = CALIBRATED.read_text(encoding="utf-8")
    files: dict[str, bytes | str] = {
        "binary": bytes(range(256)) * 8,
        "empty": "",
        "yaml_list": "- 1\n- 2\n",
        "yaml_scalar": "42\n",
        "not_yaml": "units: {length: mm\nbase_joints: [",
        "deep_nesting": "[" * 5000 + "]" * 5000,
        "offset_word": cal.replace("offset:\n    leg_1: ", "offset:\n    leg_1: abc #", 1),
        "metrology_list": cal.replace("metrology:", "metrology:\n- 1\n- 2\nunused_metrology:", 1),
        "calibration_list": cal.replace("calibration:", "calibration:\n- 1\nunused_calibration:", 1),
        "units_list": NOMINAL.read_text(encoding="utf-8").replace("units:", "units: [mm]\nunused_units:", 1),
        "joint_word": NOMINAL.read_text(encoding="utf-8").replace("leg_1: [", "leg_1: [abc, ", 1),
        # billion laughs (issue 25 §5): 9 levels of 9 aliases expand to 9^9 nodes
        "alias_bomb_min": _alias_bomb() + "leg_length: {min: *a8}\n",
        "alias_bomb_name": _alias_bomb() + NOMINAL.read_text(encoding="utf-8").replace("name:", "name: *a8\nold_name:", 1),
    }
    out = {}
    for name, content in files.items():
        p = d / f"{name}.yaml"
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content, encoding="utf-8")
        out[name] = p
    out["directory"] = d
    out["missing"] = d / "no-such-file.yaml"
    out["dev_zero"] = Path("/dev/zero")  # endless, its size reads 0
    fifo = d / "fifo.yaml"
    if not fifo.exists():
        os.mkfifo(fifo)  # no writer: an open that blocks, a read that never ends
    out["fifo"] = fifo
    return out
