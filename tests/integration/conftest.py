"""Fixtures for tests that start real ROS 2 processes.

Every such test runs on its own ROS_DOMAIN_ID with discovery kept on localhost, and every process
it starts is stopped when it ends (Graph is a context manager that SIGINTs, then SIGKILLs).
"""
import itertools
import os

import pytest

from wpmec_bringup.graph import Graph, RunOptions
from wpmec_sim.config import make_config

_counter = itertools.count()


def unique_domain_id() -> int:
    """A domain in 10..99 unlikely to collide with a concurrent pytest process (pid-based)."""
    return 10 + (os.getpid() * 7 + next(_counter)) % 90


@pytest.fixture
def ros_domain(monkeypatch):
    domain = unique_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain


@pytest.fixture
def start_graph(tmp_path, ros_domain):
    """start_graph(cfg=None, names=None, executables=None, wrappers=None, node_env=None,
    **RunOptions fields) -> a started Graph, stopped at teardown."""
    graphs = []

    def start(cfg=None, names=None, executables=None, wrappers=None, node_env=None, **options):
        cfg = cfg or make_config()
        opt = RunOptions(summary_path=str(tmp_path / "summary.json"), **options)
        g = Graph(cfg, opt, tmp_path, ros_domain, executables=executables, wrappers=wrappers,
                  node_env=node_env)
        graphs.append(g)
        g.start(names)
        return g

    yield start
    for g in graphs:
        g.stop()
