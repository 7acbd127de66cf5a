# Shared by .ci/slurm/start and .ci/slurm/stop (sourced, not run).
# Logs, spool, state and the accounting database of the one-node cluster.
STATE=/var/lib/mexfdi-slurm
CLUSTER=mexfdi
# The cluster's configuration where SLURM's clients look for it (Snakemake's SLURM jobstep
# drops SLURM_CONF from a job's environment). Written by start, removed by stop: a client
# that finds it while no controller runs waits 9 s (Snakemake's SLURM plugin asks
# `scontrol show config` on import).
CONF_DIR=/etc/slurm
# The first line of every file start writes there: stop removes only those.
MARK="# Written by .ci/slurm/start: a one-node cluster for the mexfdi SLURM test."
# The socket the MariaDB client library looks for with host "localhost", where slurmdbd does.
DB_SOCKET=/run/mysqld/mysqld.sock
# The database is on its socket only, so this password guards nothing beyond this machine.
DB_PASSWORD=mexfdi-slurm-test
PROFILE="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)/workflow/profiles/slurm/config.yaml"

# The partition and the account the profile names (slurm_partition, slurm_account).
profile_names() {
    local p a
    p="$(sed -nE 's/^ *slurm_partition: *"?([^"]*)"?.*/\1/p' "$PROFILE")"
    a="$(sed -nE 's/^ *slurm_account: *"?([^"]*)"?.*/\1/p' "$PROFILE")"
    if [ -z "$p" ] || [ -z "$a" ]; then
        echo "slurm: $PROFILE names no slurm_partition or slurm_account" >&2
        return 1
    fi
    echo "$p $a"
}

# alive PIDFILE: the daemon of $STATE/PIDFILE runs.
alive() {
    local f="$STATE/$1"
    [ -s "$f" ] && kill -0 "$(cat "$f")" 2>/dev/null
}

# wait_for WHAT SECONDS CMD...: CMD succeeds within SECONDS, else a message and status 1.
# Each try is cut at 5 s (a client whose daemon is not up yet retries for longer), so CMD
# is a program, not a shell function.
wait_for() {
    local what="$1" secs="$2" end
    shift 2
    end=$((SECONDS + secs))
    while [ "$SECONDS" -lt "$end" ]; do
        timeout 5 "$@" >/dev/null 2>&1 && return 0
        sleep 0.25
    done
    echo "slurm: $what is not up after $secs s" >&2
    return 1
}

