"""Fixtures for the node tests; the helpers themselves live in ros_helpers.py."""

import pytest

pytest.importorskip('rclpy')

from ros_helpers import ros_context  # noqa: E402,F401  (re-exported as a fixture)
