"""Files written by the tools: CSV with full double precision, JSON metrics, parameter YAML."""
from __future__ import annotations

from collections.abc import Sequence
import json
from pathlib import Path

import numpy as np
import yaml

INTEGER_COLUMNS = frozenset({'status'})


def write_csv(path: str | Path, columns: Sequence[str], rows: np.ndarray) -> None:
    """
    Write ``rows`` under a header of ``columns``.

    Floats are written with ``repr`` (shortest round-trip text, full double precision);
    the columns in :data:`INTEGER_COLUMNS` as integers.
    """
    rows = np.asarray(rows, dtype=float).reshape(-1, len(columns))
    integer = [name in INTEGER_COLUMNS for name in columns]
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(','.join(columns) + '\n')
        for row in rows:
            stream.write(','.join(str(int(v)) if is_int else repr(float(v))
                                  for v, is_int in zip(row, integer)) + '\n')


def read_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Read a file written by :func:`write_csv`: the column names and a float array."""
    with open(path, encoding='utf-8') as stream:
        columns = stream.readline().strip().split(',')
    return columns, np.loadtxt(path, delimiter=',', skiprows=1, ndmin=2)


def write_json(path: str | Path, data: dict) -> None:
    """Write ``data`` as indented JSON (NaN is written as null)."""
    def clean(value):
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, float) and not np.isfinite(value):
            return None
        return value
    Path(path).write_text(json.dumps(clean(data), indent=2) + '\n', encoding='utf-8')


def write_yaml(path: str | Path, data: dict) -> None:
    """Write ``data`` as block-style YAML."""
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False), encoding='utf-8')
