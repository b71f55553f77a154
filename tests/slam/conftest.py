"""The slam tests' fixtures: a fast slam config (its overrides are in tests.helpers)."""

import pytest

from nidtools.config import resolve_config
from tests.helpers.slam_frames import FAST


@pytest.fixture
def fast_config():
    return resolve_config(overrides=FAST)
