"""A tiny prior configuration, so that tests of the network and the training loop run in seconds."""

from __future__ import annotations

import pytest

from catbench.prior.config import PriorConfig, TrainConfig

TINY = PriorConfig(
    hidden=16, heads=2, layers=1, decoder_hidden=32, max_lane_chunks=16, max_edge_chunks=8, max_neighbours=4
)


@pytest.fixture
def tiny_config() -> PriorConfig:
    return TINY


@pytest.fixture
def tiny_train() -> TrainConfig:
    return TrainConfig(epochs=2, batch_size=4, threads=1)
