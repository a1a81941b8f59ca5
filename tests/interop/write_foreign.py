#!/usr/bin/env python3
"""Write synthetic format-v1 recordings with the Python `mcap` writer, as other people's tools write them.

Usage: write_foreign.py OUT_DIR [--seconds S] [--rate HZ] [--channels A01,A02,...]
                                [--variants zstd,lz4,none,unchunked,zstd-bare] [--seed N]
                                [--chunk-size BYTES]

No spanwatch code: the `mcap` writer frames the file, `mcap_ros2`'s serializer encodes the
`/accel` CDR. Every variant holds the same data (docs/replay-format.md, format v1):

  zstd       chunked, zstd (the writer's default), message indexes, full summary
  lz4        chunked, lz4 (LZ4 frame format)
  none       chunked, uncompressed
  unchunked  messages at the top level (use_chunking=False)
  zstd-bare  chunked, zstd, no indexes, no statistics, no summary section at all

and beside the spanwatch topics an extra ros2msg topic and a schemaless JSON topic, an
attachment and a foreign metadata record. The data are synthetic (metadata synthetic=true):
ambient noise and one walker crossing that drives the first vertical mode, quantised to a
16-bit ADC's step, with one block left out just after the crossing (a seq jump).

OUT_DIR/expected.json holds what a reader must find, computed here from the float32 values
written: blocks and their seqs, channels, samples per channel, per channel max |a| and the sum
of all samples in order, the trial, the foreign message counts.
"""

import argparse
import json
import math
import os
import random
import struct
import sys
from array import array

from mcap.writer import CompressionType, IndexType, Writer
from mcap_ros2._dynamic import serialize_dynamic

ACCEL_SCHEMA_NAME = "spanwatch_msgs/msg/AccelBlock"
# docs/replay-format.md, byte for byte.
ACCEL_SCHEMA = """# One block of synchronously sampled accelerations, in m/s^2.
uint64 first_sample_ns
uint64 seq
float64 sample_rate_hz
string[] channels
float32[] data
"""
TRIAL_SCHEMA = {
    "title": "spanwatch.Trial",
    "type": "object",
    "properties": {k: {"type": t} for k, t in [
        ("trial", "string"), ("subject", "string"), ("mass_kg", "number"),
        ("step_hz", "number"), ("speed_mps", "number"), ("direction", "string"),
        ("lane_y_m", "number"), ("enter_ns", "integer"), ("exit_ns", "integer")]},
}
FOREIGN_SCHEMA_NAME = "foreign_msgs/msg/Reading"
FOREIGN_SCHEMA = "float64 value\nstring unit\n"

SPAN_M = 9.7
T0_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z
BLOCK = 256
LSB = 2.0 ** -12  # m/s^2 per ADC step
MODE_HZ = 7.66
MODE_DAMPING = 0.015

VARIANTS = {
    "zstd": dict(compression=CompressionType.ZSTD),
    "lz4": dict(compression=CompressionType.LZ4),
    "none": dict(compression=CompressionType.NONE),
    "unchunked": dict(use_chunking=False),
    "zstd-bare": dict(compression=CompressionType.ZSTD, index_types=IndexType.NONE,
                      use_statistics=False, use_summary_offsets=False,
                      repeat_channels=False, repeat_schemas=False),
}


def sensor_xy(cid):
    """Reference layout: An is section (n-1)//3 + 1 at x/L = section/8, left/centre/right."""
    n = int(cid[1:])
    return (n - 1) // 3 + 1, [-0.75, 0.0, 0.75][(n - 1) % 3]


