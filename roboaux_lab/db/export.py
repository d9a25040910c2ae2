"""Export the store to CSV or Parquet: every table as it is, plus the tidy ``curves`` and ``runs`` frames.

Tables are streamed in chunks (the metrics table can hold millions of rows). Parquet columns get
types from the table definitions, so a chunk that happens to be all NULL cannot change a column's type.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd
from sqlalchemy import BigInteger, Boolean, DateTime, Double, Float, Integer, SmallInteger, Table, select

from roboaux_lab.db import frames
from roboaux_lab.db.engine import check_schema, display_name, make_engine, resolve_url
from roboaux_lab.db.models import Base

FORMATS = ("csv", "parquet")
TABLES = ("studies", "jobs", "study_jobs", "attempts", "metric_keys", "metrics", "episodes", "artifacts")
_CHUNK_ROWS = 200_000


def export(db: str | None, out: Path, fmt: str) -> list[Path]:
    """Write each table and the ``curves``/``runs`` frames to ``out/<name>.<fmt>``.

    Args:
        db: Database URL or path; None for the default.
        out: Folder to write into (created if missing).
        fmt: "csv" or "parquet".

    Returns:
        The files written.

    Raises:
        ValueError: Unknown format, or parquet without pyarrow installed.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; valid: {', '.join(FORMATS)}")
    if fmt == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ValueError("parquet export needs pyarrow: pip install pyarrow") from None
    url = resolve_url(db)
    engine = make_engine(url, readonly=True)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    try:
        with engine.connect() as conn:  # one read snapshot for all tables
            check_schema(conn, display_name(url))
            for name in TABLES:
                table = Base.metadata.tables[name]
                chunks = pd.read_sql(
                    select(table), conn, chunksize=_CHUNK_ROWS, dtype_backend="numpy_nullable"
                )
                written.append(_write(chunks, out / f"{name}.{fmt}", fmt, table))
    finally:
        engine.dispose()
    for name, frame in (("curves", frames.curves(db=url)), ("runs", frames.runs(db=url))):
        written.append(_write([frame], out / f"{name}.{fmt}", fmt, None))
    return written


def _write(chunks: Iterable[pd.DataFrame], path: Path, fmt: str, table: Table | None) -> Path:
    tmp = path.with_name(path.name + ".part")  # a half-written export never looks complete
    writer: Any = None
    first = True
    for chunk in chunks:
        if fmt == "csv":
            chunk.to_csv(tmp, mode="w" if first else "a", header=first, index=False)
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq

            schema = _arrow_schema(table) if table is not None else None
            batch = pa.Table.from_pandas(chunk, schema=schema, preserve_index=False)
            if schema is not None:  # pandas metadata would restore a chunk's object dtypes on read
                batch = batch.replace_schema_metadata(None)
            if writer is None:
                writer = pq.ParquetWriter(tmp, batch.schema)
            writer.write_table(batch)
        first = False
    if writer is not None:
        writer.close()
    if first and table is not None:  # an empty table still gets a file with its header
        empty = pd.DataFrame({c.name: [] for c in table.columns})
        return _write([empty], path, fmt, table)
    tmp.replace(path)
    return path


def _arrow_schema(table: Table) -> Any:
    import pyarrow as pa

    def arrow_type(t: Any) -> Any:
        if isinstance(t, Boolean):
            return pa.bool_()
        if isinstance(t, Integer | BigInteger | SmallInteger):
            return pa.int64()
        if isinstance(t, Double | Float):
            return pa.float64()
        if isinstance(t, DateTime) or isinstance(getattr(t, "impl", None), DateTime):
            return pa.timestamp("us", tz="UTC")
        return pa.string()

    return pa.schema([pa.field(c.name, arrow_type(c.type), nullable=True) for c in table.columns])
