"""The few most recently read Parquet row groups of a data worker, decoded: both trainers'
streams read rows by (shard, row group) and revisit a group while its rows are in the
shuffle buffer."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Generic, TypeVar

import pyarrow as pa

from pipelines.data.index import open_shard

Decoded = TypeVar("Decoded")


class RowGroupCache(Generic[Decoded]):
    """Row groups read with `columns` and decoded by `decode`, the `capacity` most recently
    used kept."""

    def __init__(self, decode: Callable[[pa.Table], Decoded], columns: list[str],
                 capacity: int) -> None:
        self.decode, self.columns, self.capacity = decode, columns, max(1, capacity)
        self.cached: OrderedDict[tuple[str | Path, int], Decoded] = OrderedDict()

    def get(self, path: str | Path, index: int) -> Decoded:
        """Row group `index` of shard `path`, decoded."""
        key = (path, index)
        if key in self.cached:
            self.cached.move_to_end(key)
            return self.cached[key]
        self.cached[key] = self.decode(open_shard(path).read_row_group(index,
                                                                       columns=self.columns))
        if len(self.cached) > self.capacity:
            self.cached.popitem(last=False)
        return self.cached[key]
