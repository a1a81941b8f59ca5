"""Check a candump -l log written by spanwatch against python-can's reader.

Usage: check_candump.py LOG [SIDECAR]   (SIDECAR defaults to LOG + ".json")

The sidecar (written by the Rust test ingest::can::assemble::tests::interop_candump_log)
lists every frame: time_us, channel, id, extended, fd, brs, esi, data (hex). Every
message python-can's CanutilsLogReader yields must match its entry. Exit 0 = OK.
"""
import json
import sys

import can


def main() -> int:
    log = sys.argv[1]
    side = sys.argv[2] if len(sys.argv) > 2 else log + ".json"
    want = json.load(open(side))
    got = list(can.CanutilsLogReader(log))
    fails = []
    if len(got) != len(want):
        fails.append(f"{len(got)} frames read, sidecar has {len(want)}")
    for i, (m, w) in enumerate(zip(got, want)):
        checks = {
            "id": (m.arbitration_id, w["id"]),
            "extended": (m.is_extended_id, w["extended"]),
            "fd": (m.is_fd, w["fd"]),
            "brs": (m.bitrate_switch, w["brs"]),
            "esi": (m.error_state_indicator, w["esi"]),
            "len": (len(m.data), len(w["data"]) // 2),
            "data": (bytes(m.data).hex(), w["data"]),
            "time_us": (round(m.timestamp * 1e6), w["time_us"]),
            "channel": (m.channel, w["channel"]),
        }
        for k, (a, b) in checks.items():
            # A float of ~1.7e9 s holds microseconds to +-0.2 us.
            if k == "time_us" and abs(a - b) <= 1:
                continue
            if a != b:
                fails.append(f"frame {i} {k}: python-can {a!r}, spanwatch {b!r}")
    n_fd = sum(1 for m in got if m.is_fd)
    print(f"python-can {can.__version__}: {len(got)} frames ({n_fd} FD) read from {log}")
    for f in fails[:20]:
        print("FAIL", f)
    print(f"{len(got) - len({f.split()[1] for f in fails if f.startswith('frame')})} passed, "
          f"{len(fails)} failed")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
