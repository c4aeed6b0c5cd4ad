#!/usr/bin/env bash
# CI: Debian's Slurm and munge, for dev/tests/test_slurm.py (which is skipped without them).
# Quiet, and nothing to do where they are installed; where they cannot be (not root, no
# apt-get) it says so and leaves the test to be skipped. The test starts its own daemons: the
# services the packages set up are not used.
set -euo pipefail
export PATH="$PATH:/usr/sbin:/sbin"   # slurmctld, slurmd and munged live in sbin
installed() { command -v sbatch && command -v slurmctld && command -v slurmd && command -v munged; } >/dev/null
if installed; then
    echo "slurm.sh: Slurm and munge are installed"
    exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "slurm.sh: Slurm not installed (that needs root and apt-get): dev/tests/test_slurm.py is skipped"
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
log=$(mktemp)
install() { apt-get install -y -qq --no-install-recommends slurm-wlm munge >"$log" 2>&1; }
# Package lists missing or out of date (a fresh image): update them, and once more.
if ! { install || { apt-get update -qq >>"$log" 2>&1 && install; }; } || ! installed; then
    cat "$log" >&2
    echo "slurm.sh: apt-get could not install slurm-wlm and munge" >&2
    exit 1
fi
rm -f "$log"
echo "slurm.sh: installed slurm-wlm $(dpkg-query -W -f='${Version}' slurm-wlm) and munge"
