#!/usr/bin/env bash
# A throwaway PostgreSQL for the tests and benchmarks: Debian's server, run
# as its own user (it refuses root) in a fresh temporary directory, on a
# loopback port, with trust authentication (nothing but this machine reaches
# it). Prints the DSN on stdout; everything else goes to stderr.
#
#   dsn=$(scripts/postgres.sh start)     starts one (idempotent per directory)
#   scripts/postgres.sh halt             stops it, keeping its data (`start` again)
#   scripts/postgres.sh stop             stops it and removes its directory
#
# The directory is $HIMAP_PG_DIR (default /tmp/himap-pg); the port
# $HIMAP_PG_PORT, or else the first free one from 25432 (kept in the
# directory, so that a second `start` finds the same server): below Linux's
# ephemeral range (32768 up), where a client connection could hold the port
# while the server is down.
set -euo pipefail

dir=${HIMAP_PG_DIR:-/tmp/himap-pg}
user=postgres

# Whether something listens on loopback port $1.
in_use() { (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
free_port() {
  local p
  for p in $(seq 25432 25631); do
    in_use "$p" || { echo "$p"; return; }
  done
  echo "no free port from 25432 to 25631" >&2
  return 1
}

bin=""
for candidate in /usr/lib/postgresql/*/bin; do
  [ -x "$candidate/pg_ctl" ] && bin=$candidate
done
if [ -z "$bin" ]; then
  bin=$(dirname "$(command -v pg_ctl 2>/dev/null || echo /nonexistent/pg_ctl)")
fi
[ -x "$bin/pg_ctl" ] || { echo "no PostgreSQL server found (Debian: apt-get install postgresql)" >&2; exit 1; }

# Runs a server binary as the server's user (or as ourselves when not root).
as_user() {
  if [ "$(id -u)" -eq 0 ]; then
    runuser -u "$user" -- "$@"
  else
    "$@"
  fi
}

case "${1:-}" in
  start)
    if [ ! -f "$dir/data/PG_VERSION" ]; then
      mkdir -p "$dir"
      if [ "$(id -u)" -eq 0 ]; then chown "$user" "$dir"; fi
      as_user "$bin/initdb" -D "$dir/data" -U himap --auth=trust --encoding=UTF8 >"$dir/initdb.log" 2>&1 \
        || { cat "$dir/initdb.log" >&2; exit 1; }
    fi
    if [ -f "$dir/port" ]; then
      port=$(cat "$dir/port")
    else
      port=${HIMAP_PG_PORT:-$(free_port)}
      echo "$port" >"$dir/port"
    fi
    if ! as_user "$bin/pg_ctl" -D "$dir/data" status >/dev/null 2>&1; then
      as_user "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
        -o "-p $port -k $dir -c listen_addresses=127.0.0.1 -c fsync=on -c max_connections=200" start >&2 \
        || { cat "$dir/server.log" >&2; exit 1; }
    fi
    echo "postgres://himap@127.0.0.1:$port/postgres"
    ;;
  halt)
    as_user "$bin/pg_ctl" -D "$dir/data" -m fast -w stop >&2
    ;;
  stop)
    if [ -d "$dir/data" ]; then
      as_user "$bin/pg_ctl" -D "$dir/data" -m fast -w stop >&2 || true
    fi
    rm -rf "$dir"
    ;;
  *)
    echo "usage: $0 start|halt|stop" >&2
    exit 2
    ;;
esac
