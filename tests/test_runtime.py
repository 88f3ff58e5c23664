"""Parameter declaration shared by all nodes: descriptions, checks, integers for floats; the
rate-limited log; polled subscriptions and clock, work apart."""

import time

import pytest
import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from annvs_msgs_py.params import Param, ParameterError
from annvs_rclpy.rclpy_internals import clock_subscription, time_source
from annvs_rclpy.rosparams import declare, declare_schema
from annvs_rclpy.threads import Apart, Polled, PolledClock, take_waiting
from annvs_rclpy.throttle import Throttle


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(context=context)
    made = []

    def make(**overrides):
        n = rclpy.create_node("p", context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        made.append(n)
        return n

    yield make
    for n in made:
        n.destroy_node()
    rclpy.try_shutdown(context=context)


def test_float_parameters_take_integers(node):
    n = node(rate=500, q=[0, 1, 2])
    assert declare(n, "rate", 1000.0, "rate") == 500.0
    assert declare(n, "q", [0.5, 0.5, 0.5], "joints") == [0.0, 1.0, 2.0]
    assert n.describe_parameter("rate").description == "rate"


def test_wrong_type_or_failed_check_names_the_parameter(node):
    n = node(rate="fast", gain=-1.0, law="fuzzy")
    with pytest.raises(ParameterError, match="parameter 'rate' = 'fast'"):
        declare(n, "rate", 1000.0, "rate")
    with pytest.raises(ParameterError, match="parameter 'gain' = -1.0: expected > 0"):
        declare(n, "gain", 1.0, "gain", lambda v: v > 0, "> 0")
    with pytest.raises(ParameterError, match="parameter 'law'"):
        declare(n, "law", "jacobian", "law", lambda v: v in ("jacobian",))


def test_an_untyped_empty_list_is_the_empty_list(node):
    """``joints: []`` in a params file (or ``-p joints:=[]``) reaches rclpy untyped (NOT_SET):
    an empty list where that is valid, a ParameterError where not."""
    n = node(joints=Parameter("joints").value, q=Parameter("q").value)  # untyped, as rcl's
    assert n._parameter_overrides["joints"].type_ is Parameter.Type.NOT_SET  # noqa: SLF001
    joints = Param("joints", [], "joints", of=str)
    assert declare_schema(n, [joints]) == {"joints": []}
    assert n.describe_parameter("joints").type == Parameter.Type.STRING_ARRAY.value
    with pytest.raises(ParameterError, match="parameter 'q' = \\[\\]"):
        declare_schema(n, [Param("q", [0.0], "q", check=lambda v: len(v) == 1)])


def test_throttle_logs_once_a_period_per_kind_and_counts_the_rest():
    lines = []

    class Logger:
        def warning(self, text):
            lines.append(("warning", text))

        def error(self, text):
            lines.append(("error", text))

    log = Throttle(Logger(), period=0.2)
    for _ in range(1000):  # a flood: only the first of each kind reaches the logger
        log.warning("stale", "stale command")
        log.warning("foreign", "foreign command")
    assert lines == [("warning", "stale command"), ("warning", "foreign command")]
    time.sleep(0.25)
    log.log("stale", "stale again", "error")
    assert lines[-1] == ("error", "stale again (and 999 more since the last)")
    assert log.suppressed == {"foreign": 999}


def matched(n, pub) -> tuple[SingleThreadedExecutor, float]:
    """An executor of node n, spun until ``pub`` has a subscriber, and the tests' deadline."""
    executor = SingleThreadedExecutor(context=n.context)
    executor.add_node(n)
    end = time.monotonic() + 10
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return executor, end


def test_a_polled_subscription_is_never_served_by_the_executor_but_can_be_taken(node):
    n = node()
    served, taken = [], []
    sub = n.create_subscription(String, "polled", served.append, 10, callback_group=Polled(),
                                raw=True)
    pub = n.create_publisher(String, "polled", 10)
    executor, end = matched(n, pub)
    for k in range(5):
        pub.publish(String(data=str(k)))
    while len(taken) < 5 and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)  # it never waits on the polled subscription
        taken += take_waiting(sub)
    assert served == [] and len(taken) == 5
    executor.shutdown()


def test_a_polled_clock_moves_the_nodes_time_when_polled_and_never_wakes_the_executor(node):
    n = node(use_sim_time=True)
    clock = PolledClock(n)
    assert clock.sub is not None and clock.sub.callback_group.can_execute(clock.sub) is False
    pub = n.create_publisher(Clock, "/clock", 10)
    executor, end = matched(n, pub)
    seen = []
    for k in (1, 2, 3):  # a message waits for the poll, whatever the executor does
        pub.publish(Clock(clock=Time(sec=k)))
        time.sleep(0.05)
        executor.spin_once(timeout_sec=0.05)
        seen.append(n.get_clock().now().nanoseconds)
        while time.monotonic() < end and n.get_clock().now().nanoseconds == seen[-1]:
            clock.poll()
        seen.append(n.get_clock().now().nanoseconds)
    assert seen == [0, 1e9, 1e9, 2e9, 2e9, 3e9]
    n.set_parameters([Parameter("use_sim_time", value=False)])  # rclpy's own from here on
    clock.poll()
    assert n.get_clock().now().nanoseconds > 1e18
    executor.shutdown()


def test_a_polled_clock_made_before_sim_time_comes_on_is_the_one_the_time_source_keeps(node):
    n = node()
    clock = PolledClock(n)
    n.set_parameters([Parameter("use_sim_time", value=True)])  # as default_to_sim_time does
    assert clock.sub is not None and clock_subscription(time_source(n)) is clock.sub
    assert [s.topic_name for s in n.subscriptions] == ["/clock"]  # none made, none destroyed
    assert PolledClock(node(use_sim_time=False)).sub is None  # wall time asked for: no /clock


def test_work_apart_stops_on_request_and_its_error_ends_the_spin_on_the_executors_thread(node):
    n = node()
    ticks = []

    def ticking(stopping):
        while not stopping.wait(0.01):
            ticks.append(1)

    apart = Apart(n, "ticking", ticking)
    time.sleep(0.1)
    apart.stop()
    assert ticks and not apart.thread.is_alive()

    def failing(_stopping):
        raise ValueError("diverged")

    Apart(n, "physics", failing)
    executor = SingleThreadedExecutor(context=n.context)
    executor.add_node(n)
    with pytest.raises(RuntimeError, match="physics failed: ValueError"):
        for _ in range(100):
            executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
