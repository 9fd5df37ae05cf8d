"""Pieces shared by the nodes: loading a geometry file into a kinematics model."""

from __future__ import annotations

import os
import sys
import threading
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hexapod_ros import names
from hexapod_ros.core.errors import ConfigurationError, HexapodError, ServiceUnanswered
from hexapod_ros.core.model.cell_model import CellModel, CellTemperature, load_cell_model
from hexapod_ros.resources import geometry_path

#: the frame id of the base frame (REP-103) every node stamps its base-frame data with, by default
BASE_FRAME_ID = "hexapod_base"


def sleep_on_node_clock(node: Any, seconds: float) -> None:
    """Sleep `seconds` of the node's clock: wall time normally, simulated time under use_sim_time (a
    paused /clock pauses the sleeper too). Returns early when the context shuts down."""
    from rclpy.duration import Duration
    from rclpy.exceptions import NotInitializedException

    try:
        node.get_clock().sleep_for(Duration(nanoseconds=int(seconds * 1e9)))
    except NotInitializedException:  # the context is shutting down (Ctrl-C): no more sleep
        pass


def declare_base_frame_id(node: Any) -> str:
    """The `base_frame_id` parameter (read-only; default hexapod_base): the frame id of everything the
    node stamps in the base frame. Two cells on one network each name their own (cell_a/hexapod_base)."""
    from rcl_interfaces.msg import ParameterDescriptor

    node.declare_parameter("base_frame_id", BASE_FRAME_ID, ParameterDescriptor(
        description="frame_id of the base frame in this node's messages", read_only=True))
    value = str(node.get_parameter("base_frame_id").value).strip()
    if not value:
        raise ConfigurationError("base_frame_id must not be empty")
    return value


def follow_cell_temperature(node: Any) -> CellTemperature:
    """Subscribe `node` to the cell's temperature (names.CELL_TEMPERATURE, latched or not); the
    holder to pass to load_model, so that every model the node loads scales by the newest reading."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Temperature

    holder = CellTemperature()

    def on_temperature(msg: Any) -> None:
        if np.isfinite(msg.temperature) and -50.0 <= msg.temperature <= 150.0:
            holder.value = float(msg.temperature)

    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(Temperature, names.CELL_TEMPERATURE, on_temperature, qos)
    return holder


def load_model(path: str, temperature: CellTemperature | None = None) -> CellModel:
    """The geometry file a node's `geometry_file` parameter names ('' = the nominal MOOG FCS 5000E), through
    the one loader (core.model.cell_model.load_cell_model); GeometryError on refusal."""
    return load_cell_model(geometry_path(path), temperature)


# Services: requests and answers kept deep. rclpy's default service QoS keeps the last 10 requests,
# so an eleventh waiting request (several clients, or one pipelining) was silently dropped.
SERVICE_QUEUE_DEPTH = 1000


def service_qos() -> Any:
    """The QoS of every service of the cell: reliable, volatile, the last 1000 requests kept."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SERVICE_QUEUE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


@dataclass
class CallStats:
    """Process-wide count of service requests sent again (a retry is counted and logged, never silent)."""

    calls: int = 0
    retries: int = 0
    log: list[str] = field(default_factory=list)


CALL_STATS = CallStats()
_READY_CLIENTS: weakref.WeakSet[Any] = weakref.WeakSet()  # clients matched once (a new client is matched again)
DISCOVERY_SETTLE = 0.3  # s after a new client sees the server's reply writer, for the server to see its reader


def wait_until_matched(node: Any, client: Any, timeout: float) -> bool:
    """wait_for_service, then until the server's reply writer is in this node's graph, then a short
    settle (once per client): the first answer after discovery is lost when the server has not yet
    matched the client's reply reader (rmw_fastrtps waits 100 ms for it, then drops the answer)."""
    if client in _READY_CLIENTS:
        return True
    end = time.monotonic() + timeout
    if not client.wait_for_service(timeout_sec=timeout):
        return False
    reply = "rr" + client.service_name + "Reply"  # the resolved name (a relative one carries the namespace)
    while not node.get_publishers_info_by_topic(reply, no_mangle=True):
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    time.sleep(DISCOVERY_SETTLE)
    _READY_CLIENTS.add(client)
    return True


