#!/usr/bin/env bash
# Work longer than one device call (10 minutes), on the lent machine: start a command in its own
# process session, so that it outlives the call (while the machine stays warm, i.e. while each
# next call follows within the idle release), then collect what it wrote, call after call.
#
#   bash scripts/detached.sh start NAME COMMAND...   # COMMAND runs with OUT=$WORK/NAME (its results
#                                                    # folder); returns at once
#   WAIT_S=560 bash scripts/detached.sh collect NAME # waits up to WAIT_S for it to end, then packs
#                                                    # $WORK/NAME (finished or not) into $OUT/NAME.tar
# WORK (/tmp/detached). The command's output is $WORK/NAME/detached.log (in the tar); collect prints
# its last lines and "running" or "finished (rc N)". Each collect brings back everything so far, so
# a machine taken back mid-way loses only what came after the last collect.
set -u
WORK=${WORK:-/tmp/detached}; OUT=${OUT:-/tmp/out}
verb=${1:?usage: detached.sh start NAME COMMAND... | collect NAME}; NAME=${2:?NAME}; shift 2
D=$WORK/$NAME
case $verb in
  start)
    [ $# -gt 0 ] || { echo "detached.sh: error: start needs a command" >&2; exit 2; }
    rm -rf "$D"; mkdir -p "$D"
    OUT=$D setsid nohup bash -c '"$@"; echo $? > "$OUT/rc"' detached "$@" > "$D/detached.log" 2>&1 < /dev/null &
    echo $! > "$WORK/$NAME.pid"; echo "started $NAME: pid $!" ;;
  collect)
    [ -d "$D" ] || { echo "detached.sh: error: nothing started as $NAME under $WORK" >&2; exit 2; }
    end=$((SECONDS + ${WAIT_S:-560}))
    while [ ! -f "$D/rc" ] && [ $SECONDS -lt $end ]; do sleep 1; done
    tail -n ${TAIL:-15} "$D/detached.log" | tr '\r' '\n' | grep -v -i "warp\|warn" | tail -n ${TAIL:-15}
    mkdir -p "$OUT" && tar -C "$WORK" -cf "$OUT/$NAME.tar" "$NAME"
    if [ -f "$D/rc" ]; then echo "finished (rc $(cat "$D/rc")): $OUT/$NAME.tar"; else echo "running: $OUT/$NAME.tar so far"; fi ;;
  *) echo "detached.sh: error: unknown verb '$verb' (valid: start, collect)" >&2; exit 2 ;;
esac
