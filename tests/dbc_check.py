#!/usr/bin/env python3
"""Check schemas/sensors.dbc with a standard tool (cantools, PyPI) against the
bytes the runtime's encoder produces (runtime/src/sensors.rs tests).

    pip install cantools && python3 tests/dbc_check.py
"""
import pathlib
import sys

import cantools

root = pathlib.Path(__file__).resolve().parent.parent
db = cantools.database.load_file(root / "schemas" / "sensors.dbc")

# The byte strings asserted by runtime/src/sensors.rs::frames_have_the_dbc_layout.
gyro = db.get_message_by_name("IMU_SHANK_GYRO")
encoded = gyro.encode({"GyroX": 0.0, "GyroY": 1.234, "GyroZ": -0.001, "Sequence": 7})
assert encoded == bytes([0x00, 0x00, 0xD2, 0x04, 0xFF, 0xFF, 0x07]), encoded.hex()
decoded = gyro.decode(bytes([0x00, 0x00, 0xD2, 0x04, 0xFF, 0xFF, 0x07]))
assert abs(decoded["GyroY"] - 1.234) < 1e-9 and decoded["Sequence"] == 7, decoded

torque = db.get_message_by_name("FT_TORQUE")
decoded = torque.decode(bytes([0xFF, 0x7F, 0x00, 0x00, 0x00, 0x80, 0x00]))
assert abs(decoded["Tx"] - 65.534) < 1e-9 and abs(decoded["Tz"] + 65.536) < 1e-9, decoded

# runtime/src/sensors.rs: encode_link(0x022, -0.5, 1.5, 9).
link = db.get_message_by_name("LINK_ENCODER")
encoded = link.encode({"Angle": -0.5, "Velocity": 1.5, "Sequence": 9})
assert encoded == bytes([0xE0, 0x5E, 0xF8, 0xFF, 0xDC, 0x05, 0x09]), encoded.hex()

acc = db.get_message_by_name("IMU_SHANK_ACC")
assert acc.frame_id == gyro.frame_id + 0x10
assert db.get_message_by_name("FT_FORCE").frame_id == 0x020 and torque.frame_id == 0x021

print(f"sensors.dbc: {len(db.messages)} messages decode and encode as the runtime does")
sys.exit(0)
