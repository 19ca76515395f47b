"""Fixtures the process tests share."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def ray_cluster():
    """The address of a Ray cluster on this machine: a head and one worker node, one CPU
    each, stopped after the module's tests."""
    cluster_utils = pytest.importorskip("ray.cluster_utils")
    store = 200 * 1024 * 1024  # bytes per node: a smoke cell's folder is a few MB
    cluster = cluster_utils.Cluster(initialize_head=True, head_node_args={
        "num_cpus": 1, "include_dashboard": False, "object_store_memory": store})
    cluster.add_node(num_cpus=1, object_store_memory=store)
    try:
        yield cluster.address
    finally:
        cluster.shutdown()