def samples(args):
    """Float32 samples, sample-major, and the trial; deterministic for a seed."""
    rng = random.Random(args.seed)
    n_ch = len(args.channels)
    shape = [math.sin(math.pi * sensor_xy(c)[0] / 8) for c in args.channels]
    n = int(args.seconds * args.rate) // BLOCK * BLOCK
    enter_s, speed = 2.0, 1.3
    exit_s = enter_s + SPAN_M / speed
    trial = {
        "trial": "S1-T1", "subject": "S1", "mass_kg": 70.8, "step_hz": 1.9,
        "speed_mps": speed, "direction": "+x", "lane_y_m": 0.0,
        "enter_ns": T0_NS + int(enter_s * 1e9), "exit_ns": T0_NS + int(exit_s * 1e9),
    }
    w = 2 * math.pi * MODE_HZ
    data = array("f")
    for k in range(n):
        t = k / args.rate
        if enter_s <= t <= exit_s:
            # The 4th step harmonic near resonance, weighted by the walker's place on the mode.
            force = math.sin(math.pi * speed * (t - enter_s) / SPAN_M)
            resp = 0.6 * force * math.sin(2 * math.pi * 4 * 1.9 * t)
        elif t > exit_s:
            # The free decay of the mode after the walker has left.
            resp = 0.05 * math.exp(-MODE_DAMPING * w * (t - exit_s)) * math.sin(w * (t - exit_s))
        else:
            resp = 0.0
        for c in range(n_ch):
            a = shape[c] * resp + 0.004 * rng.gauss(0.0, 1.0)
            data.append(round(a / LSB) * LSB)
    return data, n, trial


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out_dir")
    p.add_argument("--seconds", type=float, default=14.0)
    p.add_argument("--rate", type=float, default=5120.0)
    p.add_argument("--channels", default=",".join(f"A{i:02d}" for i in range(1, 19)))
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--seed", type=int, default=12)
    p.add_argument("--chunk-size", type=int, default=1024 * 1024, help="the writer's default: 1 MiB")
    args = p.parse_args()
    args.channels = args.channels.split(",")
    variants = args.variants.split(",")
    for v in variants:
        if v not in VARIANTS:
            p.error(f"unknown variant {v}")
    os.makedirs(args.out_dir, exist_ok=True)

    data, n, trial = samples(args)
    n_ch = len(args.channels)
    n_blocks = n // BLOCK
    # A seq jump just after the trial's window (exit + 1 s), if the recording lasts that long.
    exit_s = (trial["exit_ns"] - T0_NS) / 1e9
    dropped = math.ceil((exit_s + 1.05) * args.rate / BLOCK)
    encode_accel = serialize_dynamic(ACCEL_SCHEMA_NAME, ACCEL_SCHEMA)[ACCEL_SCHEMA_NAME]
    encode_reading = serialize_dynamic(FOREIGN_SCHEMA_NAME, FOREIGN_SCHEMA)[FOREIGN_SCHEMA_NAME]

    # One time-ordered list of (log_time, topic, payload), encoded once for every variant.
    messages = []
    seqs = []
    abs_max = [0.0] * n_ch
    sums = [0.0] * n_ch
    for b in range(n_blocks):
        first_ns = T0_NS + round(b * BLOCK * 1e9 / args.rate)
        if b == dropped:
            continue
        block = data[b * BLOCK * n_ch:(b + 1) * BLOCK * n_ch]
        for i, v in enumerate(block):
            c = i % n_ch
            abs_max[c] = max(abs_max[c], abs(v))
            sums[c] += v
        seqs.append(b)
        messages.append((first_ns, "/accel", encode_accel({
            "first_sample_ns": first_ns, "seq": b, "sample_rate_hz": args.rate,
            "channels": args.channels, "data": block.tolist(),
        })))
    messages.append((trial["enter_ns"], "/campaign/trial", json.dumps(trial).encode()))
    seconds = int(n / args.rate)
    readings = [(T0_NS + s * 1_000_000_000, "/foreign/temperature",
                 encode_reading({"value": 4.5 + 0.1 * s, "unit": "degC"})) for s in range(seconds)]
    notes = [(T0_NS + s * 1_000_000_000 + 1, "/foreign/notes",
              json.dumps({"note": f"operator note {s}"}).encode()) for s in range(0, seconds, 5)]
    messages += readings + notes
    messages.sort(key=lambda m: m[0])

    campaign = {
        "format": "1", "bridge": "FRP footbridge (synthetic)", "synthetic": "true",
        "description": "synthetic: written by the Python mcap writer "
                       "(tests/interop/write_foreign.py), not by spanwatch",
    }
    sensors = {}
    for cid in args.channels:
        section, y = sensor_xy(cid)
        sensors[cid] = f"{section / 8 * SPAN_M:g},{y:g},z"

    for v in variants:
        path = os.path.join(args.out_dir, f"{v}.mcap")
        with open(path, "wb") as f:
            w = Writer(f, chunk_size=args.chunk_size, **VARIANTS[v])
            w.start(profile="ros2", library="tests/interop/write_foreign.py")
            # Metadata right after the header, where spanwatch looks in a file without a summary.
            w.add_metadata("spanwatch.campaign", campaign)
            w.add_metadata("spanwatch.sensors", sensors)
            w.add_metadata("foreign.origin", {"tool": "python mcap writer", "site": "test bench"})
            accel_schema = w.register_schema(ACCEL_SCHEMA_NAME, "ros2msg", ACCEL_SCHEMA.encode())
            trial_schema = w.register_schema("spanwatch.Trial", "jsonschema",
                                             json.dumps(TRIAL_SCHEMA).encode())
            reading_schema = w.register_schema(FOREIGN_SCHEMA_NAME, "ros2msg", FOREIGN_SCHEMA.encode())
            channel = {
                "/accel": w.register_channel("/accel", "cdr", accel_schema),
                "/campaign/trial": w.register_channel("/campaign/trial", "json", trial_schema),
                "/foreign/temperature": w.register_channel("/foreign/temperature", "cdr", reading_schema),
                "/foreign/notes": w.register_channel("/foreign/notes", "json", 0),
            }
            for i, (t, topic, payload) in enumerate(messages):
                w.add_message(channel[topic], log_time=t, data=payload, publish_time=t, sequence=i)
                if i == len(messages) // 2:
                    w.add_attachment(create_time=t, log_time=t, name="calibration.txt",
                                     media_type="text/plain",
                                     data=b"A11 sensitivity 1.02 V/g (synthetic)\n")
            w.finish()
        print(f"{path}: {os.path.getsize(path)} bytes")

    expected = {
        "blocks": len(seqs), "seqs": seqs, "channels": args.channels, "sample_rate_hz": args.rate,
        "samples_per_channel": len(seqs) * BLOCK, "abs_max": abs_max, "sums": sums,
        "trials": [trial], "foreign_messages": {"/foreign/temperature": len(readings),
                                                "/foreign/notes": len(notes)},
        "variants": variants,
    }
    with open(os.path.join(args.out_dir, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
