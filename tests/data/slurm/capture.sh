#!/usr/bin/env bash
# Re-capture the real squeue/sacct outputs in this directory from the local test cluster
# (`.ci/slurm.sh start` first; takes ~2 minutes because of the one-minute TIMEOUT job).
# Captured on Debian 12, slurm-wlm 22.05.8, one node, no slurmdbd (see docs/slurm.md).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
eval "$("$here/../../../.ci/slurm.sh" env)"
work="$(mktemp -d)"; cd "$work"
# A 6-task array, 2 at a time: task 2 fails (exit 3), task 1 is cancelled while running,
# task 4 is cancelled while pending (it then vanishes from squeue/scontrol in 22.05).
arr=$(sbatch --parsable --array=0-5%2 -t 00:01:00 -o /dev/null \
      --wrap 'sleep 4; [ $SLURM_ARRAY_TASK_ID = 2 ] && exit 3; true')
# One job that runs into its one-minute limit, one that is cancelled, one that completes.
tmo=$(sbatch --parsable -t 1 -o /dev/null --wrap 'sleep 300')
sleep 1
squeue -h -j "$arr" -o '%i|%T|%M' >"$here/squeue_array_running.txt"
squeue -h -r -j "$arr" -o '%i|%T|%M' >"$here/squeue_array_running_r.txt"
scancel "${arr}_1" "${arr}_4"
sleep 1
squeue -h -j "$arr" -o '%i|%T|%M' >"$here/squeue_array_after_cancel.txt"
while squeue -h -j "$arr" -t pending,running -o '%i' 2>/dev/null | grep -q .; do sleep 1; done
squeue -h -t all -r -j "$arr" -o '%i|%T|%M' >"$here/squeue_array_finished.txt"
can=$(sbatch --parsable -o /dev/null --wrap 'sleep 30'); sleep 2; scancel "$can"
ok=$(sbatch --parsable -o /dev/null --wrap 'true')
while squeue -h -j "$tmo" -t pending,running -o '%i' 2>/dev/null | grep -q .; do sleep 2; done
sleep 2
squeue -h -t all -r -j "$tmo,$can,$ok" -o '%i|%T|%M' >"$here/squeue_single_finished.txt"
# sacct without slurmdbd: the accounting query fails; -c reads the jobcomp/filetxt log.
sacct -n -P -X -j "$arr" --format=JobID,State,ExitCode,Elapsed \
    >"$here/sacct_disabled.stdout" 2>"$here/sacct_disabled.stderr" || true
sacct -c -n -P -X -j "$tmo,$can,$ok" --format=JobID,State,ExitCode,Elapsed \
    >"$here/sacct_jobcomp_single.txt"
squeue -h -t all -r -j 999999 -o '%i|%T|%M' >/dev/null 2>"$here/squeue_unknown_job.stderr" || true
echo "array=$arr timeout=$tmo cancelled=$can ok=$ok" >"$here/capture_ids.txt"
rm -rf "$work"
