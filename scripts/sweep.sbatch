#!/bin/bash
# Example: the ACC-penetration sweep as a Slurm array, one run per array task.
#
#   1. List the runs still to do (one shell command per line) on the login node:
#        racer-sumo sweep --model ovrv=models/ovrv_accel.json --model racer=models/racer.json \
#            --out sweep --dry-run > sweep_jobs.txt
#   2. Submit one array task per line (here at most 64 at a time):
#        sbatch --array=1-$(wc -l < sweep_jobs.txt)%64 scripts/sweep.sbatch sweep_jobs.txt
#   3. When the array has finished, aggregate and plot (same options as in step 1):
#        racer-sumo sweep --model ovrv=models/ovrv_accel.json --model racer=models/racer.json \
#            --out sweep --report-only
#
# Every task appends its own row to sweep/runs.csv under an exclusive lock (flock), so the folder
# must be on a file system with working POSIX locks (most cluster NFS / Lustre / GPFS mounts do).
# Rerunning step 1 after failures or preemption lists only the runs that are still missing.
# The same list runs under GNU parallel on one machine:  parallel -j 8 < sweep_jobs.txt
#
#SBATCH --job-name=racer-sweep
#SBATCH --cpus-per-task=1
#SBATCH --mem=1G
#SBATCH --time=00:15:00
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
jobs_file=${1:?usage: sbatch --array=1-N scripts/sweep.sbatch JOBS_FILE}
line=$(sed -n "${SLURM_ARRAY_TASK_ID}p" "$jobs_file")
[ -n "$line" ] || { echo "no line ${SLURM_ARRAY_TASK_ID} in $jobs_file" >&2; exit 1; }
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
echo "task ${SLURM_ARRAY_TASK_ID}: $line"
eval "$line"
