#!/usr/bin/env python3
"""Decode the firmware's UART telemetry (firmware/app/src/telemetry.rs) to CSV.

    python3 firmware/telemetry.py capture.bin > run.csv      # a capture file
    python3 firmware/telemetry.py /dev/ttyACM0 > run.csv     # the NUCLEO's ST-LINK port (230400 8N1,
                                                              # set it first: stty -F /dev/ttyACM0 230400 raw)

Each record is 32 bytes, COBS-framed (a zero byte ends it, none occurs inside), so a reader
that starts mid-stream skips to the next zero. A frame that does not decode to 32 bytes is
counted and dropped; the count goes to stderr at the end. Exit 1 if no record decoded.
"""
import struct
import sys

STATES = ["init", "ready", "arming", "running", "safe-stop", "fault"]
PHASES = ["LR", "MSt", "TSt", "ISW", "TSW"]
COLUMNS = "tick,leg,supervisor,reason,phase,knee_angle_rad,knee_velocity_rad_s,tau_i_nm,tau_r_nm,command_rad_s,motor_velocity_rad_s"


def cobs_decode(frame):
    """COBS (Cheshire & Baker 1999): each code byte says how far the next zero was."""
    out, i = bytearray(), 0
    while i < len(frame):
        code = frame[i]
        if code == 0 or i + code > len(frame):
            return None
        out += frame[i + 1 : i + code]
        i += code
        if code < 0xFF and i < len(frame):
            out.append(0)
    return bytes(out)


def records(stream):
    buf, bad, first = bytearray(), 0, True
    while True:
        chunk = stream.read(4096)
        if not chunk:
            break
        buf += chunk
        while True:
            end = buf.find(0)
            if end < 0:
                break
            frame, buf = bytes(buf[:end]), buf[end + 1 :]
            record = cobs_decode(frame)
            if record is None or len(record) != 32:
                # The first frame of a stream joined mid-record is expected to be partial.
                bad += 0 if first else 1
            else:
                yield record
            first = False
    records.bad = bad


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    n = 0
    with open(sys.argv[1], "rb", buffering=0) as stream:
        print(COLUMNS)
        for r in records(stream):
            tick, leg, state, reason, phase = struct.unpack_from("<IBBBB", r)
            values = struct.unpack_from("<6f", r, 8)
            state_name = STATES[state] if state < len(STATES) else str(state)
            reason_text = "" if reason == 0xFF else f"{reason:#04x}"
            phase_name = PHASES[phase] if phase < len(PHASES) else str(phase)
            print(f"{tick},{leg},{state_name},{reason_text},{phase_name}," + ",".join(f"{v:.6g}" for v in values))
            n += 1
    print(f"telemetry: {n} records, {records.bad} damaged frames dropped", file=sys.stderr)
    return 0 if n else 1


if __name__ == "__main__":
    sys.exit(main())
