#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, to run deploy/slurm/flapfarm.sbatch for real
# (CI does: .ci/run installs the distribution's slurm-wlm and munge, runs this, and
# tests/tests/slurm.rs submits the recipe). Run as root; it OVERWRITES
# /etc/slurm/slurm.conf and creates /etc/munge/munge.key if there is none, so use it on
# a test machine, never on a real cluster's node.
#
#   deploy/slurm/one-node-cluster.sh      # munged, slurmctld and slurmd; waits for `idle`
#
# The node is this host (`hostname -s`) with every core and all but 512 MiB of memory,
# in one partition `ci`; root may submit. Daemons already running are left alone.
set -euo pipefail
host="$(hostname -s)"
cpus="$(nproc)"
mem_mib="$(awk '/MemTotal/ {print int($2 / 1024) - 512}' /proc/meminfo)"

mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm \
  /etc/munge /run/munge /var/lib/munge /var/log/munge
if [ ! -s /etc/munge/munge.key ]; then
  dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null
fi
chown -R munge:munge /etc/munge /run/munge /var/lib/munge /var/log/munge
chmod 400 /etc/munge/munge.key
pgrep -x munged >/dev/null || su -s /bin/sh munge -c /usr/sbin/munged

cat > /etc/slurm/slurm.conf <<CONF
# Written by deploy/slurm/one-node-cluster.sh: a one-node test cluster.
ClusterName=flapfarm-ci
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
NodeName=$host CPUs=$cpus RealMemory=$mem_mib State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF

pgrep -x slurmctld >/dev/null || slurmctld
pgrep -x slurmd >/dev/null || slurmd
for _ in $(seq 60); do
  if sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
    sinfo
    exit 0
  fi
  sleep 1
done
echo "one-node-cluster.sh: the node did not come up; see /var/log/slurm/" >&2
sinfo >&2 || true
exit 1