def call_service(node: Any, executor: Any, client: Any, request: Any, timeout: float, *, idempotent: bool,
                 wait: float = 30.0, answer_timeout: float = 5.0, retries: int = 2) -> Any:
    """Send `request` once the service is matched and return its answer.

    An idempotent request (a computation, a query) that gets no answer within `answer_timeout` is
    sent again, at most `retries` times, each logged and counted in CALL_STATS. Any other request is
    sent once: no answer within `timeout` raises ServiceUnanswered saying the request may have run."""
    name = client.srv_name
    if not wait_until_matched(node, client, wait):
        raise ServiceUnanswered(f"{name} is not available (waited {wait:.0f} s)")
    CALL_STATS.calls += 1
    attempts = 1 + (retries if idempotent else 0)
    per = min(answer_timeout, timeout) if idempotent else timeout
    for k in range(attempts):
        fut = client.call_async(request)
        if await_future(fut, per, executor):
            return fut.result()
        client.remove_pending_request(fut)
        if k + 1 < attempts:
            CALL_STATS.retries += 1
            note = f"{name}: no answer within {per:.1f} s; sending the (idempotent) request again ({k + 1} of {retries})"
            CALL_STATS.log.append(note)
            node.get_logger().warning(note)
    if idempotent:
        raise ServiceUnanswered(f"{name}: no answer to {attempts} requests of {per:.1f} s each")
    raise ServiceUnanswered(f"{name}: no answer within {timeout:.0f} s; the request was sent once and may have "
                            "been carried out (it is not repeated: it is not idempotent)")


EXECUTORS = ("events", "single", "multi")


def make_executor(kind: str | None = None) -> Any:
    """The executor a node spins on: `HEXAPOD_EXECUTOR` (events | single | multi; default events).

    rclpy's experimental EventsExecutor (C++, in Jazzy's rclpy 7.1) costs a fraction of the
    SingleThreadedExecutor's CPU per message (it does not rebuild a wait set from every entity at each
    wake-up; see benchmarks/bench_executors.py for the figures on this machine). It runs callbacks one
    at a time and, in rclpy 7.1.6, does not await coroutine service callbacks: the nodes that spin on it
    have only plain callbacks that return quickly. The planner and the calibration node, whose action
    and service callbacks block for a whole motion, keep rclpy's MultiThreadedExecutor."""
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    kind = (kind or os.environ.get("HEXAPOD_EXECUTOR", "events")).strip().lower()
    if kind not in EXECUTORS:
        raise ConfigurationError(f"HEXAPOD_EXECUTOR must be one of {', '.join(EXECUTORS)}, got '{kind}'")
    if kind == "events":
        from rclpy.experimental import EventsExecutor  # type: ignore[attr-defined]

        return EventsExecutor()
    if kind == "multi":
        return MultiThreadedExecutor(num_threads=2)
    return SingleThreadedExecutor()


def _caused_by_interrupt(exc: BaseException) -> bool:
    """True when a KeyboardInterrupt is somewhere in the chain of causes of `exc`."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def spin(executor: Any, stop: threading.Event | None = None) -> None:
    """Spin until the context shuts down (or `stop` is set). rclpy 7.1.6's EventsExecutor.spin()
    processes no callbacks in this build (checked: a 0.5 s timer never fires, while spin_once runs it
    on time), so an events executor is spun by spin_once in a loop, which its shutdown() does not end:
    `stop` does; the others by their own spin(), which shutdown() ends."""
    if type(executor).__name__ != "EventsExecutor":
        executor.spin()
        return
    context = executor.context
    while context.ok() and not (stop is not None and stop.is_set()):
        executor.spin_once(timeout_sec=0.1)


class Lane:
    """A second, bare node spun by its own executor on a daemon thread: the one way a node of the cell
    keeps one job apart from the rest (a high-rate stream: the guard's setpoints, the driver's commands;
    the console's service clients, which the web server's threads wait on; the planner's and the
    launcher's state monitors, which must answer while a goal blocks the node's own callbacks).

    rclpy's executor rebuilds its wait set from every entity of its nodes at each wake-up. A 250 Hz
    subscription on a node that also carries a dozen services (its own, the parameter services,
    lifecycle) paid about 1 ms of CPU per message here, and a slow service call or a burst of
    timers delayed the stream behind it. The lane's node has no parameter services and no rosout,
    so each message costs only its own callback, and nothing else on the node waits in front of it.

    Create the lane, its entities on `lane.node`, then `start()` it; `close()` stops and destroys it.
    """

    def __init__(self, name: str, namespace: str | None = None, kind: str | None = None) -> None:
        from rclpy.node import Node

        self.node = Node(name, namespace=namespace, start_parameter_services=False, enable_rosout=False)
        kind = kind or os.environ.get("HEXAPOD_EXECUTOR", "events")
        self.executor: Any = make_executor("single" if kind == "multi" else kind)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name=name, daemon=True)
        self._stop = threading.Event()
        self._closed = False

    def start(self) -> Lane:
        self._thread.start()
        return self

    def _spin(self) -> None:
        import rclpy.utilities
        from rclpy.executors import ExternalShutdownException

        try:
            spin(self.executor, self._stop)
        except ExternalShutdownException:
            pass
        except RuntimeError:
            if rclpy.utilities.ok():
                raise

    def close(self) -> None:
        """Stop the lane's executor and destroy its node (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        done = self.executor.shutdown(timeout_sec=1.0)
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if done and not self._thread.is_alive():  # never destroy a node an executor may still hold
            self.node.destroy_node()


