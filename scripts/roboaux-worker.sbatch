#!/bin/bash
# Workers as a Slurm job array, without Dask: each array task is one `roboaux worker` that pulls
# packs from the PostgreSQL store until nothing is left (--idle-exit) or its walltime is near.
# The store owns every job's state, so tasks can start, end or die in any order.
#
#   roboaux study submit individual-losses --db "$ROBOAUX_DB"      # once, from any machine
#   export ROBOAUX_DB=postgresql+psycopg://roboaux:SECRET@dbhost/roboaux
#   export ROBOAUX_RUNS=/shared/roboaux/runner                    # every node must reach it
#   sbatch --array=0-15 --export=ALL scripts/roboaux-worker.sbatch
#   roboaux study status individual-losses --db "$ROBOAUX_DB"
#
# Optional: ROBOAUX_VENV (default: the venv beside this script), ROBOAUX_STUDY (only this study),
# ROBOAUX_STOP_AFTER (seconds; default: --time minus 15 minutes, read from Slurm).
# Change --time, --mem and --cpus-per-task below, or override them on the sbatch line.
#SBATCH --job-name=roboaux-worker
#SBATCH --cpus-per-task=1
#SBATCH --mem=8G
#SBATCH --time=08:00:00
#SBATCH --output=roboaux-worker-%A_%a.out
# SIGTERM to the worker 10 minutes before the walltime: it stops at its next epoch boundary,
# checkpointed, its jobs released as interrupted (another worker resumes them), and exits 0.
#SBATCH --signal=B:TERM@600
set -euo pipefail

: "${ROBOAUX_DB:?set ROBOAUX_DB to the store URL: postgresql+psycopg://USER:PASSWORD@HOST/DB}"
: "${ROBOAUX_RUNS:?set ROBOAUX_RUNS to a runs folder on storage every node reaches}"
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck disable=SC1091
source "${ROBOAUX_VENV:-$here/.venv}/bin/activate"

if [ -z "${ROBOAUX_STOP_AFTER:-}" ]; then
  # the job's time left (D-HH:MM:SS, HH:MM:SS or MM:SS), less 15 minutes for the last epoch
  left=$(squeue -h -j "${SLURM_JOB_ID}" -o %L 2>/dev/null || echo "")
  ROBOAUX_STOP_AFTER=$(python - "$left" <<'EOF'
import re, sys
m = re.match(r"^(?:(\d+)-)?(?:(\d+):)?(\d+):(\d+)$", sys.argv[1].strip())
d, h, mi, s = (int(x or 0) for x in m.groups()) if m else (0, 8, 0, 0)
print(max(((d * 24 + h) * 60 + mi) * 60 + s - 900, 60))
EOF
)
fi

args=(worker --db "$ROBOAUX_DB" --runs-dir "$ROBOAUX_RUNS" --idle-exit 300 --stop-after "$ROBOAUX_STOP_AFTER")
if [ -n "${ROBOAUX_STUDY:-}" ]; then
  args+=(--study "$ROBOAUX_STUDY")
fi
# exec: the worker is the batch step's process, so Slurm's SIGTERM reaches it
exec roboaux "${args[@]}"
