#!/usr/bin/env sh
# One HIL run: the TurtleBot3 emulator and `drake-mpccbf hil` as two processes over Cyclone DDS on
# loopback, inside a private network namespace (root: `unshare -n`), as tests/test_hil.py does.
# Usage: sudo benchmarks/hil_loopback.sh [SCENARIO] [OUT]   -> OUT/summary.json, OUT/run.mcap
set -eu
SCENARIO=${1:-paper-static}
OUT=$(realpath -m "${2:-runs/hil}")
CONFIG=$(python3 -c "import drake_mpccbf.hardware as h, pathlib; print(pathlib.Path(h.__file__).with_name('cyclonedds-loopback.xml'))")
exec unshare -n sh -c "
ip link set lo up
export CYCLONEDDS_URI=file://$CONFIG
drake-mpccbf turtlebot3-emulator --scenario $SCENARIO > /dev/null 2>&1 &
EMU=\$!
drake-mpccbf hil --scenario $SCENARIO --out $OUT | grep -E '\"(reached|time_s|min_h_static|fallback_steps|median|p99)\"|_ms\"'
CODE=\$?
kill -TERM \$EMU; wait \$EMU
exit \$CODE
"
