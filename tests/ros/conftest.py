"""Fixtures of the ROS tests: one master per test process (this process's node joins it)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from ros_kit import REASON, Master

from shared_autonomy.env import WorldTables, get_encoder, load_layout
from shared_autonomy.policy import Policy


@pytest.fixture(scope="session")
def policy_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    tables = WorldTables.of(load_layout("lab"))
    policy = Policy(get_encoder("paper").size(tables), seed=11, layout_name="lab")
    return str(policy.save(tmp_path_factory.mktemp("policy") / "pi0-lab.pt"))


@pytest.fixture(scope="session")
def ros_master(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Master]:
    """A master on a free loopback port; this process joins it as node ``shared_autonomy_tests``."""
    if REASON is not None:
        pytest.skip(str(REASON))
    from shared_autonomy.ros.node import init_node

    master = Master(Path(tmp_path_factory.mktemp("ros")) / "master.log")
    os.environ["ROS_MASTER_URI"] = master.uri
    os.environ["ROS_IP"] = "127.0.0.1"
    init_node("shared_autonomy_tests")
    yield master
    master.stop()
