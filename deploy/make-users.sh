#!/usr/bin/env sh
# Make users.txt (user:password per line, 0600) for a router's
# transport/auth/usrpwd/dictionary_file, with a random password per node,
# and print each node's password for its own config's
# transport/auth/usrpwd/password.
#   deploy/make-users.sh OUT_FILE NODE...
# Example (layout 2): deploy/make-users.sh /etc/flatland/users.txt planner rig1 rig2 operator viewer
set -eu
[ $# -ge 2 ] || { echo "usage: $0 OUT_FILE NODE..." >&2; exit 2; }
out=$1; shift
umask 077
: > "$out"
for node in "$@"; do
    pw=$(od -An -N18 -tx1 /dev/urandom | tr -d ' \n')
    printf '%s:%s\n' "$node" "$pw" >> "$out"
    printf '%s\t%s\n' "$node" "$pw"
done
echo "wrote $out (0600): copy each password into that node's config, never into version control" >&2
