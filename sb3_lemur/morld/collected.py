"""What the members of an unshared-buffer population collected, seen as one store that queries are cut from."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sb3_lemur.preferences.segments import EpisodeStore, chronological_positions


class UnionEpisodeStore:
    """Several replay buffers' transitions, stacked oldest first, as one :class:`EpisodeStore` (a snapshot).

    Each part's episode ids are shifted above the previous parts', so no segment joins two parts. Used by the
    ``shared_buffer: false`` ablation: teachers are asked about the pre-training data (once) and what every member
    collected in its own storage since, not only about the pre-training data.

    :param parts: ``(store, positions)``: a buffer and the buffer positions of its transitions to include, oldest first
    """

    observations: np.ndarray
    next_observations: np.ndarray
    actions: np.ndarray
    native_rewards: np.ndarray
    dones: np.ndarray
    timeouts: np.ndarray

    def __init__(self, parts: Sequence[tuple[EpisodeStore, np.ndarray]]):
        if not parts:
            raise ValueError("UnionEpisodeStore needs at least one (store, positions) part")
        columns = {store.n_envs for store, _ in parts}
        if len(columns) != 1:
            raise ValueError(f"the stores have different numbers of env columns {sorted(columns)}: union them per env")
        self.n_envs = columns.pop()
        fields = ("observations", "next_observations", "actions", "native_rewards", "dones", "timeouts")
        arrays: dict[str, list[np.ndarray]] = {name: [] for name in fields}
        ids, offset = [], 0
        for store, positions in parts:
            positions = np.asarray(positions, dtype=np.int64)
            for name in fields:
                arrays[name].append(getattr(store, name)[positions])
            part_ids = store.episode_ids[positions]
            if len(part_ids):
                ids.append(part_ids - part_ids.min() + offset)
                offset = int(ids[-1].max()) + 1
        for name in fields:
            setattr(self, name, np.concatenate(arrays[name]))
        self.episode_ids = np.concatenate(ids) if ids else np.zeros((0, self.n_envs), dtype=np.int64)
        self.buffer_size = len(self.observations)
        self.pos = self.buffer_size
        self.full = False

    def size(self) -> int:
        """Transitions held."""
        return self.buffer_size


def added_positions(store: EpisodeStore, copied_size: int) -> np.ndarray:
    """Positions of the transitions a buffer received after it was copied holding ``copied_size`` transitions, oldest
    first (once it has wrapped around, every transition it holds).

    :param store: the member's buffer
    :param copied_size: how many transitions it held when copied
    """
    positions = chronological_positions(store)
    if store.full:
        return positions
    return positions[copied_size:]
