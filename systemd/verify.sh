#!/bin/sh
# Checks systemd/spanwatch.service: `systemd-analyze verify` (with a stub
# binary at the ExecStart path when none is installed) and the offline
# security exposure score (fails above 2.5). Usage: systemd/verify.sh
set -eu
here=$(cd "$(dirname "$0")" && pwd)
unit="$here/spanwatch.service"
if ! command -v systemd-analyze >/dev/null 2>&1; then
    echo "systemd-analyze not found (apt-get install systemd)" >&2
    exit 1
fi
stub=""
if [ ! -x /usr/local/bin/spanwatch ]; then
    # verify checks that ExecStart's binary exists; a stub stands in for it.
    mkdir -p /usr/local/bin
    printf '#!/bin/sh\nexit 0\n' > /usr/local/bin/spanwatch
    chmod 755 /usr/local/bin/spanwatch
    stub=/usr/local/bin/spanwatch
fi
trap '[ -n "$stub" ] && rm -f "$stub"' EXIT
out=$(systemd-analyze verify "$unit" 2>&1) || { echo "$out" >&2; exit 1; }
# Warnings about other units on this machine are not ours.
if echo "$out" | grep -q "spanwatch.service"; then
    echo "$out" >&2
    exit 1
fi
echo "systemd-analyze verify: ok"
sec=$(systemd-analyze security --offline=yes "$unit" 2>&1) || true
echo "$sec" | tail -n 1
score=$(echo "$sec" | sed -n 's/.*Overall exposure level for spanwatch.service: \([0-9.]*\).*/\1/p')
if [ -z "$score" ]; then
    echo "no exposure score in systemd-analyze output" >&2
    exit 1
fi
awk -v s="$score" 'BEGIN { exit !(s <= 2.5) }' || { echo "exposure $score > 2.5" >&2; exit 1; }
echo "exposure $score (target <= 2.5): ok"
