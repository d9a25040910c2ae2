"""Views `curves` and `runs`, so plain SQL (pd.read_sql) sees the same tidy data as the pandas API.

Portable SQL only (SQLite and PostgreSQL). Views are derived objects: a later revision that changes
one drops and recreates it with its own, frozen, SQL text.

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

# The latest succeeded attempt of each job, with copied-forward resume prefixes (see store.py),
# is the job's whole curve. NaN values read as NULL (pandas: NaN); +-inf are stored as they are.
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

# One row per (study, arm, job) link (jobs in no study: study and arm NULL), with the state of the
# job's latest attempt ('pending' if it has none).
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


def upgrade() -> None:
    op.execute(CURVES)
    op.execute(RUNS)


def downgrade() -> None:
    op.execute("DROP VIEW runs")
    op.execute("DROP VIEW curves")
