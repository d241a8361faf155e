#!/bin/sh
# Records the log the regression test replays: 2 s of the paper's Example 1 (the MTJ case) over the virtual bus,
# frames protected by E2E and not authenticated (no key to keep beside a test), and keeps of the run only what a
# replay reads: the CAN log, the resolved scenario and the DBC (for reading the log with other tools).
# Run it again after a change of the controller that is meant to move its commands, and commit the new log.
set -e
here=$(dirname "$0")
mtjsim run example1 --set timing.duration=2 --set bus.interface=virtual --set security.auth=none \
    --no-plots --out "$here/recorded.new"
mkdir -p "$here/recorded"
for f in bus.blf scenario.json bus.dbc; do cp "$here/recorded.new/$f" "$here/recorded/$f"; done
rm -rf "$here/recorded.new"
echo "recorded: $here/recorded/bus.blf"
