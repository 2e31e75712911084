"""pytest fixtures shared by the flap-force tests."""
from __future__ import annotations

import os

import pytest

import ros_helpers

# Every test of this suite keeps DDS on loopback, whatever the caller's shell says.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


@pytest.fixture
def domain_id() -> int:
    """A ROS domain id of this test's own."""
    return ros_helpers.unique_domain_id()


@pytest.fixture
def ros_context(domain_id):
    """A private rclpy context on this test's domain, shut down afterwards."""
    context = ros_helpers.make_context(domain_id)
    yield context
    context.try_shutdown()
