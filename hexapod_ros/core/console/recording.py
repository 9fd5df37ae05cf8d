"""Recording from the console: which topics a recording of the chosen signals takes, the recorder process's
arguments, and its state read back from its log (which topics it has subscribed). Without ROS: the console hands in
the topic names, how a name resolves, how many publishers a topic has, and how a process is started."""

from __future__ import annotations

import re
import signal
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from hexapod_ros.core.console.signals import check_signals
from hexapod_ros.core.errors import RequestError

BAG_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
#: the recorder's log line for each topic it subscribed ("recording /x [type]")
SUBSCRIBED = re.compile(r"recording (/\S+) \[")


def recording_topics(signals: Sequence[str], signal_topics: Mapping[str, Sequence[str]],
                     always: Sequence[str]) -> list[str]:
    """The topics a recording of `signals` takes (each signal's, then those always recorded), each once, in order."""
    check_signals(list(signals))
    topics: list[str] = []
    for s in signals:
        topics += [t for t in signal_topics[s] if t not in topics]
    return topics + [t for t in always if t not in topics]


def recorder_argv(executable: Sequence[str], bag: str, bag_dir: Path, topics: Sequence[str], namespace: str
                  ) -> list[str]:
    """The recorder's command line (hexapod_ros.nodes.recorder) into bag_dir/bag, in the console's namespace."""
    argv = [*executable, "--ros-args", "-p", f"run_id:={bag}", "-p", f"bag_dir:={bag_dir}",
            "-p", "topics:=[" + ", ".join(topics) + "]"]
    if namespace != "/":
        argv += ["-r", f"__ns:={namespace}"]
    return argv


def check_record_request(body: Mapping[str, Any], default_signals: Sequence[str]) -> tuple[str, list[str]]:
    """(bag name, signals) of a record_start command; RequestError naming the field."""
    bag = body.get("name")
    sigs = body.get("signals", list(default_signals))
    if not isinstance(bag, str) or not BAG_NAME.fullmatch(bag):
        raise RequestError(f"name must be a plain bag name (letters, digits, _ . -), got {bag!r}")
    if not isinstance(sigs, list) or not all(isinstance(s, str) for s in sigs):
        raise RequestError(f"signals must be a list of names, got {sigs!r}")
    check_signals(sigs)
    return bag, sigs


@dataclass
class Recording:
    """One recorder process into `path`."""

    name: str
    path: Path
    topics: list[str]
    proc: Any  # subprocess.Popen (poll, send_signal, wait, terminate, returncode)
    log: IO[bytes]
    since: float
    subscribed: list[str] = field(default_factory=list)

    @property
    def running(self) -> bool:
        return bool(self.proc.poll() is None)

    def status(self, resolve: Callable[[str], str], publishers: Callable[[str], int]) -> dict[str, Any]:
        """The page's view: starting (no topic subscribed yet), recording, or stopped; which topics have a publisher
        in this cell (a topic without one, such as the tracker's when it does not run, is never subscribed: the
        recording is complete when every one that has a publisher is recorded)."""
        running = self.running
        if running and len(self.subscribed) < len(self.topics):
            try:
                text = Path(self.log.name).read_text(errors="replace")
            except OSError:
                text = ""
            self.subscribed = sorted(set(SUBSCRIBED.findall(text)))
        state = ("recording" if self.subscribed else "starting") if running else "stopped"
        full = {t: resolve(t) for t in self.topics}
        present = [n for n in full.values() if publishers(n) > 0] if running else list(full.values())
        absent = [n for n in full.values() if n not in present]
        recorded = [n for n in present if n in self.subscribed]
        return {"name": self.name, "path": str(self.path), "topics": self.topics, "state": state,
                "recording_topics": self.subscribed, "published_topics": present, "absent_topics": absent,
                "complete": bool(present) and len(recorded) == len(present), "running": running,
                "exit_code": self.proc.poll(), "since": self.since}

    def stop(self, timeout: float = 30.0) -> bool:
        """SIGINT (the recorder closes the bag cleanly), then terminate after `timeout` s; True on exit status 0."""
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            self.proc.wait(5.0)
        self.log.close()
        return bool(self.proc.returncode == 0)


def start_recording(bag: str, bag_dir: Path, topics: list[str], argv: list[str],
                    spawn: Callable[[list[str], IO[bytes]], Any], current: Recording | None,
                    clock: Callable[[], float] = time.time) -> Recording:
    """A new recorder process into bag_dir/bag, its log beside the bag; refused while `current` records or when the
    bag exists."""
    if current is not None and current.running:
        raise RequestError(f"already recording into {current.path}")
    path = bag_dir / bag
    if path.exists():
        raise RequestError(f"a bag named '{bag}' exists in {bag_dir}: choose another name")
    bag_dir.mkdir(parents=True, exist_ok=True)
    log = open(bag_dir / f"{bag}.recorder.log", "wb")
    return Recording(bag, path, topics, spawn(argv, log), log, clock())
