#!/usr/bin/env bash
# Start a throwaway PostgreSQL server on loopback for the tuning tests.
#
# Usage:  source .ci/postgres.sh      (exports PHRI_TEST_POSTGRES_URL)
#    or:  bash .ci/postgres.sh         (prints the URL on stdout)
#         bash .ci/postgres.sh stop    (stops the server and removes its data)
#
# - Installs Debian's `postgresql` with apt-get when no server binaries are found.
# - Runs the server as a non-root user: postgres refuses to run as root, so under root
#   (as in CI) it uses the `postgres` account the Debian package creates (or makes
#   `phri-pg` when that is missing).
# - Listens on 127.0.0.1 only, on a free port, with `trust` auth: the cluster is a test
#   fixture, never a place for real data.
# - Idempotent: a second call finds the running server (state in $PHRI_PG_DIR) and
#   re-exports its URL; a dead one left from an earlier run is removed and rebuilt.
#
# Environment: PHRI_PG_DIR (state folder, default /tmp/phri-ci-postgres-<uid>),
# PHRI_PG_DB (database name, default phri_test).

_phri_pg_main() {
    local dir="${PHRI_PG_DIR:-/tmp/phri-ci-postgres-$(id -u)}"
    local db="${PHRI_PG_DB:-phri_test}"
    local bindir run_as port url

    _phri_pg_log() { echo "postgres.sh: $*" >&2; }

    bindir="$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1)"
    if [ -z "$bindir" ] || [ ! -x "$bindir/pg_ctl" ]; then
        if [ "$(id -u)" -ne 0 ]; then
            _phri_pg_log "no PostgreSQL server found under /usr/lib/postgresql and not root:" \
                "install it with 'sudo apt-get install -y postgresql'"
            return 1
        fi
        _phri_pg_log "installing Debian's postgresql (apt-get)"
        if ! { DEBIAN_FRONTEND=noninteractive apt-get install -y -q postgresql >/dev/null \
            || { apt-get update -q >/dev/null \
                && DEBIAN_FRONTEND=noninteractive apt-get install -y -q postgresql >/dev/null; }; }
        then
            _phri_pg_log "apt-get install postgresql failed"
            return 1
        fi
        bindir="$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1)"
    fi

    # Who runs the server: ourselves, or a non-root account when we are root.
    run_as=""
    if [ "$(id -u)" -eq 0 ]; then
        if id postgres >/dev/null 2>&1; then
            run_as=postgres
        else
            id phri-pg >/dev/null 2>&1 || useradd --system --no-create-home phri-pg || return 1
            run_as=phri-pg
        fi
    fi
    _phri_pg_as() {
        if [ -n "$run_as" ]; then runuser -u "$run_as" -- "$@"; else "$@"; fi
    }

    if [ "${1:-}" = "stop" ]; then
        if [ -d "$dir/data" ]; then
            _phri_pg_as "$bindir/pg_ctl" -D "$dir/data" -m immediate stop >/dev/null 2>&1 || true
        fi
        rm -rf "$dir"
        unset PHRI_TEST_POSTGRES_URL
        _phri_pg_log "stopped and removed $dir"
        return 0
    fi

    # Already running from an earlier call?
    if [ -f "$dir/url" ] && [ -f "$dir/port" ] \
        && "$bindir/pg_isready" -q -h 127.0.0.1 -p "$(cat "$dir/port")" >/dev/null 2>&1; then
        url="$(cat "$dir/url")"
        export PHRI_TEST_POSTGRES_URL="$url"
        echo "$url"
        return 0
    fi
    if [ -d "$dir" ]; then
        _phri_pg_log "removing stale cluster in $dir"
        if [ -d "$dir/data" ]; then
            _phri_pg_as "$bindir/pg_ctl" -D "$dir/data" -m immediate stop >/dev/null 2>&1 || true
        fi
        rm -rf "$dir"
    fi

    port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')" \
        || { _phri_pg_log "could not find a free port"; return 1; }

    mkdir -p "$dir" && chmod 700 "$dir" || return 1
    if [ -n "$run_as" ]; then chown "$run_as" "$dir" || return 1; fi
    if ! _phri_pg_as "$bindir/initdb" -D "$dir/data" -U postgres --auth=trust \
        --encoding=UTF8 --locale=C >"$dir/initdb.log" 2>&1; then
        _phri_pg_log "initdb failed, see $dir/initdb.log:"
        tail -n 20 "$dir/initdb.log" >&2
        return 1
    fi
    if ! _phri_pg_as "$bindir/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
        -o "-c listen_addresses=127.0.0.1 -p $port -k $dir -c max_connections=100 -c fsync=off" \
        start >/dev/null 2>&1; then
        _phri_pg_log "server did not start, see $dir/server.log:"
        tail -n 20 "$dir/server.log" >&2
        return 1
    fi
    if ! _phri_pg_as "$bindir/createdb" -h 127.0.0.1 -p "$port" -U postgres "$db"; then
        _phri_pg_log "createdb $db failed"
        return 1
    fi
    url="postgresql://postgres@127.0.0.1:$port/$db"
    echo "$port" >"$dir/port"
    echo "$url" >"$dir/url"
    export PHRI_TEST_POSTGRES_URL="$url"
    _phri_pg_log "PostgreSQL running on 127.0.0.1:$port (data in $dir/data)"
    echo "$url"
}

_phri_pg_main "$@"
_phri_pg_rc=$?
unset -f _phri_pg_main _phri_pg_log _phri_pg_as
if [ "${BASH_SOURCE[0]}" = "$0" ]; then exit "$_phri_pg_rc"; else return "$_phri_pg_rc"; fi
