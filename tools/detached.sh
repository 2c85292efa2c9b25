#!/usr/bin/env bash
# usage: bash tools/detached.sh start NAME COMMAND...   # COMMAND runs with OUT=$WORK/NAME; returns at once
#        WAIT_S=560 bash tools/detached.sh collect NAME # waits up to WAIT_S s for it to end, then packs
#                                                       # $WORK/NAME (finished or not) into $OUT/NAME.tar
#
# A job that outlives the shell (or remote command) that started it: `start` runs COMMAND in its own
# process session (setsid, nohup), so it keeps running after the caller disconnects; each `collect`
# brings back everything it wrote so far, so a host that goes away mid-job loses only what came
# after the last collect. Run `collect` again and again until it says "finished".
# Environment: WORK, the jobs' folders (default ${TMPDIR:-/tmp}/lazyrl-detached); OUT, where collect
# writes NAME.tar (default runs, relative to the current folder); WAIT_S, seconds collect waits
# for the job to end (560); TAIL, log lines collect prints (15). The command's output is
# $WORK/NAME/detached.log (in the tar); collect prints its last TAIL lines and "running" or
# "finished (rc N)".
set -u
WORK=${WORK:-${TMPDIR:-/tmp}/lazyrl-detached}; OUT=${OUT:-runs}
[ $# -ge 2 ] || { echo "detached.sh: error: usage: detached.sh start NAME COMMAND... | collect NAME" >&2; exit 2; }
verb=$1; NAME=$2; shift 2
D=$WORK/$NAME
case $verb in
  start)
    [ $# -gt 0 ] || { echo "detached.sh: error: start needs a command" >&2; exit 2; }
    rm -rf "$D"; mkdir -p "$D" || exit 1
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
