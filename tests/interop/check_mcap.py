#!/usr/bin/env python3
"""Check a spanwatch recording with the standard Python MCAP tooling only.

Usage: check_mcap.py FILE.mcap [--require TOPIC]...

Opens FILE with the `mcap` reader and decodes every message of every topic:
ros2msg/cdr through `mcap_ros2.decoder.DecoderFactory`, json with json.loads,
and validates every JSON message against its channel's JSON schema with the
`jsonschema` package (the schema checked as a schema first). Checks format v1
(docs/replay-format.md); each --require TOPIC must have messages; prints a
summary; exits 1 on any failure, 2 on usage errors.
"""

import json
import math
import sys
from collections import Counter

import jsonschema
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

ACCEL_SCHEMA = """# One block of synchronously sampled accelerations, in m/s^2.
uint64 first_sample_ns
uint64 seq
float64 sample_rate_hz
string[] channels
float32[] data
"""
TRIAL_FIELDS = {
    "trial": str, "subject": str, "mass_kg": (int, float), "step_hz": (int, float),
    "speed_mps": (int, float), "direction": str, "lane_y_m": (int, float),
    "enter_ns": int, "exit_ns": int,
}


def main(path, required=()):
    failures = []
    validators = {}

    def fail(msg):
        if len(failures) < 50:
            print("FAIL:", msg)
        failures.append(msg)

    counts = Counter()
    last_seq = None
    last_time = None
    channel_sets = Counter()
    samples = 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        factory = DecoderFactory()
        decoders = {}
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section")
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] += 1
            if channel.topic == "/accel":
                if schema is None or schema.encoding != "ros2msg" or schema.name != "spanwatch_msgs/msg/AccelBlock":
                    fail(f"/accel schema {schema and (schema.name, schema.encoding)}")
                elif schema.data.decode() != ACCEL_SCHEMA:
                    fail("/accel schema text differs from the contract")
                if channel.message_encoding != "cdr":
                    fail(f"/accel message encoding {channel.message_encoding}")
                if message.data[:4] != b"\x00\x01\x00\x00":
                    fail(f"/accel encapsulation header {message.data[:4].hex()}")
                # Goes through the ROS 2 decoder, not our own parsing.
                if schema.id not in decoders:
                    decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
                try:
                    m = decoders[schema.id](message.data)
                except Exception as e:  # the decoder raises various types on bad CDR
                    fail(f"/accel @ {message.log_time}: ROS 2 decoder failed: {e!r}")
                    continue
                chans = list(m.channels)
                if not chans or len(set(chans)) != len(chans):
                    fail(f"seq {m.seq}: bad channel list {chans}")
                    continue
                if len(m.data) % len(chans) != 0:
                    fail(f"seq {m.seq}: len(data)={len(m.data)} not a multiple of {len(chans)}")
                if last_seq is not None and m.seq <= last_seq:
                    fail(f"seq not increasing: {last_seq} -> {m.seq}")
                if last_seq is not None and m.seq != last_seq + 1:
                    print(f"note: seq jump {last_seq} -> {m.seq}")
                last_seq = m.seq
                if message.log_time != m.first_sample_ns or message.publish_time != m.first_sample_ns:
                    fail(f"seq {m.seq}: log_time {message.log_time} publish_time {message.publish_time} "
                         f"!= first_sample_ns {m.first_sample_ns}")
                if last_time is not None and m.first_sample_ns < last_time:
                    fail(f"seq {m.seq}: time goes backwards")
                last_time = m.first_sample_ns
                if not (m.sample_rate_hz > 0 and math.isfinite(m.sample_rate_hz)):
                    fail(f"seq {m.seq}: sample rate {m.sample_rate_hz}")
                channel_sets[tuple(chans)] += 1
                samples += len(m.data) // len(chans)
            elif channel.message_encoding == "json":
                if schema is None or schema.encoding != "jsonschema":
                    fail(f"{channel.topic}: schema encoding {schema and schema.encoding}")
                elif schema.id not in validators:
                    try:
                        doc = json.loads(schema.data)
                        cls = jsonschema.validators.validator_for(doc)
                        cls.check_schema(doc)
                        validators[schema.id] = cls(doc)
                    except (ValueError, jsonschema.exceptions.SchemaError) as e:
                        fail(f"{channel.topic}: schema {schema.name} is not a valid JSON schema: {e}")
                        validators[schema.id] = None
                try:
                    v = json.loads(message.data)
                except ValueError as e:
                    fail(f"{channel.topic} @ {message.log_time}: bad JSON: {e}")
                    continue
                validator = validators.get(schema.id) if schema is not None else None
                if validator is not None:
                    for err in validator.iter_errors(v):
                        where = "/".join(str(p) for p in err.absolute_path) or "(top)"
                        fail(f"{channel.topic} @ {message.log_time}: {where}: {err.message}")
                if channel.topic == "/campaign/trial":
                    if schema.name != "spanwatch.Trial":
                        fail(f"trial schema name {schema.name}")
                    for k, t in TRIAL_FIELDS.items():
                        if k not in v or not isinstance(v[k], t) or isinstance(v[k], bool):
                            fail(f"trial {v.get('trial')}: field {k} missing or not {t}")
                    if v.get("direction") not in ("+x", "-x"):
                        fail(f"trial {v.get('trial')}: direction {v.get('direction')}")
                    if message.log_time != v.get("enter_ns"):
                        fail(f"trial {v.get('trial')}: log_time != enter_ns")
                    if isinstance(v.get("exit_ns"), int) and v["exit_ns"] < v.get("enter_ns", 0):
                        fail(f"trial {v.get('trial')}: exit before enter")
            else:
                fail(f"{channel.topic}: no decoder for encoding {channel.message_encoding}")

        metadata = {r.name: r.metadata for r in reader.iter_metadata()}

    camp = metadata.get("spanwatch.campaign")
    if camp is None:
        fail("no spanwatch.campaign metadata")
    else:
        if camp.get("format") != "1":
            fail(f"format {camp.get('format')}")
        if camp.get("synthetic") not in ("true", "false"):
            fail(f"synthetic {camp.get('synthetic')}")
        for k in ("bridge", "description"):
            if k not in camp:
                fail(f"spanwatch.campaign lacks {k}")
    sensors = metadata.get("spanwatch.sensors")
    if sensors is None:
        fail("no spanwatch.sensors metadata")
    else:
        for cid, val in sensors.items():
            parts = val.split(",")
            if len(parts) != 3 or not parts[2]:
                fail(f"sensor {cid}: {val!r}")
                continue
            try:
                [float(p) for p in parts[:2]]  # 'nan' parses, as the contract allows
            except ValueError:
                fail(f"sensor {cid}: {val!r}")
        for chans in channel_sets:
            missing = [c for c in chans if c not in sensors]
            if missing:
                fail(f"channels without a sensors entry: {missing}")
    if counts["/accel"] == 0:
        fail("no /accel messages")
    for topic in required:
        if counts[topic] == 0:
            fail(f"no {topic} messages")

    print(f"file: {path}")
    for topic, n in sorted(counts.items()):
        print(f"  {topic}: {n} messages")
    for chans, n in channel_sets.items():
        print(f"  channel set of {len(chans)} ({chans[0]}..{chans[-1]}): {n} blocks")
    print(f"  samples per channel: {samples}")
    print(f"  metadata: {sorted(metadata)}")
    print(f"  JSON schemas validated: {sorted(v.schema.get('title', '?') for v in validators.values() if v)}")
    if summary is not None and summary.statistics is not None:
        print(f"  summary: {summary.statistics.chunk_count} chunks, "
              f"{summary.statistics.message_count} messages")
    if failures:
        print(f"{len(failures)} FAILURES")
        return 1
    print("OK")
    return 0


if __name__ == "__main__":
    args = sys.argv[1:]
    files = [a for i, a in enumerate(args) if a != "--require" and (i == 0 or args[i - 1] != "--require")]
    required = [args[i + 1] for i, a in enumerate(args) if a == "--require" and i + 1 < len(args)]
    if len(files) != 1 or args.count("--require") != len(required):
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(files[0], required))
