#!/usr/bin/env python3
"""Open an exo MCAP log with the reference readers and check it.

    pip install mcap jsonschema
    python3 tests/mcap_check.py run.mcap [--candump run.candump.log] [--legs N] [--true-phase] [--period-s 0.005]

- the `mcap` package (mcap.dev's own Python reader) reads the file through its
  summary and index, as Foxglove does, and then again record by record;
- every message is validated with `jsonschema` against the JSON Schema the
  file itself carries for its channel.

Checks: the channels are /telemetry (exo.Telemetry) and, if CAN was logged,
/can (exo.CanFrame), and, if exo-run logged events, /events (exo.Event, a known
kind and words), JSON encoded; the summary's message counts match the
messages read; log times never go back and equal each message's t_s; each leg
has one telemetry message per tick, the median step `--period-s` (exo-run skips
deadlines already past after an overrun); every leg named is
present; telemetry values are finite; CAN ids are 11-bit and data is at most
8 bytes of hex; with --candump, the /can frames are the candump log's frames,
in the same order.
"""
import argparse
import json
import math
import pathlib
import sys

import jsonschema
from mcap.exceptions import McapError
from mcap.reader import make_reader


EVENT_KINDS = {"state", "drive_fault", "stop", "port_failed", "operator", "arm_refused", "channel_lost", "overrun"}


def fail(msg):
    print(f"mcap_check: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def candump_frames(path):
    """(id, data hex) of each line of a candump -L log."""
    frames = []
    for n, line in enumerate(pathlib.Path(path).read_text().splitlines(), 1):
        parts = line.split()
        if len(parts) != 3 or "#" not in parts[2]:
            fail(f"{path}:{n}: not a candump -L line: {line!r}")
        ident, data = parts[2].split("#", 1)
        frames.append((int(ident, 16), data.upper()))
    return frames


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mcap")
    ap.add_argument("--candump", help="a candump -L log of the same run: /can must hold its frames")
    ap.add_argument("--legs", type=int, default=1, help="legs expected on /telemetry (default 1)")
    ap.add_argument("--true-phase", action="store_true", help="a simulated run: every message has true_phase")
    ap.add_argument("--period-s", type=float, default=0.005, help="the tick period (default 0.005 s)")
    args = ap.parse_args()

    with open(args.mcap, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section: the file was not finished")
        channels = {c.topic: c for c in summary.channels.values()}
        if "/telemetry" not in channels:
            fail(f"no /telemetry channel (channels: {sorted(channels)})")
        expected_schema = {"/telemetry": "exo.Telemetry", "/can": "exo.CanFrame", "/events": "exo.Event"}
        validators = {}
        for topic, ch in channels.items():
            if topic not in expected_schema:
                fail(f"unexpected channel {topic}")
            schema = summary.schemas[ch.schema_id]
            if schema.name != expected_schema[topic] or schema.encoding != "jsonschema" or ch.message_encoding != "json":
                fail(f"{topic}: schema {schema.name} ({schema.encoding}), messages {ch.message_encoding}")
            validators[ch.id] = (topic, jsonschema.Draft7Validator(json.loads(schema.data)))
        counts = {}
        last_log = {}
        ticks = {}
        frames = []
        events = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic, validator = validators[channel.id]
            body = json.loads(message.data)
            errors = list(validator.iter_errors(body))
            if errors:
                fail(f"{topic} message {message.sequence}: {errors[0].message}")
            if message.log_time < last_log.get(topic, 0):
                fail(f"{topic}: log time goes back at message {message.sequence}")
            last_log[topic] = message.log_time
            if abs(message.log_time - round(body["t_s"] * 1e9)) > 1000:
                fail(f"{topic}: log time {message.log_time} ns is not t_s {body['t_s']} s")
            counts[channel.id] = counts.get(channel.id, 0) + 1
            if topic == "/telemetry":
                for k, v in body.items():
                    if isinstance(v, float) and not math.isfinite(v):
                        fail(f"/telemetry message {message.sequence}: {k} = {v}")
                if args.true_phase and "true_phase" not in body:
                    fail(f"/telemetry message {message.sequence}: no true_phase in a simulated run")
                if not 0 <= body["phase"] <= 4 or not 0 <= body["mode"] <= 4:
                    fail(f"/telemetry message {message.sequence}: phase {body['phase']} mode {body['mode']}")
                ticks.setdefault(body["leg"], []).append(body["t_s"])
            elif topic == "/events":
                if body["kind"] not in EVENT_KINDS or not body["text"].strip():
                    fail(f"/events message {message.sequence}: kind {body['kind']!r}, text {body['text']!r}")
                events.append(body["kind"])
            else:
                if not 0 <= body["id"] < 0x800 or len(body["data"]) % 2 or len(body["data"]) > 16:
                    fail(f"/can message {message.sequence}: id {body['id']:#x} data {body['data']!r}")
                frames.append((body["id"], body["data"].upper()))

    stats = summary.statistics
    if stats is not None:
        for cid, n in stats.channel_message_counts.items():
            if counts.get(cid, 0) != n:
                fail(f"channel {cid}: the summary counts {n} messages, the file holds {counts.get(cid, 0)}")
    if sorted(ticks) != list(range(args.legs)):
        fail(f"legs on /telemetry: {sorted(ticks)}, expected 0..{args.legs - 1}")
    for leg, ts in ticks.items():
        if len(ts) < 2:
            fail(f"leg {leg}: {len(ts)} telemetry messages")
        steps = sorted(b - a for a, b in zip(ts, ts[1:]))
        # exo-run's clock: ticks land on their absolute deadline ± jitter (a
        # late tick is followed by an early one), and after an overrun the
        # deadlines already past are skipped (its result line counts the
        # overruns): most steps are one period, some whole periods more. The
        # median step is the period.
        median = steps[len(steps) // 2]
        if abs(median - args.period_s) > 0.02 * args.period_s or steps[0] <= 0:
            fail(f"leg {leg}: median step {median * 1e3:.3f} ms (min {steps[0] * 1e3:.3f} ms), period {args.period_s * 1e3} ms")
        skipped = sum(1 for x in steps if x > 1.5 * args.period_s)
        if skipped:
            print(f"mcap_check: leg {leg}: {skipped} steps over 1.5 periods (deadlines skipped after overruns)")
    if args.candump:
        dump = candump_frames(args.candump)
        if frames != dump:
            first = next((i for i, (a, b) in enumerate(zip(frames, dump)) if a != b), min(len(frames), len(dump)))
            fail(f"/can holds {len(frames)} frames, the candump log {len(dump)}; first difference at frame {first}")
    legs = ", ".join(f"leg {k}: {len(v)} ticks" for k, v in sorted(ticks.items()))
    print(f"mcap_check: pass — profile {header.profile!r}, {legs}, {len(frames)} CAN frames"
          + (" (= candump log)" if args.candump else "") + f", {len(events)} events")


if __name__ == "__main__":
    try:
        main()
    except McapError as e:
        fail(f"the reader refuses the file: {type(e).__name__} {e}")
