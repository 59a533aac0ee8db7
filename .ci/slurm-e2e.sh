#!/usr/bin/env bash
# End-to-end test of the sharded-sweep path on a real (single-node, throwaway) Slurm cluster.
#
#   .ci/slurm-e2e.sh             # the real test: a 3-task array of `ilc sweep --shard env/3`,
#                                # a dependent `ilc merge`, compared byte for byte with an
#                                # unsharded `ilc sweep`
#   .ci/slurm-e2e.sh --standin   # the scheduler part only: each array task writes its
#                                # $SLURM_ARRAY_TASK_ID, the dependent job collects them
#
# What it does: installs Debian's slurm-wlm + munge with apt-get when they are missing, writes
# a slurm.conf for one node bound to 127.0.0.1 (state, spool, logs, munge socket and key all in
# a temp dir, ports chosen free), starts munged, slurmctld and slurmd by hand (no systemd),
# waits (bounded) for the node to be idle, submits the jobs, waits (bounded) for them, compares,
# and stops every daemon it started (trap EXIT).
#
# Exit status: 0 = passed; 0 with a "SKIPPED: ..." line on stderr when Slurm is missing and
# cannot be installed (apt-get fails, e.g. no package registry) — never a faked pass; anything
# else is a failure (non-zero), with the daemon and job logs printed.
#
# Environment:
#   ILC_BIN             the `ilc` binary to use (default: `cargo build --release -p ilc-run`)
#   ILC_E2E_CONFIG      config to sweep (default configs/mismatch-sweep.toml)
#   ILC_E2E_SET         the sweep grid (default plant.actual.velocity_gain=0.2:2.2:0.1)
#   ILC_E2E_TIMEOUT     seconds to wait for the jobs (default 300)
#   ILC_E2E_KEEP=1      keep the temp dir (it is printed)
#   RUNNER_TEMP/TMPDIR  where the temp dir goes
set -euo pipefail

T0=$(date +%s)
ROOT=$(cd "$(dirname "$0")/.." && pwd)
MODE=ilc
if [[ "${1:-}" == "--standin" ]]; then MODE=standin; fi
JOB_TIMEOUT=${ILC_E2E_TIMEOUT:-300}
CONFIG=${ILC_E2E_CONFIG:-$ROOT/configs/mismatch-sweep.toml}
SWEEP_SET=${ILC_E2E_SET:-plant.actual.velocity_gain=0.2:2.2:0.1}
NSHARDS=3

log() { echo "[slurm-e2e $(($(date +%s) - T0))s] $*" >&2; }
elapsed() { echo "slurm-e2e: total run time $(($(date +%s) - T0)) s" >&2; }
skip() {
  echo "SKIPPED: slurm-e2e: $* — the Slurm end-to-end test did NOT run" >&2
  elapsed
  exit 0
}

# ---------------------------------------------------------------- privileges and packages
SUDO=()
if [[ $(id -u) -ne 0 ]]; then
  if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then SUDO=(sudo -n); fi
fi

have_slurm() {
  local b
  for b in slurmctld slurmd sbatch squeue sinfo scontrol munged munge unmunge; do
    command -v "$b" >/dev/null 2>&1 || [[ -x /usr/sbin/$b ]] || return 1
  done
}
export PATH="$PATH:/usr/sbin:/sbin"

