#!/bin/bash
# Grade a class on a Slurm cluster: one shard of the class per array task, then the merge of
# the shards as a job that starts once every task has succeeded. Submit both from the kit's
# folder, on a file system that every node shares with the class and the course data:
#
#   job=$(sbatch --parsable --array=1-8 grader/slurm/grade_array.sbatch 8 SUBMISSIONS OUT)
#   sbatch --dependency=afterok:$job grader/slurm/grade_array.sbatch --merge OUT
#
# Task K grades shard K of 8 into OUT/shard-K (options after OUT go to grade-all, e.g. -p 1,3);
# the merge writes OUT/class/grades.csv. Each job's log is slurm-*.out in the folder sbatch
# ran in. A task that failed is rerun alone with the same arguments (sbatch --array=K ...):
# it grades only what its shard had not finished. The lines below are defaults: sbatch's own
# options (--time=8:00:00, --partition=...) override them.
#SBATCH --job-name=grade-class
#SBATCH --cpus-per-task=4
#SBATCH --mem=32G
#SBATCH --time=04:00:00
set -euo pipefail
python=${PYTHON:-.venv/bin/python}   # the kit's venv: the job starts where sbatch ran
if [ "${1-}" = --merge ]; then
    exec "$python" -m grader grade-all --merge "$2"/shard-* --out-dir "$2/class"
fi
n=$1 submissions=$2 out=$3
shift 3
k=${SLURM_ARRAY_TASK_ID:?submit it as an array: sbatch --array=1-$n}
# The node must be ready before anything is graded (student users, data sets, tests): a task
# on a node that is not fails here, with the reason in its log.
"$python" -m grader grade --check-setup
# A grading takes about two CPUs: two at a time on 4 (a -j in "$@" comes later, and wins).
cpus=${SLURM_CPUS_PER_TASK:-2}
exec "$python" -m grader grade-all "$submissions" --out-dir "$out/shard-$k" --shard "$k/$n" \
    -j $(( cpus > 1 ? cpus / 2 : 1 )) "$@"