def lifecycle_label(node: Any) -> str:
    """A lifecycle node's state as rclpy's state machine has it ('unconfigured', 'inactive', 'active',
    'finalized', or a transition such as 'activating'; rclpy 7.1 has no public getter)."""
    return str(node._state_machine.current_state[1])


def destroy_entities(node: Any, entities: list[Any]) -> None:
    """Destroy what a lifecycle node's on_configure created (publishers, subscriptions, services, timers)."""
    for e in entities:
        kind = type(e).__name__
        if kind == "LifecyclePublisher":
            node.destroy_lifecycle_publisher(e)
        elif kind == "Publisher":
            node.destroy_publisher(e)
        elif kind == "Subscription":
            node.destroy_subscription(e)
        elif kind == "Service":
            node.destroy_service(e)
        elif kind == "Timer":
            node.destroy_timer(e)


def autostart(node: Any) -> Any:
    """A lifecycle node's `autostart` parameter, from outside its constructor (as a launch file's
    lifecycle manager would): configure, then activate. A refused configuration is a
    ConfigurationError (the node has logged why); returns the node."""
    from rclpy.lifecycle import TransitionCallbackReturn

    if not bool(node.get_parameter("autostart").value):
        return node
    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        name = node.get_name()
        node.destroy_node()
        raise ConfigurationError(f"{name}: configuration refused (see the log above)")
    if node.trigger_activate() != TransitionCallbackReturn.SUCCESS:
        name = node.get_name()
        node.destroy_node()
        raise ConfigurationError(f"{name}: activation refused (see the log above)")
    return node


