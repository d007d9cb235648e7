#!/bin/sh
# Debian's redis-server, started without a configuration file, keeps protected mode on and refuses
# every client that is not on the loopback; the public redis image turns it off, since a container's
# port is reached only through its network.  The compose file's own options follow and win.
set -e
if [ "${1:-}" = "redis-server" ]; then
    shift
    exec redis-server --protected-mode no "$@"
fi
exec "$@"
