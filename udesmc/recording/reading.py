"""Reading a recording back with Rerun's own reader (:class:`rerun.chunk.RrdReader`)."""

from __future__ import annotations

import pathlib

import numpy as np

from udesmc.recording.blueprint import TIMELINE

__all__ = ["read_recording_summary", "read_scalars"]


def _chunks(path):
    from rerun.chunk import RrdReader

    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    return RrdReader(path).stream().to_chunks()


def read_recording_summary(path) -> dict[str, int]:
    """Count the rows on the ``sim_time`` timeline per entity of an ``.rrd`` file.

    Parameters
    ----------
    path : str or os.PathLike
        An ``.rrd`` file (written by :func:`write_recording`, or saved from a stream).

    Returns
    -------
    dict of str to int
        Entity path (escaped as logged, without the leading ``/``) to the number of rows
        on the ``sim_time`` timeline; entities with static data only (the scene's root,
        ``rig/base``, ``about``) map to 0. Rerun's internal entities (``__properties``)
        are left out.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    """
    counts: dict[str, int] = {}
    for chunk in _chunks(path):
        entity = chunk.entity_path.lstrip("/")
        if entity.startswith("__"):
            continue
        rows = chunk.num_rows if TIMELINE in chunk.timeline_names else 0
        counts[entity] = counts.get(entity, 0) + rows
    return counts


def read_scalars(path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Read (times in s, values) of the scalar series at ``entity`` (escaped path, no leading ``/``).

    Rows of every chunk of the entity on ``sim_time``, sorted by time.
    """
    times, values = [], []
    for chunk in _chunks(path):
        if chunk.entity_path.lstrip("/") != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        column = next((n for n in names if n.endswith("Scalars:scalars")), None)
        if column is None:
            continue
        values.append(np.concatenate(batch.column(column).to_pylist()))
        times.append(np.asarray(batch.column(TIMELINE).cast("int64").to_pylist()) * 1e-9)
    if not times:
        return np.zeros(0), np.zeros(0)
    t, v = np.concatenate(times), np.concatenate(values)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]