def run_node(factory: Callable[[], Any], name: str, args: list[str] | None = None, grace: float = 5.0,
             executor: Callable[[], Any] | None = None) -> int:
    """The body of every node's main(): rclpy.init, build the node (a refused configuration exits 2
    with its reason), spin until Ctrl-C or shutdown, then clean up (within `grace` s, see
    exit_after_grace).

    executor: what spins the node (default make_executor(): HEXAPOD_EXECUTOR). A job that must not wait
    behind the node's callbacks runs on a Lane of the node, which the node closes in destroy_node."""
    import rclpy
    import rclpy.utilities
    from rclpy.executors import ExternalShutdownException

    from hexapod_ros.nodes import startup_done

    startup_done()
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        main_executor = (executor or make_executor)()
    except HexapodError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        _abandon_start(node)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException, SystemError) as exc:
        # Ctrl-C while the node is still being built or configured (`hexapod cell` stopped while a slow node
        # was starting): nothing has been commanded yet, a clean exit (inside a numba kernel it comes out as a
        # SystemError caused by the KeyboardInterrupt; any other SystemError is a bug)
        if isinstance(exc, SystemError) and not _caused_by_interrupt(exc):
            raise
        print(f"{name}: interrupted while starting: stopped", file=sys.stderr)
        ignore_interrupts()
        exit_after_grace(name, grace)
        _abandon_start(node)
        return 0
    main_executor.add_node(node)
    try:
        spin(main_executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemError as exc:
        # Ctrl-C landing inside a compiled (numba) kernel comes out as a SystemError whose cause is the
        # KeyboardInterrupt ("returned a result with an exception set"): a clean exit, anything else a bug
        if not _caused_by_interrupt(exc):
            raise
    except RuntimeError:
        # rclpy can fail to take a message while Ctrl-C tears the context down under load
        # (ros/joint_state_publisher#117); only then is it a clean exit
        if rclpy.utilities.ok():
            raise
    finally:
        # stopping: a second Ctrl-C (the terminal's SIGINT to the process group, then `hexapod cell`'s own to each
        # node) must not interrupt the clean-up with a traceback; exit_after_grace bounds it
        ignore_interrupts()
        exit_after_grace(name, grace)
        # order matters: stop the executor before destroying the node it spins (destroying a node under a
        # spinning executor can crash the process); the node closes its lanes the same way
        if rclpy.utilities.ok():
            rclpy.shutdown()
        main_executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
    return 0


def ignore_interrupts() -> None:
    """From now on SIGINT is ignored by this process (it is stopping already)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _abandon_start(node: Any) -> None:
    """Undo a start-up that did not reach spinning: the node (if built) destroyed, rclpy shut down."""
    import rclpy
    import rclpy.utilities

    if node is not None:
        try:
            node.destroy_node()
        except Exception as exc:  # the process ends next: say what did not close, never a traceback
            print(f"{node.get_name()}: clean-up after an unfinished start: {exc}", file=sys.stderr)
    if rclpy.utilities.ok():
        rclpy.shutdown()


def exit_after_grace(name: str, grace: float = 5.0) -> None:
    """Once a node is stopping: if its clean-up (destroying entities, the DDS participant) has not
    finished within `grace` seconds, leave anyway. A node asked to stop must stop; a rare hang in
    rclpy's or Fast DDS's tear-down under load must not keep a process of the cell alive."""
    import os

    def leave() -> None:
        sys.stderr.write(f"{name}: clean-up did not finish within {grace:.0f} s; exiting\n")
        sys.stderr.flush()
        os._exit(0)

    timer = threading.Timer(grace, leave)
    timer.daemon = True
    timer.start()


def make_action_client(node: Any, action_type: Any, name: str, **kwargs: Any) -> Any:
    """An rclpy ActionClient safe under a multi-threaded executor.

    rclpy 7.1's ActionClient sends a goal (cancel, result) request first and registers its sequence
    number afterwards; an executor thread that takes the answer in between drops it ("Ignoring
    unexpected goal response") and the caller's future never completes: seen once as a calibration
    step's "planner goal: no answer within 10 s" with one core kept busy, while the planner had
    accepted and executed the goal (ros2/rclpy#1123). Here sending and registering happen under a lock
    that handling an answer takes too.

    Its `wait_for_server` waits, besides, until the server's reply writers of the goal and result
    services are in this node's graph, then a short settle (once per client), as `wait_until_matched`
    does for a service: a goal sent at once after discovery lost its answer while the planner accepted
    and executed it (a suite run with three cells on two cores: "goal not accepted" after 20 s). A goal
    is never sent twice: it may move the platform."""
    from rclpy.action.client import ActionClient

    class _LockedActionClient(ActionClient):
        def __init__(self, *a: Any, **kw: Any) -> None:
            self._send_lock = threading.RLock()
            self._matched = False
            super().__init__(*a, **kw)

        def wait_for_server(self, timeout_sec: float | None = None) -> bool:
            end = None if timeout_sec is None else time.monotonic() + timeout_sec
            if not super().wait_for_server(timeout_sec=timeout_sec):
                return False
            if self._matched:
                return True
            base = self._node.resolve_service_name(self._action_name)
            for service in ("send_goal", "get_result"):
                reply = f"rr{base}/_action/{service}Reply"
                while not self._node.get_publishers_info_by_topic(reply, no_mangle=True):
                    if end is not None and time.monotonic() > end:
                        return False
                    time.sleep(0.05)
            time.sleep(DISCOVERY_SETTLE)
            self._matched = True
            return True

        async def execute(self, taken_data: Any) -> None:
            with self._send_lock:  # the request is registered by now
                pass
            await super().execute(taken_data)

        def send_goal_async(self, *a: Any, **kw: Any) -> Any:
            with self._send_lock:
                return super().send_goal_async(*a, **kw)

        def _cancel_goal_async(self, *a: Any, **kw: Any) -> Any:
            with self._send_lock:
                return super()._cancel_goal_async(*a, **kw)

        def _get_result_async(self, *a: Any, **kw: Any) -> Any:
            with self._send_lock:
                return super()._get_result_async(*a, **kw)

    return _LockedActionClient(node, action_type, name, **kwargs)


def set_geometry_parameter(node: Any, path: str) -> tuple[bool, str]:
    """A node's load_geometry service, its one way in: set the node's `geometry_file` parameter, whose callback
    loads, checks and swaps the geometry (or refuses it). After it the parameter names the geometry in force,
    whichever way it came. Returns (loaded, the refusal's reason)."""
    from rclpy.parameter import Parameter

    res = node.set_parameters([Parameter("geometry_file", Parameter.Type.STRING, str(path))])[0]
    return bool(res.successful), str(res.reason)


def await_future(future: Any, timeout: float, executor: Any = None) -> bool:
    """The one wait for an rclpy future (a service answer, a goal handle): True once it is done, within
    `timeout` s. With `executor`, the caller spins it while waiting (a client with no spinning thread);
    without, another thread's executor completes the future and this waits on its done callback."""
    if executor is not None:
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            executor.spin_once(timeout_sec=min(0.1, max(end - time.monotonic(), 0.0)))
        return bool(future.done())
    done = threading.Event()
    future.add_done_callback(lambda _f: done.set())
    return done.wait(timeout) or bool(future.done())


def wait_future(future: Any, timeout: float, what: str, error: type[Exception] = ServiceUnanswered, hint: str = "",
                executor: Any = None) -> Any:
    """The future's result (await_future), or `error(what: no answer within ... hint)` when it does not come."""
    if not await_future(future, timeout, executor):
        raise error(f"{what}: no answer within {timeout:.0f} s{hint}")
    return future.result()

