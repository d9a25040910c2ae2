"""Leases and stop requests: ``attempts.lease_token``, ``jobs.stop_requested_at``, state ``pruned``.

Each claim gets a fresh random lease token, and the runner's writes of an attempt are fenced by
(attempt id, token). A job's stop request (a sweep's pruner) is honoured at the next epoch
boundary; the attempt then ends ``pruned``, a new state of the CHECK constraint. SQLite cannot
alter a CHECK constraint, so ``attempts`` is rebuilt (batch mode; ``init_db`` runs migrations with
foreign keys off, so the rebuild cannot cascade into metrics, episodes or artifacts). The views
read ``attempts``: they are dropped first and recreated with their 0002 text.

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

OLD_STATES = ("pending", "running", "succeeded", "failed", "diverged", "lost", "interrupted", "cancelled")
NEW_STATES = (*OLD_STATES, "pruned")

CURVES = """
CREATE VIEW curves AS
SELECT s.name AS study, sj.arm AS arm, j.env_id AS env, j.seed AS seed, j.hash AS job,
       m.epoch AS epoch, k.name AS key, m.value AS value
FROM attempts a
JOIN (SELECT job_hash, MAX(attempt_no) AS attempt_no
      FROM attempts WHERE state = 'succeeded' GROUP BY job_hash) la
  ON la.job_hash = a.job_hash AND la.attempt_no = a.attempt_no
JOIN jobs j ON j.hash = a.job_hash
JOIN metrics m ON m.attempt_id = a.id
JOIN metric_keys k ON k.id = m.key_id
LEFT JOIN study_jobs sj ON sj.job_hash = j.hash
LEFT JOIN studies s ON s.id = sj.study_id
"""

RUNS = """
CREATE VIEW runs AS
SELECT s.name AS study, sj.arm AS arm, j.hash AS job, j.env_id AS env, j.seed AS seed,
       j.budget AS budget, j.profile AS profile, j.epochs AS epochs,
       COALESCE(a.state, 'pending') AS state, COALESCE(n.attempts, 0) AS attempts,
       a.id AS attempt,
       (SELECT MAX(m.epoch) FROM metrics m WHERE m.attempt_id = a.id) AS last_epoch,
       a.started_at AS started_at, a.ended_at AS ended_at, a.error AS error,
       j.config_json AS config_json
FROM jobs j
LEFT JOIN study_jobs sj ON sj.job_hash = j.hash
LEFT JOIN studies s ON s.id = sj.study_id
LEFT JOIN (SELECT job_hash, MAX(attempt_no) AS attempt_no, COUNT(*) AS attempts
           FROM attempts GROUP BY job_hash) n ON n.job_hash = j.hash
LEFT JOIN attempts a ON a.job_hash = n.job_hash AND a.attempt_no = n.attempt_no
"""


def _check(states: tuple[str, ...]) -> str:
    return "state IN (" + ", ".join(f"'{s}'" for s in states) + ")"


def _states(states: tuple[str, ...]) -> None:
    with op.batch_alter_table("attempts", recreate="auto") as batch:
        batch.drop_constraint(op.f("ck_attempts_state"), type_="check")
        batch.create_check_constraint(op.f("ck_attempts_state"), _check(states))


def upgrade() -> None:
    op.execute("DROP VIEW runs")
    op.execute("DROP VIEW curves")
    op.add_column("jobs", sa.Column("stop_requested_at", sa.DateTime(timezone=True), nullable=True))
    op.add_column("attempts", sa.Column("lease_token", sa.String(length=32), nullable=True))
    _states(NEW_STATES)
    _integrity()
    op.execute(CURVES)
    op.execute(RUNS)


def downgrade() -> None:
    op.execute("DROP VIEW runs")
    op.execute("DROP VIEW curves")
    op.execute("UPDATE attempts SET state = 'interrupted' WHERE state = 'pruned'")
    _states(OLD_STATES)
    with op.batch_alter_table("attempts") as batch:
        batch.drop_column("lease_token")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("stop_requested_at")
    _integrity()
    op.execute(CURVES)
    op.execute(RUNS)


def _integrity() -> None:
    """SQLite: the rebuilt table's references must still hold (foreign keys were off)."""
    bind = op.get_bind()
    if bind.dialect.name == "sqlite":
        bad = bind.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
        if bad:
            raise RuntimeError(f"migration 0003 broke {len(bad)} references, e.g. {bad[0]}")
