"""recorder: records the run's topics to bags/<run-id>/ (rosbag2 layout, metadata version 9, MCAP).

Parameters: `topics` (the run's topics by default), `bag_dir` ("bags"), `run_id` ("" = run-<UTC time>).
Topics are subscribed as they appear, with their publishers' type and QoS (latched topics such as
the guard's safety state are received with TRANSIENT_LOCAL, so their last message is in the bag).
Messages are written as received (serialized CDR, receive time as the bag timestamp), our own
types registered in the file. SIGINT closes the bag cleanly (metadata.yaml, MCAP summary); after
SIGKILL every complete chunk is on disk (a chunk closes at 1 MiB or when 1 s old, with its CRC) and
`hexapod bag-recover DIR` rebuilds the bag.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hexapod_ros import names
from hexapod_ros.bag.store import BagWriter
from hexapod_ros.core.errors import BagError, ConfigurationError, HexapodError
from hexapod_ros.nodes.common import run_node
from hexapod_ros.nodes.parameters import declare_table, print_help_and_exit
from hexapod_ros.nodes.tables import RECORDER_TABLE


def get_message(type_name: str) -> Any:
    """The Python class of a ROS type name 'pkg/msg/Type'."""
    import importlib

    parts = type_name.split("/")
    if len(parts) != 3:
        raise ConfigurationError(f"not a message type name: {type_name}")
    return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])


class Recorder(Node):
    """Thin ROS shell over hexapod_ros.bag.store.BagWriter."""

    def __init__(self) -> None:
        super().__init__("recorder")
        unknown = declare_table(self, RECORDER_TABLE)
        if unknown:
            self.get_logger().warn(f"not parameters of the recorder (ignored): {', '.join(unknown)}")
        run_id = str(self.get_parameter("run_id").value) or time.strftime("run-%Y%m%d-%H%M%S", time.gmtime())
        if "/" in run_id or run_id in (".", ".."):
            raise ConfigurationError(f"run_id '{run_id}' must be a plain directory name")
        self.path = Path(str(self.get_parameter("bag_dir").value)) / run_id
        # fully qualified: a relative name is in this node's namespace, and the bag names what was recorded
        self._topics = []
        for t in self.get_parameter("topics").value:
            try:
                self._topics.append(self.resolve_topic_name(str(t)))
            except RuntimeError as exc:  # rclpy's RCLError for a name that is not a topic name
                raise ConfigurationError(f"topics: '{t}' is not a valid topic name ({exc})") from None
        try:
            self.bag = BagWriter(self.path, compression=str(self.get_parameter("compression").value))
        except BagError as exc:
            raise ConfigurationError(str(exc)) from None
        self._subs: dict[str, Any] = {}
        self._diag = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, 10)
        self.create_timer(0.5, self._discover)
        self.create_timer(0.25, self._flush_due)  # a chunk closes when 1 s old even if nothing else arrives
        self.create_timer(2.0, self._publish_diagnostics)
        self._discover()
        self.get_logger().info(f"recording {len(self._topics)} topics to {self.path}")

    def _discover(self) -> None:
        known = dict(self.get_topic_names_and_types())
        for topic in self._topics:
            if topic in self._subs or topic not in known:
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                # known only through a subscriber so far: wait for a publisher, whose QoS says how to
                # subscribe (a latched topic subscribed VOLATILE would never get its last state)
                continue
            type_name = known[topic][0]
            try:
                msg_cls = get_message(type_name)
                self.bag.add_topic(topic, type_name)
            except (HexapodError, AttributeError, ModuleNotFoundError) as exc:
                self.get_logger().error(f"cannot record {topic} ({type_name}): {exc}")
                self._subs[topic] = None
                continue
            latched = bool(pubs) and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
            reliable = bool(pubs) and all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            qos = QoSProfile(depth=20000,  # deep: a burst (a file import) must not be dropped
                             reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            self._subs[topic] = self.create_subscription(msg_cls, topic, self._writer_for(topic), qos, raw=True)
            self.get_logger().info(f"recording {topic} [{type_name}]" + (" (latched)" if latched else ""))

    def _flush_due(self) -> None:
        if not self.bag.closed:
            self.bag.flush_due()

    def _writer_for(self, topic: str) -> Any:
        clock = self.get_clock()

        def write(data: bytes) -> None:
            if not self.bag.closed:
                self.bag.write(topic, clock.now().nanoseconds, data)
        return write

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(name=f"hexapod/{self.get_name()}", hardware_id=str(self.path), level=DiagnosticStatus.OK,
                              message=f"recording to {self.path}")
        st.values = [KeyValue(key=t, value=str(n)) for t, n in self.bag.counts.items()]
        arr.status = [st]
        self._diag.publish(arr)

    def destroy_node(self) -> None:
        self.bag.close()
        self.get_logger().info(f"bag closed: {self.path} ({sum(self.bag.counts.values())} messages)")
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    print_help_and_exit(RECORDER_TABLE, args)
    return run_node(Recorder, "recorder", args, grace=120.0)  # closing a long bag takes its time


if __name__ == "__main__":
    raise SystemExit(main())
