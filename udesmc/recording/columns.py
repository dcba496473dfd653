"""Arrow record batches of many entities at once, for ``RecordingStream.send_record_batch``.

One block of a run holds some fifteen scalar series on one time column; sending them as
one Arrow record batch (one column per entity, tagged with Rerun's ``rerun:*`` field
metadata; the fields are built once per entity) costs a third less than one ``send_columns``
call per entity, and Rerun splits it into the same per-entity chunks
(``rerun.chunk.Chunk.from_record_batch``). The metadata keys and component names are those Rerun 0.41 itself writes for
:class:`rerun.Scalars`, :class:`rerun.Transform3D` (quaternion) and
:class:`rerun.LineStrips3D` (read back from its own files).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pyarrow as pa

__all__ = [
    "time_field",
    "time_array",
    "scalar_field",
    "quaternion_field",
    "quaternion_array",
    "strips_field",
    "strips_array",
    "batch",
]

_DATA = {
    "Scalars": ("Scalars:scalars", "rerun.components.Scalar", "rerun.archetypes.Scalars"),
    "quaternion": ("Transform3D:quaternion", "rerun.components.RotationQuat", "rerun.archetypes.Transform3D"),
    "strips": ("LineStrips3D:strips", "rerun.components.LineStrip3D", "rerun.archetypes.LineStrips3D"),
}


def _field(name: str, entity: str, kind: str, dtype: pa.DataType) -> pa.Field:
    component, component_type, archetype = _DATA[kind]
    return pa.field(
        name,
        dtype,
        metadata={
            b"rerun:kind": b"data",
            b"rerun:entity_path": ("/" + entity).encode(),
            b"rerun:component": component.encode(),
            b"rerun:component_type": component_type.encode(),
            b"rerun:archetype": archetype.encode(),
        },
    )


@lru_cache(maxsize=1024)
def time_field(timeline: str) -> pa.Field:
    """Return the field of the duration timeline column (nanoseconds)."""
    return pa.field(
        timeline, pa.duration("ns"), metadata={b"rerun:kind": b"index", b"rerun:index_name": timeline.encode()}
    )


def time_array(seconds: np.ndarray) -> pa.Array:
    """Convert times in s to a duration[ns] array (rounded to the nanosecond)."""
    ns = pa.array(np.rint(np.asarray(seconds, dtype=float) * 1e9).astype(np.int64))
    return ns.view(pa.duration("ns"))  # zero-copy; pa.array(..., type=duration) converts element-wise


@lru_cache(maxsize=1024)
def scalar_field(entity: str) -> pa.Field:
    """Return the field of a column of one scalar per row at ``entity`` (a :class:`rerun.Scalars` series)."""
    return _field(entity, entity, "Scalars", pa.float64())


@lru_cache(maxsize=1024)
def quaternion_field(entity: str) -> pa.Field:
    """Return the field of a column of one rotation (x, y, z, w) per row at ``entity`` (:class:`rerun.Transform3D`)."""
    return _field(entity, entity, "quaternion", pa.list_(pa.float32(), 4))


def quaternion_array(q: np.ndarray) -> pa.Array:
    """(N, 4) quaternions as a column of ``quaternion_field``."""
    return pa.FixedSizeListArray.from_arrays(pa.array(np.asarray(q, dtype=np.float32).ravel()), 4)


@lru_cache(maxsize=1024)
def strips_field(entity: str) -> pa.Field:
    """Return the field of a column of line strips per row at ``entity`` (:class:`rerun.LineStrips3D`)."""
    point = pa.list_(pa.field("item", pa.float32(), nullable=False), 3)
    return _field(entity, entity, "strips", pa.list_(pa.list_(pa.field("item", point, nullable=False))))


def strips_array(strips: np.ndarray) -> pa.Array:
    """(N, S, P, 3) points: N rows of S strips of P points each, as a column of ``strips_field``."""
    n, s, p, _ = strips.shape
    point_type = pa.list_(pa.field("item", pa.float32(), nullable=False), 3)
    points = pa.FixedSizeListArray.from_arrays(pa.array(np.asarray(strips, dtype=np.float32).ravel()), type=point_type)
    strip = pa.ListArray.from_arrays(
        pa.array(np.arange(n * s + 1, dtype=np.int32) * p),
        points,
        type=pa.list_(pa.field("item", point_type, nullable=False)),
    )
    return pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32) * s), strip)


def batch(fields: list[pa.Field], arrays: list[pa.Array]) -> pa.RecordBatch:
    """Build the record batch of ``fields`` (the time field first) and their arrays."""
    return pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields))
