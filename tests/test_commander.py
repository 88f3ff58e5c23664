"""The sim's one commander (ROS-free): identity, staleness, scaling and rejection."""

import numpy as np
import pytest

from annvs_sim.commander import Commander, CommandError

QD_MAX = np.array([1.92, 1.51, 2.40, 5.34, 5.09, 5.74])


def make(name="", graph=None):
    graph = {"aa": "/annvs_controller", "bb": "/intruder"} if graph is None else graph
    return Commander(lambda: dict(graph), QD_MAX, 0.1, name, graph_period=0.0), graph


def rejected(commander, kind, *args):
    with pytest.raises(CommandError) as err:
        commander.check(*args)
    assert err.value.kind == kind
    return str(err.value)


def test_the_first_identified_publisher_commands_and_the_others_are_rejected():
    c, graph = make()
    qd = np.full(6, 0.1)
    np.testing.assert_array_equal(c.check("aa", 1.0, 1.0, qd), qd)
    assert c.node == "/annvs_controller"
    assert "the commander is /annvs_controller" in rejected(c, "foreign", "bb", 1.0, 1.0, qd)
    rejected(c, "unidentified", "", 1.0, 1.0, qd)
    rejected(c, "unidentified", "cc", 1.0, 1.0, qd)
    del graph["aa"]  # the commander's publisher left the graph: the next one takes over
    c.check("bb", 1.0, 1.0, qd)
    assert c.node == "/intruder"
    assert c.counts == {"accepted": 2, "foreign": 1, "unidentified": 2}


def test_a_named_commander_only():
    c, _ = make("/annvs_controller")
    qd = np.zeros(6)
    rejected(c, "foreign", "bb", 1.0, 1.0, qd)  # first, but not the named one
    c.check("aa", 1.0, 1.0, qd)


def test_stale_commands_scaling_and_excessive_ones():
    c, _ = make()
    qd = np.array([3.84, 0.0, 0.0, 0.0, 0.0, 1.0])  # twice joint 1's limit
    np.testing.assert_allclose(c.check("aa", 1.0, 1.05, qd), qd / 2)  # direction kept
    rejected(c, "stale", "aa", 1.0, 1.2, qd)
    rejected(c, "stale", "aa", 1.5, 1.2, qd)  # from the future
    assert "times the joint speed limits" in rejected(c, "excessive", "aa", 1.0, 1.0,
                                                     np.full(6, 1e300))
    c.check("aa", 1.0, 1.0, QD_MAX * 9.9)
