"""Replay: flashbax's item buffer, a pure functional ring buffer (init / add / sample).

We use a maintained library rather than our own: its state is a pytree (so it lives in the
training state, is saved by checkpoints and vmaps over populations) and sampling is uniform
over the filled part.
"""

from __future__ import annotations

from typing import Any

import flashbax


def make_replay(config: Any):
    """An item buffer holding ``config.replay_capacity`` transitions (anything with the Config's
    ``replay_capacity`` and ``batch_size``); adds come in batches of ``num_envs``; samples are
    ``batch_size`` transitions drawn uniformly."""
    return flashbax.make_item_buffer(
        max_length=config.replay_capacity,
        min_length=min(config.batch_size, config.replay_capacity),
        sample_batch_size=config.batch_size,
        add_sequences=False,
        add_batches=True,
    )
