"""Copy a whole store to another database (SQLite <-> PostgreSQL, SQLite -> SQLite), without loss.

Every column of every table is copied as stored: metric and episode values together with their
``value_type``/``return_type`` (so NaN, +-inf and -0.0 arrive exact), times as UTC. Ids may be
renumbered on the target (studies, attempts, metric keys, artifacts get the target's own ids) and
every reference follows: study links, ``previous_attempt_id`` chains, metrics, episodes, artifacts.
Metric keys are matched by name. Artifacts are records: the files stay where they are.

The source is read in one snapshot (REPEATABLE READ on PostgreSQL), in chunks; the target is
written in one transaction, so a copy that fails leaves the target as it was. All checks (URLs,
reachability, schema versions, an empty target) run before anything is written.

Merge (``merge=True``) copies into a non-empty store: jobs dedupe by hash, studies by name (their
job links are unioned; links new to a study of the target go after its own, in the source's order;
the target keeps its spec). A job the target already has keeps its attempts there: the source's
attempts of it are copied only if the target has none, else skipped and counted.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, Engine, Table, bindparam, func, insert, inspect, select, update
from sqlalchemy.exc import OperationalError

from roboaux_lab.db.engine import (
    check_schema,
    display_name,
    init_db,
    make_engine,
    read_revision,
    upsert_insert,
)
from roboaux_lab.db.errors import SchemaError, StoreError, StoreNotFoundError, UnreachableError
from roboaux_lab.db.models import Base
from roboaux_lab.db.urls import check_url

CHUNK_ROWS = 10_000
# in the order they are copied (references first); every table of the schema must be here
TABLES = ("metric_keys", "studies", "jobs", "study_jobs", "attempts", "metrics", "episodes", "artifacts")

Progress = Callable[[str, int, int], None]
"""Called after each chunk with (table, rows done, rows in the source's table)."""


@dataclass(frozen=True)
class CopySummary:
    """What a copy wrote; the ``*_present`` and ``skipped_*`` counts are non-zero only under merge."""

    studies: int
    jobs: int
    attempts: int
    metric_rows: int
    episodes: int
    artifacts: int
    studies_present: int = 0
    jobs_present: int = 0
    skipped_attempts: int = 0

    def line(self) -> str:
        text = (
            f"{self.studies} studies, {self.jobs} jobs, {self.attempts} attempts, "
            f"{self.metric_rows} metric rows, {self.episodes} episodes, {self.artifacts} artifacts"
        )
        if self.studies_present or self.jobs_present:
            text += (
                f"; merged into {self.studies_present} studies and {self.jobs_present} jobs already there, "
                f"skipped {self.skipped_attempts} attempts of jobs that have attempts in the target"
            )
        return text


def copy_store(
    source: str, target: str, *, merge: bool = False, progress: Progress | None = None
) -> CopySummary:
    """Copy every row of the store at ``source`` into ``target`` (created or migrated as by init_db).

    Raises:
        ValueError: A URL that is not SQLite or PostgreSQL, or the same store twice.
        StoreNotFoundError: The source SQLite file does not exist.
        SchemaError: A source not at this code's schema (newer, older or none); a target newer or
            holding foreign tables.
        StoreError: A database that cannot be reached; a non-empty target without ``merge``.
    """
    missing = set(Base.metadata.tables) - set(TABLES)
    if missing:  # a new table must be taught to this module, never silently left behind
        raise StoreError(f"db copy does not know the table(s) {', '.join(sorted(missing))}")
    src_url, dst_url = _checked_url(source, "source"), _checked_url(target, "target")
    if src_url == dst_url:
        raise ValueError(f"source and target are the same store: {display_name(src_url)}")
    src_engine = _engine(src_url, readonly=True)
    try:
        with _connect(src_engine, src_url) as src:
            if src.dialect.name == "postgresql":
                src = src.execution_options(isolation_level="REPEATABLE READ")  # one snapshot
            with src.begin():
                check_schema(src, display_name(src_url))
                _check_target(dst_url, merge)
                init_db(dst_url)
                dst_engine = _engine(dst_url, readonly=False)
                try:
                    with _connect(dst_engine, dst_url) as dst, dst.begin():
                        if not merge:
                            _refuse_non_empty(dst, dst_url)  # again, inside the write transaction
                        return _Copier(src, dst, progress).run()
                finally:
                    dst_engine.dispose()
    finally:
        src_engine.dispose()


def _checked_url(url: str, role: str) -> str:
    try:
        return check_url(url)
    except UnreachableError as exc:  # the store's own URL rules; the message says which end
        raise ValueError(f"{role} {exc}") from None


def _engine(url: str, *, readonly: bool) -> Engine:
    try:
        return make_engine(url, readonly=readonly)
    except ImportError as exc:
        raise StoreError(f"{display_name(url)}: its driver is not installed ({exc})") from None


def _connect(engine: Engine, url: str) -> Connection:
    try:
        return engine.connect()
    except OperationalError as exc:
        reason = str(exc.orig).strip().splitlines()[0] if exc.orig else str(exc)
        raise StoreError(f"cannot reach {display_name(url)}: {reason}") from None


def _check_target(url: str, merge: bool) -> None:
    """Refuse a target init_db would refuse, or a non-empty one without merge; writes nothing."""
    try:
        engine = _engine(url, readonly=True)
    except StoreNotFoundError:
        return  # a new SQLite file: init_db creates it
    try:
        with _connect(engine, url) as conn:
            where = display_name(url)
            if read_revision(conn) is None:
                tables = sorted(inspect(conn).get_table_names())
                if tables:
                    raise SchemaError(
                        f"{where} holds tables ({', '.join(tables)}) but no roboaux schema version"
                    )
                return
            check_schema(conn, where, allow_older=True)  # older: init_db migrates it
            if not merge:
                _refuse_non_empty(conn, url)
    finally:
        engine.dispose()


def _refuse_non_empty(conn: Connection, url: str) -> None:
    have = set(inspect(conn).get_table_names())
    counts = {t: conn.scalar(select(func.count()).select_from(Base.metadata.tables[t])) or 0
              for t in ("studies", "jobs", "attempts", "metric_keys") if t in have}  # fmt: skip
    if any(counts.values()):
        held = ", ".join(f"{n} {t}" for t, n in counts.items() if n)
        raise StoreError(
            f"target {display_name(url)} is not empty ({held}): copy into a new database, or merge into it"
        )


def _chunks(conn: Connection, table: Table, *order: Any) -> Iterator[list[dict[str, Any]]]:
    result = conn.execution_options(yield_per=CHUNK_ROWS).execute(select(table).order_by(*order))
    for part in result.partitions():
        yield [dict(row._mapping) for row in part]


class _Copier:
    """One copy: the source and target connections, each table's id map, and the counts."""

    def __init__(self, src: Connection, dst: Connection, progress: Progress | None) -> None:
        self.src, self.dst, self.progress = src, dst, progress
        self.t = Base.metadata.tables
        self.totals = {n: self.src.scalar(select(func.count()).select_from(self.t[n])) or 0 for n in TABLES}
        self.key_ids: dict[int, int] = {}
        self.study_ids: dict[int, int] = {}
        self.offsets: dict[int, int] = {}  # position offset of links into a study the target had
        self.skip_jobs: set[str] = set()  # jobs whose attempts the target already holds
        self.attempt_ids: dict[int, int] = {}
        self.counts = dict.fromkeys(TABLES, 0)
        self.present = {"studies": 0, "jobs": 0, "attempts": 0}

    def run(self) -> CopySummary:
        self._metric_keys()
        self._studies()
        self._jobs()
        self._copy("study_jobs", self._link_rows, conflict=["study_id", "job_hash", "arm"])
        self._attempts()
        for name in ("metrics", "episodes", "artifacts"):
            self._copy(name, self._attempt_rows)
        c, p = self.counts, self.present
        copied = (c["studies"], c["jobs"], c["attempts"], c["metrics"], c["episodes"], c["artifacts"])
        return CopySummary(*copied, p["studies"], p["jobs"], p["attempts"])

    def _tick(self, name: str, done: int) -> None:
        if self.progress is not None:
            self.progress(name, done, self.totals[name])

    def _metric_keys(self) -> None:
        names = dict(self.src.execute(select(self.t["metric_keys"].c.id, self.t["metric_keys"].c.name)).all())
        if names:
            ins = upsert_insert(self.dst, self.t["metric_keys"]).on_conflict_do_nothing(
                index_elements=["name"]
            )
            self.dst.execute(ins, [{"name": n} for n in names.values()])
        table = self.t["metric_keys"]
        target = {n: i for i, n in self.dst.execute(select(table.c.id, table.c.name)).all()}
        self.key_ids = {i: target[n] for i, n in names.items()}
        self.counts["metric_keys"] = len(names)
        self._tick("metric_keys", len(names))

    def _studies(self) -> None:
        table = self.t["studies"]
        for row in self.src.execute(select(table).order_by(table.c.id)).mappings():
            have = self.dst.scalar(select(table.c.id).where(table.c.name == row["name"]))
            if have is not None:  # merge: same name, same study; the target keeps its spec
                top = self.dst.scalar(select(func.max(self.t["study_jobs"].c.position)).where(
                    self.t["study_jobs"].c.study_id == have))  # fmt: skip
                self.study_ids[row["id"]], self.offsets[row["id"]] = have, (-1 if top is None else top) + 1
                self.present["studies"] += 1
                continue
            values = {k: v for k, v in row.items() if k != "id"}
            self.study_ids[row["id"]] = self.dst.execute(
                insert(table).returning(table.c.id), values
            ).scalar_one()
            self.counts["studies"] += 1
        self._tick("studies", self.totals["studies"])

    def _jobs(self) -> None:
        table, done = self.t["jobs"], 0
        for rows in _chunks(self.src, table, table.c.hash):
            done += len(rows)
            hashes = [r["hash"] for r in rows]
            there = set(self.dst.scalars(select(table.c.hash).where(table.c.hash.in_(hashes))))
            attempts = self.t["attempts"].c
            with_attempts = select(attempts.job_hash).where(attempts.job_hash.in_(there)).distinct()
            self.skip_jobs.update(self.dst.scalars(with_attempts) if there else ())
            new = [r for r in rows if r["hash"] not in there]
            if new:
                self.dst.execute(insert(table), new)
            self.counts["jobs"] += len(new)
            self.present["jobs"] += len(there)
            self._tick("jobs", done)

    def _attempts(self) -> None:
        """Insert with previous_attempt_id empty, then set it once every attempt has its new id."""
        table, done, chains = self.t["attempts"], 0, []
        returning = insert(table).returning(table.c.id, sort_by_parameter_order=True)
        for rows in _chunks(self.src, table, table.c.id):
            done += len(rows)
            keep = [r for r in rows if r["job_hash"] not in self.skip_jobs]
            self.present["attempts"] += len(rows) - len(keep)
            if keep:
                values = [
                    {k: v for k, v in r.items() if k != "id"} | {"previous_attempt_id": None} for r in keep
                ]
                new_ids = self.dst.execute(returning, values).scalars().all()
                for r, new_id in zip(keep, new_ids, strict=True):
                    self.attempt_ids[r["id"]] = new_id
                    if r["previous_attempt_id"] is not None:
                        chains.append((new_id, r["previous_attempt_id"]))
            self.counts["attempts"] += len(keep)
            self._tick("attempts", done)
        if chains:
            stmt = update(table).where(table.c.id == bindparam("b_id"))
            stmt = stmt.values(previous_attempt_id=bindparam("b_prev"))
            self.dst.execute(stmt, [{"b_id": i, "b_prev": self.attempt_ids[p]} for i, p in chains])

    def _link_rows(self, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        def moved(r: dict[str, Any]) -> dict[str, Any]:
            sid = r["study_id"]
            return r | {"study_id": self.study_ids[sid], "position": r["position"] + self.offsets.get(sid, 0)}

        return [moved(r) for r in rows]

    def _attempt_rows(self, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        out = []
        for r in rows:
            new_id = self.attempt_ids.get(r["attempt_id"])
            if new_id is None:
                continue  # an attempt skipped under merge
            r = {k: v for k, v in r.items() if k != "id"} | {"attempt_id": new_id}  # artifacts: new ids
            if "key_id" in r:
                r["key_id"] = self.key_ids[r["key_id"]]
            out.append(r)
        return out

    def _copy(
        self,
        name: str,
        remap: Callable[[list[dict[str, Any]]], list[dict[str, Any]]],
        conflict: list[str] | None = None,
    ) -> None:
        table, done = self.t[name], 0
        stmt: Any = insert(table)
        if conflict is not None:
            stmt = upsert_insert(self.dst, table).on_conflict_do_nothing(index_elements=conflict)
        for rows in _chunks(self.src, table):
            done += len(rows)
            out = remap(rows)
            if out:
                self.dst.execute(stmt, out)
            self.counts[name] += len(out)
            self._tick(name, done)
