#!/usr/bin/env python3
"""Writes the committed seed inputs of the fuzz targets that have no reference messages in
devices/tests/data: fuzz/seeds/{kvp_decode,text_formats,calibration_files}/ and
devices/fuzz/seeds/record_read/. Deterministic; run from anywhere. The NatNet and
OpenIGTLink targets are seeded by scripts/fuzz.sh from devices/tests/data itself.
Regression inputs (crashes once found) live beside the seeds as regression-*."""
import os
import struct
import zlib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def write(rel, name, data):
    d = os.path.join(ROOT, rel)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)


# KukaVarProxy (big-endian): frame = id u16, content length u16, content.
def frame(msg_id, content):
    return struct.pack(">HH", msg_id, len(content)) + content


def text(s):
    b = s.encode()
    return struct.pack(">H", len(b)) + b


def read_req(msg_id, name):
    return frame(msg_id, b"\x00" + text(name))


def write_req(msg_id, name, value):
    return frame(msg_id, b"\x01" + text(name) + text(value))


def reply(msg_id, mode, value, ok=True):
    return frame(msg_id, bytes([mode]) + text(value) + b"\x00\x01" + bytes([1 if ok else 0]))


E6POS = "{E6POS: X 500.25, Y -12.5, Z 800, A 0, B 90, C -180, S 2, T 10, E1 0, E2 0, E3 0, E4 0, E5 0, E6 0}"
E6AXIS = "{E6AXIS: A1 10.5, A2 -90, A3 90, A4 0, A5 30, A6 -45.25, E1 0, E2 0}"
FRAME = "{FRAME: X 1, Y 2, Z 3, A 4, B 5, C 6}"
K = "fuzz/seeds/kvp_decode"
write(K, "read_pos_act.bin", read_req(1, "$POS_ACT"))
write(K, "write_ov_pro.bin", write_req(2, "$OV_PRO", "50"))
write(K, "reply_e6pos.bin", reply(1, 0, E6POS))
write(K, "reply_e6axis.bin", reply(3, 0, E6AXIS))
write(K, "reply_refused.bin", reply(4, 1, "TRUE", ok=False))
write(K, "two_frames.bin", read_req(5, "$AXIS_ACT") + reply(5, 0, E6AXIS))
write(K, "e6pos.txt", E6POS)
write(K, "e6axis.txt", E6AXIS)
write(K, "frame.txt", FRAME)
write(K, "real.txt", "-12.75E+2")
write(K, "int.txt", "-42")
write(K, "bool.txt", "TRUE")

T = "fuzz/seeds/text_formats"
write(T, "points.csv", "x,y,z\n1,2,3\n\n4, 5, 6\n-7.5e1,0,1e-3\n")
write(T, "points_3xn.txt", "# numpy savetxt 3xN\n1 2 3 4\n5 6 7 8\n9 10 11 12\n")
write(T, "points_nx3.txt", "1 2 3\n4 5 6\n")
write(T, "poses.csv", "x,y,z,qx,qy,qz,qw\n1,2,3,0,0,0,1\n10,-20,30,0.5,0.5,0.5,0.5\n")
write(T, "transform.txt", "0 -1 0 10\n1 0 0 20\n0 0 1 30\n0 0 0 1\n")
write(T, "two_transforms.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n\n0 0 1 5\n0 1 0 6\n-1 0 0 7\n0 0 0 1\n")

C = "fuzz/seeds/calibration_files"
m = [[0, -1, 0, 10.5], [1, 0, 0, -20.25], [0, 0, 1, 30], [0, 0, 0, 1]]
write(C, "savetxt.txt", "".join(" ".join("%.18e" % v for v in row) + "\n" for row in m))
write(C, "slicer.tfm", "#Insight Transform File V1.0\n#Transform 0\n"
      "Transform: AffineTransform_double_3_3\n"
      "Parameters: 0 1 0 -1 0 0 0 0 1 10.5 -20.25 30\nFixedParameters: 0 0 0\n")
write(C, "slicer_center.tfm", "#Insight Transform File V1.0\n#Transform 0\n"
      "Transform: MatrixOffsetTransformBase_float_3_3\n"
      "Parameters: 1 0 0 0 1 0 0 0 1 1 2 3\nFixedParameters: 4 5 6\n")

# Recordings (little-endian, docs/recording.md): magic, version 3, header (len, bytes,
# CRC-32 over both), records (channel u8, t_ns u64, len u32, bytes, CRC-32 over all four).
def htext(s):
    b = s.encode()
    return struct.pack("<H", len(b)) + b


def record(channel, t_ns, payload):
    head = struct.pack("<BQI", channel, t_ns, len(payload))
    return head + payload + struct.pack("<I", zlib.crc32(head + payload))


def recording(records):
    header = htext("0.1.0") + struct.pack("<QH", 1_700_000_000_000_000_000, 1)
    header += htext("config") + htext("config/live-sim.toml") + bytes(range(32))
    n = struct.pack("<I", len(header))
    out = b"NAVTWREC" + struct.pack("<H", 3) + n + header + struct.pack("<I", zlib.crc32(n + header))
    return out + b"".join(records)


natnet = open(os.path.join(ROOT, "devices/tests/data/natnet/m172_001.bin"), "rb").read()
igtl = open(os.path.join(ROOT, "devices/tests/data/openigtlink/transform.bin"), "rb").read()
recs = [
    record(1, 1_000, natnet),
    record(3, 2_500, reply(1, 0, E6POS)),
    record(4, 2_000, igtl),
    record(5, 9_000, b"\x02\x04robot refused"),  # Failure: robot, Refused
    record(2, 9_500, b""),
]
R = "devices/fuzz/seeds/record_read"
# First byte 0: the target writes a valid header and appends the rest (records, CRCs re-sealed).
write(R, "records.bin", b"\x00" + b"".join(recs))
# First byte 3|4 = 7: the rest is the whole file, nothing re-sealed.
write(R, "whole_file.bin", b"\x07" + recording(recs))
write(R, "torn_end.bin", b"\x07" + recording(recs)[:-7])

# OpenIGTLink regression: the reference TRANSFORM with its rotation replaced by the exact half
# turn about y (body: 12 big-endian f32, R11 R21 R31 R12 R22 R32 R13 R23 R33 TX TY TZ; the
# target re-seals the CRC). Transform::to_pose reads it as the identity (docs/fuzzing.md).
half = struct.pack(">12f", -1, 0, 0, 0, 1, 0, 0, 0, -1, 10, -230, 0)
write("devices/fuzz/seeds/igtl_decode", "regression-half-turn-y.bin", igtl[:58] + half)
