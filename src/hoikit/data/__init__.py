"""Data: the sample schema every source returns, the sharded store, the synthetic data engine and
the dataset adapters."""

from .checks import check_output_dir, check_output_file, resolve_index
from .schema import FIELDS, SCHEMA_VERSION, FieldSpec, HOISample
from .store import CorruptShardError, HOIDataset, StoreWriter, read_manifest, shard_size_for, write_dataset

__all__ = ["FIELDS", "SCHEMA_VERSION", "FieldSpec", "HOISample",
           "CorruptShardError", "HOIDataset", "StoreWriter", "read_manifest", "shard_size_for", "write_dataset",
           "check_output_dir", "check_output_file", "resolve_index"]
