"""The runner's track store: struct-of-arrays, one row per live track.

Core columns belong to the runner; each stage kind owns a namespace of columns that only that
stage reads or writes. Births and deaths touch every namespace at once, so rows stay aligned.
"""

from __future__ import annotations

import numpy as np

from mifkit.stages import TrackColumns, TrackView

# carried: consecutive frames a refine stage carried the track on its refined box, without a detection
CORE = ("ids", "hits", "age", "time_since_update", "start_frame", "carried")


class TrackStore:
    def __init__(self, namespaces: tuple[str, ...]) -> None:
        self.core: dict[str, np.ndarray] = {k: np.zeros(0, dtype=np.int64) for k in CORE}
        self.columns: dict[str, TrackColumns] = {ns: {} for ns in namespaces}
        self.next_id = 1

    def __len__(self) -> int:
        return self.core["ids"].shape[0]

    def view(self) -> TrackView:
        c = self.core
        return TrackView(c["ids"], c["hits"], c["age"], c["time_since_update"], c["start_frame"],
                         self.columns.get("appearance") or None)

    def add(self, count: int, frame: int, stage_columns: dict[str, TrackColumns]) -> None:
        """Append `count` new tracks; `stage_columns[ns]` holds each namespace's new rows."""
        if count == 0:
            return
        new_core = {
            "ids": np.arange(self.next_id, self.next_id + count, dtype=np.int64),
            "hits": np.ones(count, dtype=np.int64),
            "age": np.ones(count, dtype=np.int64),
            "time_since_update": np.zeros(count, dtype=np.int64),
            "start_frame": np.full(count, frame, dtype=np.int64),
            "carried": np.zeros(count, dtype=np.int64),
        }
        self.next_id += count
        n_old = len(self)
        for k, v in new_core.items():
            self.core[k] = np.concatenate([self.core[k], v]) if n_old else v
        for ns, new in stage_columns.items():
            cols = self.columns[ns]
            if n_old == 0 or not cols:
                cols.clear()
                cols.update(new)
                continue
            if set(new) != set(cols):
                raise RuntimeError(f"{ns} stage returned columns {sorted(new)} for new tracks, "
                                   f"but its tracks hold {sorted(cols)}")
            for k, v in new.items():
                cols[k] = np.concatenate([cols[k], v])

    def keep(self, mask: np.ndarray) -> None:
        """Drop the rows where `mask` is False, in every namespace."""
        if mask.all():
            return
        for k in CORE:
            self.core[k] = self.core[k][mask]
        for cols in self.columns.values():
            for k in list(cols):
                cols[k] = cols[k][mask]
