#!/usr/bin/env bash
# eeltrack on a Slurm cluster: one job array tracks (and compares) a share of the videos per
# task, then one dependent job merges the shards' summaries and diagnoses across all runs.
#
#   bash scripts/slurm-batch.sh submit VIDEOS OUT N   # on the login node: submits both jobs
#
# The array's tasks run `slurm-batch.sh shard VIDEOS OUT` (task I of N writes OUT/shard-I),
# the merge job `slurm-batch.sh merge OUT N` (writes OUT/merged). Each stage can be run by
# hand with the same arguments (a shard needs SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT).
# EELTRACK names the binary (default: `eeltrack` on PATH); SBATCH_ARGS adds sbatch options
# (partition, account). A shard rerun after a failure or a time-out recomputes only what is
# not up to date.
#SBATCH --job-name=eeltrack
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=04:00:00
set -euo pipefail
EELTRACK=${EELTRACK:-eeltrack}
mode=${1:?usage: slurm-batch.sh submit VIDEOS OUT N | shard VIDEOS OUT | merge OUT N}
case "$mode" in
submit)
    videos=${2:?VIDEOS folder or manifest}
    out=${3:?OUT folder}
    n=${4:?N, the number of array tasks}
    mkdir -p "$out/logs"
    script=$(readlink -f "$0")
    # shellcheck disable=SC2086
    array=$(sbatch --parsable ${SBATCH_ARGS:-} --array="1-$n" \
        --output="$out/logs/shard-%a.log" --export=ALL,EELTRACK="$EELTRACK" \
        "$script" shard "$videos" "$out")
    # shellcheck disable=SC2086
    merge=$(sbatch --parsable ${SBATCH_ARGS:-} --dependency="afterany:${array%%;*}" \
        --output="$out/logs/merge.log" --export=ALL,EELTRACK="$EELTRACK" \
        "$script" merge "$out" "$n")
    echo "submitted array job $array (tasks 1-$n) and merge job $merge; results in $out/merged"
    ;;
shard)
    videos=${2:?VIDEOS folder or manifest}
    out=${3:?OUT folder}
    i=${SLURM_ARRAY_TASK_ID:?run as a Slurm array task (or set SLURM_ARRAY_TASK_ID)}
    n=${SLURM_ARRAY_TASK_COUNT:?run as a Slurm array task (or set SLURM_ARRAY_TASK_COUNT)}
    # One video per two cores of the task's allocation.
    jobs=$(( ${SLURM_CPUS_PER_TASK:-2} / 2 ))
    [ "$jobs" -ge 1 ] || jobs=1
    # A shard with a failed video exits 1; its summary says which and why, and the merge
    # still runs (afterany).
    "$EELTRACK" batch "$videos" --out "$out/shard-$i" --shard "$i/$n" --jobs "$jobs"
    ;;
merge)
    out=${2:?OUT folder}
    n=${3:?N}
    shards=()
    for i in $(seq 1 "$n"); do
        if [ -f "$out/shard-$i/summary.json" ]; then
            shards+=("$out/shard-$i")
        else
            echo "slurm-batch: shard $i has no summary (see $out/logs/shard-$i.log); rerun it with: SLURM_ARRAY_TASK_ID=$i SLURM_ARRAY_TASK_COUNT=$n $0 shard VIDEOS $out" >&2
            exit 1
        fi
    done
    "$EELTRACK" batch --merge "${shards[@]}" --out "$out/merged" --report "$out/merged/report"
    ;;
*)
    echo "slurm-batch: unknown mode \`$mode\`; expected submit, shard or merge" >&2
    exit 2
    ;;
esac
