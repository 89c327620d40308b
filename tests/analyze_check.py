#!/usr/bin/env python3
"""Check `exo-lab analyze --json` against an independent reading of the same log.

    python3 tests/analyze_check.py RUN.mcap ANALYSIS.json [--expect-stop REASON]

mcap.dev's own Python reader reads /telemetry and /events of RUN.mcap; this
script computes per leg, over the ticks whose supervisor is "running", τ_i's
mean, population standard deviation, RMS and peak per detected phase, the
median tick step, the supervisor's spans of one state and reason, and the
events' count, and compares them with what exo-lab wrote in ANALYSIS.json
(relative 1e-9, the figures are f64 of the same JSON numbers). With
--expect-stop, some leg must have latched that reason.
"""
import argparse
import json
import math
import sys

from mcap.reader import make_reader

PHASES = ["LR", "MSt", "TSt", "ISW", "TSW"]


def fail(msg):
    print(f"analyze_check: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def close(a, b, what):
    if a is None or b is None:
        if not (a is None and (b is None or (isinstance(b, float) and math.isnan(b)))):
            fail(f"{what}: exo-lab {a}, here {b}")
        return
    if abs(a - b) > 1e-9 * max(1.0, abs(b)):
        fail(f"{what}: exo-lab {a}, here {b}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mcap")
    ap.add_argument("analysis")
    ap.add_argument("--expect-stop", help="a reason's log name some leg must have latched")
    args = ap.parse_args()
    legs, events = {}, 0
    with open(args.mcap, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            body = json.loads(message.data)
            if channel.topic == "/telemetry":
                legs.setdefault(body["leg"], []).append(body)
            elif channel.topic == "/events":
                events += 1
    got = json.load(open(args.analysis))
    if sorted(l["leg"] for l in got["legs"]) != sorted(legs):
        fail(f"legs: exo-lab {[l['leg'] for l in got['legs']]}, the log {sorted(legs)}")
    if len(got["events"]) != events:
        fail(f"events: exo-lab {len(got['events'])}, the log {events}")
    stops = []
    for g in got["legs"]:
        ticks = sorted(legs[g["leg"]], key=lambda t: t["t_s"])
        if g["ticks"] != len(ticks):
            fail(f"leg {g['leg']}: {g['ticks']} ticks, the log {len(ticks)}")
        running = [t for t in ticks if t["supervisor"] == "running"]
        for i, name in enumerate(PHASES):
            xs = [t["tau_i_nm"] for t in running if t["phase"] == i]
            row = g["phases"][i]
            if row["phase"] != name or row["ticks"] != len(xs):
                fail(f"leg {g['leg']} {name}: {row['phase']} with {row['ticks']} ticks, the log {len(xs)}")
            if xs:
                mean = sum(xs) / len(xs)
                std = math.sqrt(sum((x - mean) ** 2 for x in xs) / len(xs))
                rms = math.sqrt(sum(x * x for x in xs) / len(xs))
                for key, want in [("tau_i_mean", mean), ("tau_i_std", std), ("tau_i_rms", rms), ("tau_i_peak", max(abs(x) for x in xs))]:
                    close(row[key], want, f"leg {g['leg']} {name} {key}")
        steps = sorted((b["t_s"] - a["t_s"]) * 1e3 for a, b in zip(ticks, ticks[1:]))
        close(g["timing"]["median_ms"], steps[round((len(steps) - 1) * 0.5)], f"leg {g['leg']} median step")
        spans = []
        for t in ticks:
            key = (t["supervisor"], t.get("reason", ""))
            if not spans or spans[-1] != key:
                spans.append(key)
        if [(s["state"], s["reason"]) for s in g["spans"]] != spans:
            fail(f"leg {g['leg']}: the supervisor's spans differ from the log's")
        stops += [s["reason"] for s in g["spans"] if s["state"] in ("safe-stop", "fault")]
        for s in g["spans"]:
            if s["reason"] and (not s["words"] or s["words"] == s["reason"]):
                fail(f"leg {g['leg']}: reason {s['reason']} has no words")
    if args.expect_stop and args.expect_stop not in stops:
        fail(f"no leg latched {args.expect_stop} (stops: {stops})")
    n = sum(len(v) for v in legs.values())
    print(f"analyze_check: pass — {len(legs)} leg(s), {n} ticks, {events} events, stops: {', '.join(stops) or 'none'}")


if __name__ == "__main__":
    main()
