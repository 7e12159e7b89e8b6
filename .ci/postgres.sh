#!/usr/bin/env bash
# Start a throw-away PostgreSQL server for the test-suite and export SHAPELIB_TEST_PG_URL.
#
#   eval "$(.ci/postgres.sh)"        # exports SHAPELIB_TEST_PG_URL in the calling shell
#   .ci/postgres.sh stop             # stop the server and delete its data directory
#
# Installs Debian's `postgresql` package when the server binaries are missing (needs root),
# creates a cluster in a temporary directory owned by the `postgres` user (root may not run
# the server), listening on 127.0.0.1 only (no other address, socket in the data directory),
# then a login role that may create databases (the tests create one database per test) and
# the database `shapelib_test`.  Everything but the final `export ...` line goes to stderr.
#
# Environment (all optional): SHAPELIB_PG_PORT (default 55432; the next free port is taken
# when it is busy), SHAPELIB_PG_DIR (default /tmp/shapelib-pg), SHAPELIB_PG_USER
# (shapelib), SHAPELIB_PG_PASSWORD (shapelib), SHAPELIB_PG_DB (shapelib_test).
#
# The cluster is for tests only: fsync and synchronous_commit are off (a client killed with
# kill -9 still loses nothing committed; only a crash of the machine could).
set -euo pipefail

PORT="${SHAPELIB_PG_PORT:-55432}"
PGDIR="${SHAPELIB_PG_DIR:-/tmp/shapelib-pg}"
PGUSER_NAME="${SHAPELIB_PG_USER:-shapelib}"
PGPASS="${SHAPELIB_PG_PASSWORD:-shapelib}"
PGDB="${SHAPELIB_PG_DB:-shapelib_test}"

log() { echo "postgres.sh: $*" >&2; }

pg_bindir() {
    local d
    for d in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
        if [ -x "$d/initdb" ] && [ -x "$d/pg_ctl" ]; then echo "$d"; return 0; fi
    done
    return 1
}

# Run a command as the server's owner: `postgres` when we are root, else ourselves.
as_owner() {
    if [ "$(id -u)" = 0 ]; then
        runuser -u postgres -- "$@"
    else
        "$@"
    fi
}

BIN="$(pg_bindir || true)"

if [ "${1:-}" = "stop" ]; then
    if [ -n "$BIN" ] && [ -f "$PGDIR/data/postmaster.pid" ]; then
        as_owner "$BIN/pg_ctl" -D "$PGDIR/data" -m fast -w stop >&2 || true
    fi
    rm -rf "$PGDIR"
    log "stopped"
    exit 0
fi

if [ -z "$BIN" ]; then
    if [ "$(id -u)" != 0 ]; then
        log "PostgreSQL is not installed and we are not root: apt-get install -y postgresql"
        exit 1
    fi
    log "installing PostgreSQL from the Debian packages"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >&2
    apt-get install -y -q postgresql >&2
    BIN="$(pg_bindir)"
fi
log "server binaries in $BIN"

port_busy() {
    python3 - "$1" <<'EOF'
import socket, sys
s = socket.socket()
try:
    s.bind(("127.0.0.1", int(sys.argv[1])))
except OSError:
    sys.exit(0)  # busy
finally:
    s.close()
sys.exit(1)
EOF
}

DATA="$PGDIR/data"
running=0
if [ -f "$DATA/postmaster.pid" ] && as_owner "$BIN/pg_ctl" -D "$DATA" status >/dev/null 2>&1; then
    running=1
    PORT="$(sed -n 4p "$DATA/postmaster.pid")"
    log "reusing the server already running in $DATA on port $PORT"
fi

if [ "$running" = 0 ]; then
    while port_busy "$PORT"; do
        log "port $PORT is busy; trying $((PORT + 1))"
        PORT=$((PORT + 1))
    done
    rm -rf "$PGDIR"
    mkdir -p "$PGDIR"
    if [ "$(id -u)" = 0 ]; then
        chown postgres: "$PGDIR"
    fi
    chmod 700 "$PGDIR"
    pwfile="$PGDIR/.pw"
    as_owner sh -c "umask 077; printf '%s\n' '$PGPASS' > '$pwfile'"
    # Local (socket) connections of the owner need no password; TCP needs one.
    as_owner "$BIN/initdb" -D "$DATA" -U postgres --auth-local=trust \
        --auth-host=scram-sha-256 --pwfile="$pwfile" -E UTF8 --locale=C.UTF-8 >&2
    as_owner rm -f "$pwfile"
    cat <<EOF | as_owner sh -c "cat >> '$DATA/postgresql.conf'"
listen_addresses = '127.0.0.1'
port = $PORT
unix_socket_directories = '$PGDIR'
max_connections = 200
fsync = off
synchronous_commit = off
full_page_writes = off
log_min_messages = warning
EOF
    as_owner "$BIN/pg_ctl" -D "$DATA" -l "$PGDIR/server.log" -w -t 60 start >&2
    log "server started on 127.0.0.1:$PORT (log $PGDIR/server.log)"
fi

psql_owner() {
    as_owner "$BIN/psql" -h "$PGDIR" -p "$PORT" -U postgres -d postgres -v ON_ERROR_STOP=1 \
        -qtA "$@"
}

if [ "$(psql_owner -c "SELECT 1 FROM pg_roles WHERE rolname = '$PGUSER_NAME'")" != 1 ]; then
    psql_owner -c "CREATE ROLE \"$PGUSER_NAME\" LOGIN CREATEDB PASSWORD '$PGPASS'" >&2
fi
# The tests' DROP DATABASE ... WITH (FORCE) must be able to end every backend on the database,
# including one still starting up (no role yet: PostgreSQL then asks for pg_signal_backend;
# seen as "must be a member of the role whose process is being terminated" in 2 of 4 runs)
psql_owner -c "GRANT pg_signal_backend TO \"$PGUSER_NAME\"" >&2
if [ "$(psql_owner -c "SELECT 1 FROM pg_database WHERE datname = '$PGDB'")" != 1 ]; then
    psql_owner -c "CREATE DATABASE \"$PGDB\" OWNER \"$PGUSER_NAME\"" >&2
fi

SHAPELIB_TEST_PG_URL="postgresql+psycopg://$PGUSER_NAME:$PGPASS@127.0.0.1:$PORT/$PGDB"
export SHAPELIB_TEST_PG_URL
log "database $PGDB ready"
echo "export SHAPELIB_TEST_PG_URL=$SHAPELIB_TEST_PG_URL"
