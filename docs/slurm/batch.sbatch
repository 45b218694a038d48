#!/bin/bash
# skelcap batch as a Slurm job array: one take per array task, then a merge job that writes the
# shoot's summary when every task has ended (docs/batch.md).
#
# Submit (from a login node, with the shoot and output folders on a file system every node sees):
#     bash batch.sbatch SHOOT_DIR OUT_DIR [more sbatch options, e.g. --partition=mocap]
# It prints the array's job id and the merge job's. SKELCAP names the binary (default: skelcap on
# the PATH). The tasks are the lines of `skelcap batch SHOOT_DIR --list`, calibrations first; a
# capture task whose subject is not calibrated yet calibrates it itself, or waits for the task
# that is doing it (a lock in OUT_DIR/.locks), so the array needs no stages. The merge job runs
# whatever the tasks' exit status (afterany) and exits 2 when any take failed. Logs go to
# OUT_DIR/slurm/. Re-submitting skips the takes that are done.
#SBATCH --job-name=skelcap-batch
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
set -euo pipefail
skelcap=${SKELCAP:-skelcap}

case "${1:-}" in
  --run-take)
    # One array task: the take at index SLURM_ARRAY_TASK_ID.
    exec "$skelcap" batch "$2" --out-dir "$3" --take "$SLURM_ARRAY_TASK_ID"
    ;;
  --run-merge)
    exec "$skelcap" batch "$2" --out-dir "$3" --merge
    ;;
esac

if [[ $# -lt 2 ]]; then
  echo "usage: bash $0 SHOOT_DIR OUT_DIR [sbatch options]" >&2
  exit 2
fi
shoot=$1 out=$2
shift 2
count=$("$skelcap" batch "$shoot" --list | wc -l)
if [[ $count -eq 0 ]]; then
  echo "$shoot: no takes" >&2
  exit 2
fi
mkdir -p "$out/slurm"
array=$(sbatch --parsable --array="0-$((count - 1))" --output="$out/slurm/take-%a.log" "$@" "$0" --run-take "$shoot" "$out")
array=${array%%;*}
merge=$(sbatch --parsable --dependency="afterany:$array" --job-name=skelcap-merge --output="$out/slurm/merge.log" "$@" "$0" --run-merge "$shoot" "$out")
echo "${array} ${merge%%;*}"