if ! have_slurm; then
  if [[ $(id -u) -ne 0 && ${#SUDO[@]} -eq 0 ]]; then
    skip "slurm-wlm/munge are not installed and this user can neither install them (not root, no passwordless sudo)"
  fi
  log "installing slurm-wlm and munge with apt-get"
  command -v apt-get >/dev/null 2>&1 || skip "slurm-wlm is not installed and there is no apt-get"
  # Keep the packages' maintainer scripts from starting system daemons (munge, slurmd, ...):
  # this test starts its own, and must not leave services behind.
  POLICY=/usr/sbin/policy-rc.d
  POLICY_ADDED=0
  if [[ ! -e $POLICY ]]; then
    printf '#!/bin/sh\nexit 101\n' | "${SUDO[@]}" tee "$POLICY" >/dev/null
    "${SUDO[@]}" chmod 755 "$POLICY"
    POLICY_ADDED=1
  fi
  APT=("${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive timeout 900 apt-get -q -y
    -o Acquire::Retries=2 -o Acquire::http::Timeout=30 -o DPkg::Lock::Timeout=180 -o Dpkg::Use-Pty=0)
  APT_LOG=$(mktemp)
  ok=0
  if "${APT[@]}" install --no-install-recommends slurm-wlm munge >"$APT_LOG" 2>&1; then
    ok=1
  else
    log "apt-get install failed; trying apt-get update first"
    if "${APT[@]}" update >>"$APT_LOG" 2>&1 &&
      "${APT[@]}" install --no-install-recommends slurm-wlm munge >>"$APT_LOG" 2>&1; then
      ok=1
    fi
  fi
  if [[ $POLICY_ADDED -eq 1 ]]; then "${SUDO[@]}" rm -f "$POLICY"; fi
  if [[ $ok -ne 1 ]]; then
    tail -n 15 "$APT_LOG" >&2
    rm -f "$APT_LOG"
    skip "apt-get could not install slurm-wlm/munge (package registry unreachable?)"
  fi
  rm -f "$APT_LOG"
  have_slurm || { echo "FAILED: slurm-e2e: slurm-wlm installed but its binaries are missing" >&2; exit 1; }
  log "installed: $(dpkg-query -W -f='${Package} ${Version}  ' slurmctld slurmd munge 2>/dev/null)"
fi

# ---------------------------------------------------------------- the ilc binary
ILC=""
if [[ $MODE == ilc ]]; then
  if [[ -n "${ILC_BIN:-}" ]]; then
    ILC=$ILC_BIN
  else
    log "building: cargo build --release -p ilc-run"
    (cd "$ROOT" && cargo build --release -q -p ilc-run)
    TARGET_DIR=$(cd "$ROOT" && cargo metadata --format-version 1 --no-deps |
      sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')
    ILC=${TARGET_DIR:-$ROOT/target}/release/ilc
  fi
  [[ -x $ILC ]] || { echo "FAILED: slurm-e2e: no ilc binary at $ILC" >&2; exit 1; }
  ILC=$(cd "$(dirname "$ILC")" && pwd)/$(basename "$ILC")
  [[ -f $CONFIG ]] || { echo "FAILED: slurm-e2e: no config $CONFIG" >&2; exit 1; }
  CONFIG=$(cd "$(dirname "$CONFIG")" && pwd)/$(basename "$CONFIG")
fi

# ---------------------------------------------------------------- the throwaway cluster
# Slurm runs as the invoking user (root in CI): SlurmUser = SlurmdUser = that user.
ME=$(id -un)
BASE=${RUNNER_TEMP:-${TMPDIR:-/tmp}}
WORK=$(mktemp -d "$BASE/ilc-slurm-e2e.XXXXXX")
chmod 755 "$WORK"
mkdir -p "$WORK"/{munge,state,spool,log,jobs,out}
chmod 711 "$WORK/munge"
export SLURM_CONF=$WORK/slurm.conf
PIDS=()
FAILED_STAGE=""

dump_logs() {
  local f
  for f in "$WORK"/log/*.log "$WORK"/jobs/*.out; do
    [[ -f $f ]] || continue
    echo "----- $f (last 40 lines)" >&2
    tail -n 40 "$f" >&2 || true
  done
}

cleanup() {
  local rc=$?
  set +e
  if [[ -n $FAILED_STAGE || $rc -ne 0 ]]; then
    echo "FAILED: slurm-e2e: ${FAILED_STAGE:-exit status $rc}" >&2
    dump_logs
    [[ $rc -eq 0 ]] && rc=1
  fi
  if [[ -f $SLURM_CONF ]] && command -v scancel >/dev/null 2>&1; then
    timeout 10 scancel --user="$ME" >/dev/null 2>&1
  fi
  # Stop the daemons we started (slurmd, slurmctld, munged — in that order), by PID only.
  local i p
  for ((i = ${#PIDS[@]} - 1; i >= 0; i--)); do
    p=${PIDS[i]}
    kill -TERM "$p" 2>/dev/null
  done
  for p in "${PIDS[@]}"; do
    for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$p" 2>/dev/null
    wait "$p" 2>/dev/null
  done
  if [[ ${ILC_E2E_KEEP:-0} == 1 ]]; then
    echo "slurm-e2e: kept $WORK" >&2
  else
    rm -rf "$WORK"
  fi
  elapsed
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

fail() {
  FAILED_STAGE=$*
  exit 1
}

port_free() { ! (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
pick_port() {
  local p
  for _ in $(seq 100); do
    p=$((20000 + RANDOM % 20000))
    if port_free "$p" && port_free $((p + 1)); then
      echo "$p"
      return
    fi
  done
  fail "no free TCP port pair found"
}

NODE=$(hostname -s 2>/dev/null || uname -n)
NODE=${NODE%%.*}
[[ -n $NODE ]] || NODE=localhost
CPUS=$(nproc 2>/dev/null || getconf _NPROCESSORS_ONLN || echo 1)
CTLD_PORT=$(pick_port)
SLURMD_PORT=$((CTLD_PORT + 1))
MUNGE_SOCKET=$WORK/munge/munge.socket.2

cat >"$SLURM_CONF" <<EOF
# Generated by .ci/slurm-e2e.sh: a single-node throwaway cluster on 127.0.0.1.
ClusterName=ilc-e2e
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=$ME
SlurmdUser=$ME
AuthType=auth/munge
AuthInfo=socket=$MUNGE_SOCKET
CredType=cred/munge
CommunicationParameters=NoCtldInAddrAny,NoInAddrAny
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
SwitchType=switch/none
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
DependencyParameters=kill_invalid_depend
SlurmdParameters=config_overrides
ReturnToService=2
MinJobAge=600
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
MailProg=/bin/true
NodeName=$NODE NodeHostname=$NODE NodeAddr=127.0.0.1 CPUs=$CPUS State=UNKNOWN
PartitionName=e2e Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF

SBIN() { command -v "$1" 2>/dev/null || echo "/usr/sbin/$1"; }

# munge: a fresh key, our own socket, pid, seed and log files.
KEY=$WORK/munge/munge.key
if command -v mungekey >/dev/null 2>&1 || [[ -x /usr/sbin/mungekey ]]; then
  "$(SBIN mungekey)" --create --keyfile="$KEY" --bits=1024 >/dev/null 2>&1 || true
fi
if [[ ! -s $KEY ]]; then
  dd if=/dev/urandom of="$KEY" bs=1 count=1024 status=none 2>/dev/null ||
    head -c 1024 /dev/urandom >"$KEY"
fi
chmod 400 "$KEY"
log "starting munged, slurmctld, slurmd (node $NODE, $CPUS CPUs, ports $CTLD_PORT/$SLURMD_PORT, $WORK)"
"$(SBIN munged)" --foreground --force --key-file="$KEY" --socket="$MUNGE_SOCKET" \
  --pid-file="$WORK/munge/munged.pid" --seed-file="$WORK/munge/munged.seed" \
  --log-file="$WORK/log/munged.log" --num-threads=2 >>"$WORK/log/munged.log" 2>&1 &
PIDS+=($!)
for _ in $(seq 100); do [[ -S $MUNGE_SOCKET ]] && break; sleep 0.1; done
[[ -S $MUNGE_SOCKET ]] || fail "munged did not create its socket within 10 s"
munge --socket="$MUNGE_SOCKET" -n </dev/null | unmunge --socket="$MUNGE_SOCKET" >/dev/null ||
  fail "munge credential round trip failed"

"$(SBIN slurmctld)" -D -c -i -f "$SLURM_CONF" >>"$WORK/log/slurmctld.stderr.log" 2>&1 &
PIDS+=($!)
for _ in $(seq 150); do
  scontrol ping 2>/dev/null | grep -q 'is UP' && break
  kill -0 "${PIDS[-1]}" 2>/dev/null || fail "slurmctld exited during startup"
  sleep 0.2
done
scontrol ping 2>/dev/null | grep -q 'is UP' || fail "slurmctld did not answer within 30 s"

"$(SBIN slurmd)" -D -N "$NODE" -f "$SLURM_CONF" >>"$WORK/log/slurmd.stderr.log" 2>&1 &
PIDS+=($!)
STATE=""
for _ in $(seq 120); do
  STATE=$(sinfo -h -n "$NODE" -o '%T' 2>/dev/null | head -n1)
  [[ $STATE == idle ]] && break
  kill -0 "${PIDS[-1]}" 2>/dev/null || fail "slurmd exited during startup"
  sleep 0.5
done
[[ $STATE == idle ]] || fail "node $NODE not idle within 60 s (state: ${STATE:-none})"
log "node $NODE is idle"

# ---------------------------------------------------------------- jobs
# Job state of every record of a job (array tasks included), one per line: "TASK STATE".
job_states() {
  scontrol -o show job "$1" 2>/dev/null |
    sed -n 's/.*ArrayTaskId=\([^ ]*\).*JobState=\([A-Z_]*\).*/\1 \2/p; t; s/.*JobState=\([A-Z_]*\).*/- \1/p'
}
is_final() {
  case $1 in
    COMPLETED | FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY | PREEMPTED | BOOT_FAIL | DEADLINE) return 0 ;;
    *) return 1 ;;
  esac
}
# Waits until every record of every given job is in a final state; fails on timeout.
wait_jobs() {
  local deadline=$(($(date +%s) + JOB_TIMEOUT)) j all s
  while :; do
    all=1
    for j in "$@"; do
      s=$(job_states "$j")
      [[ -n $s ]] || { all=0; continue; }
      while read -r _ st; do is_final "$st" || all=0; done <<<"$s"
    done
    [[ $all -eq 1 ]] && return 0
    if (($(date +%s) > deadline)); then
      squeue >&2 || true
      for j in "$@"; do scontrol show job "$j" >&2 || true; done
      fail "jobs $* not finished within ${JOB_TIMEOUT} s"
    fi
    sleep 1
  done
}
# All records of the job COMPLETED with exit code 0:0?
check_completed() {
  local j=$1 what=$2 bad
  bad=$(scontrol -o show job "$j" 2>/dev/null | grep -v -E 'JobState=COMPLETED .*ExitCode=0:0' || true)
  if [[ -n $bad ]]; then
    echo "$bad" | tr ' ' '\n' | grep -E '^(JobId|ArrayTaskId|JobState|Reason|ExitCode)=' >&2 || true
    fail "$what did not complete successfully"
  fi
}

cd "$WORK"
if [[ $MODE == standin ]]; then
  cat >jobs/task.sh <<EOF
#!/bin/bash
set -eu
echo "\$SLURM_ARRAY_TASK_ID" >"$WORK/out/task-\$SLURM_ARRAY_TASK_ID-of-\$SLURM_ARRAY_TASK_COUNT.txt.tmp"
mv "$WORK/out/task-\$SLURM_ARRAY_TASK_ID-of-\$SLURM_ARRAY_TASK_COUNT.txt.tmp" "$WORK/out/task-\$SLURM_ARRAY_TASK_ID-of-\$SLURM_ARRAY_TASK_COUNT.txt"
EOF
  cat >jobs/merge.sh <<EOF
#!/bin/bash
set -eu
cat "$WORK"/out/task-*-of-$NSHARDS.txt | sort -n >"$WORK/out/merged.txt"
EOF
else
  # The reference: the same sweep, unsharded, outside Slurm.
  log "unsharded reference sweep: ilc sweep $CONFIG --set $SWEEP_SET"
  "$ILC" sweep "$CONFIG" --set "$SWEEP_SET" --out "$WORK/reference" --quiet --no-plots \
    >"$WORK/log/reference.log" 2>&1 || fail "unsharded ilc sweep failed (see reference.log)"
  # The recipe of docs/cluster.md: srun in the batch step, N passed as SHARDS.
  cat >jobs/task.sh <<EOF
#!/bin/bash
# One shard of the sweep: the points with point mod N = SLURM_ARRAY_TASK_ID.
set -euo pipefail
export RAYON_NUM_THREADS=\${SLURM_CPUS_PER_TASK:-1}
srun "$ILC" sweep "$CONFIG" --set "$SWEEP_SET" --shard "env/\${SHARDS:?}" --out "$WORK/out" --quiet --no-plots
EOF
  cat >jobs/merge.sh <<EOF
#!/bin/bash
set -euo pipefail
srun "$ILC" merge "$WORK/out"
EOF
fi
chmod +x jobs/*.sh

ARRAY=$(sbatch --parsable --job-name=e2e-shards --array=0-$((NSHARDS - 1)) --cpus-per-task=1 \
  --export=ALL,SHARDS=$NSHARDS --chdir="$WORK" --output="$WORK/jobs/shard-%a.out" jobs/task.sh) ||
  fail "sbatch (array) failed"
ARRAY=${ARRAY%%;*}
MERGE=$(sbatch --parsable --job-name=e2e-merge --dependency=afterok:"$ARRAY" --kill-on-invalid-dep=yes \
  --cpus-per-task=1 --chdir="$WORK" --output="$WORK/jobs/merge.out" jobs/merge.sh) ||
  fail "sbatch (merge) failed"
MERGE=${MERGE%%;*}
log "submitted array job $ARRAY (tasks 0-$((NSHARDS - 1))) and merge job $MERGE (afterok:$ARRAY)"
wait_jobs "$ARRAY" "$MERGE"
check_completed "$ARRAY" "array job $ARRAY"
check_completed "$MERGE" "merge job $MERGE"
log "all jobs COMPLETED with exit code 0"

# ---------------------------------------------------------------- compare
if [[ $MODE == standin ]]; then
  printf '%s\n' $(seq 0 $((NSHARDS - 1))) >"$WORK/expected.txt"
  cmp "$WORK/expected.txt" "$WORK/out/merged.txt" || fail "stand-in: merged task ids differ"
  log "stand-in: every array task ran once with its own SLURM_ARRAY_TASK_ID ($(tr '\n' ' ' <"$WORK/out/merged.txt"))"
else
  for i in $(seq 0 $((NSHARDS - 1))); do
    [[ -f $WORK/out/shard-$i-of-$NSHARDS.csv ]] || fail "shard-$i-of-$NSHARDS.csv was not written"
  done
  [[ -f $WORK/out/sweep.csv ]] || fail "merge did not write sweep.csv"
  cmp "$WORK/reference/sweep.csv" "$WORK/out/sweep.csv" ||
    { diff "$WORK/reference/sweep.csv" "$WORK/out/sweep.csv" | head -n 20 >&2; fail "merged sweep.csv differs from the unsharded sweep"; }
  cmp "$WORK/reference/sweep.json" "$WORK/out/sweep.json" ||
    fail "merged sweep.json differs from the unsharded sweep"
  ROWS=$(($(wc -l <"$WORK/out/sweep.csv") - 1))
  log "merged sweep.csv and sweep.json ($ROWS rows) are byte-identical to the unsharded sweep"
  tail -n 4 "$WORK/out/sweep.csv" >&2
fi
echo "PASSED: slurm-e2e ($MODE): $NSHARDS-task Slurm array + afterok merge" >&2
