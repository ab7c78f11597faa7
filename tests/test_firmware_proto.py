"""Firmware link protocol: CRC, round trips of every message through the C codec and an
independent Python codec (firmware/host/wmr_fw.py), and what the firmware does with them."""

import importlib.util
import struct
import zlib
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

_spec = importlib.util.spec_from_file_location(
    "wmr_fw", Path(__file__).resolve().parent.parent / "firmware" / "host" / "wmr_fw.py")
wmr_fw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wmr_fw)


@pytest.fixture(scope="module")
def fw(tmp_path_factory):
    out = wmr_fw.build(tmp_path_factory.mktemp("fw_proto"), targets=("lib",))
    return wmr_fw.Firmware(out / "libwmr_fw.so")


i32 = st.integers(-(2**31), 2**31 - 1)


def fields_for(msg_id):
    """hypothesis strategy: any content the payload format can carry"""
    _, fmt, names = wmr_fw.MESSAGES[msg_id]
    codes = struct.Struct(fmt).format.lstrip("<")
    ranges = {"B": (0, 255), "h": (-(2**15), 2**15 - 1), "i": (-(2**31), 2**31 - 1), "I": (0, 2**32 - 1)}
    # expand "3i" -> ["i","i","i"]
    flat, num = [], ""
    for ch in codes:
        if ch.isdigit():
            num += ch
        else:
            flat += [ch] * int(num or 1)
            num = ""
    elems = [st.integers(*ranges[c]) for c in flat]

    def pack(vals):
        out, k = {}, 0
        for name, n in names:
            out[name] = vals[k] if n == 1 else list(vals[k:k + n])
            k += n
        return out
    return st.tuples(*elems).map(pack)


def test_crc_is_zlib_crc32(fw):
    frame = wmr_fw.encode(0x07, 3)
    assert frame == bytes([0xA5, 0, 7, 3]) + struct.pack("<I", zlib.crc32(bytes([0, 7, 3])))
    assert fw.roundtrip(frame) == frame


@pytest.mark.parametrize("msg_id", sorted(wmr_fw.MESSAGES), ids=lambda i: wmr_fw.MESSAGES[i][0])
@settings(max_examples=150, deadline=None)
@given(data=st.data(), seq=st.integers(0, 255))
def test_round_trip_every_message(fw, msg_id, data, seq):
    fields = data.draw(fields_for(msg_id))
    to_fw = msg_id < 0x80
    if msg_id == 0x01:
        fields["mode"] %= 4
    if msg_id in (0x04, 0x05):  # decode rejects negative gains (tested below)
        fields = {k: [abs(v) if v != -(2**31) else 0 for v in vs] for k, vs in fields.items()}
    frame = wmr_fw.encode(msg_id, seq, **fields)
    back = fw.roundtrip(frame, to_firmware=to_fw)  # C parse, decode, encode
    assert back == frame
    assert wmr_fw.decode_stream(back) == [(msg_id, seq, fields)]
    # the other direction's parser does not take it
    assert fw.roundtrip(frame, to_firmware=not to_fw) == b""


@pytest.mark.parametrize("msg_id,fields", [
    (0x01, {"mode": 4}), (0x01, {"mode": 255}),
    (0x04, {"Kp": [-1, 0, 0], "Kd": [0, 0, 0]}), (0x05, {"Kp": [0, 0], "Kd": [0, -5]}),
])
def test_out_of_range_content_is_rejected(fw, msg_id, fields):
    assert fw.roundtrip(wmr_fw.encode(msg_id, 1, **fields)) == b""


def test_firmware_applies_commands_and_counts_rejects(fw):
    fw.reset()
    fw.send(0x06, 1, q=[wmr_fw.q16(1.5), wmr_fw.q16(-2.25), wmr_fw.q16(0.5)])
    assert fw.peek()["q"] == [wmr_fw.q16(1.5), wmr_fw.q16(-2.25), wmr_fw.q16(0.5)]
    fw.send(0x04, 2, Kp=[wmr_fw.q16(0.1)] * 3, Kd=[wmr_fw.q16(0.2)] * 3)    # in range
    fw.send(0x04, 3, Kp=[wmr_fw.q16(100.0)] * 3, Kd=[wmr_fw.q16(0.2)] * 3)  # beyond the generated code's range
    fw.send(0x01, 4, mode=7)
    s = fw.status()
    assert (s["rx_frames"], s["rx_bad_msg"]) == (4, 2)
    fw.send(0x08, 9)
    replies = wmr_fw.decode_stream(fw.tx())
    assert [(i, q) for i, q, _ in replies] == [(0x82, 9)]
    assert replies[0][2]["rx_frames"] == 5 and replies[0][2]["rx_bad_msg"] == 2


def test_telemetry_carries_pose_and_last_command(fw):
    fw.reset()
    fw.send(0x06, 42, q=[wmr_fw.q16(1.0), wmr_fw.q16(2.0), wmr_fw.q16(0.25)])
    fw.run(10 * 20)  # 20 motion periods: one telemetry frame at 50 Hz
    tlm = [f for i, _, f in wmr_fw.decode_stream(fw.tx()) if i == 0x81]
    assert len(tlm) == 1
    t = tlm[0]
    assert t["last_seq"] == 42 and t["mode"] == wmr_fw.MODE_IDLE and t["tick"] == 20
    assert all(abs(a - b) <= 2 for a, b in zip(t["q"], [wmr_fw.q16(1.0), wmr_fw.q16(2.0), wmr_fw.q16(0.25)]))
    assert t["duty"] == [0, 0] and not t["flags"] & wmr_fw.FLAG_MOTORS_ON


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=40), st.sampled_from(wmr_fw.COMMANDS).map(
    lambda i: wmr_fw.encode(i, 5, **{n: ([0] * k if k > 1 else 0) for n, k in wmr_fw.MESSAGES[i][2]}))),
    max_size=20))
def test_raw_streams_are_accounted_for(fw, chunks):
    """Any byte stream: what the firmware handles is what a reference decoder finds, and
    every byte is either in a handled frame or counted as dropped."""
    data = b"".join(chunks)
    fw.reset()
    fw.rx(data)
    fw.link_idle()
    s = fw.status()
    expect = wmr_fw.decode_stream(data, ids=wmr_fw.COMMANDS)
    assert s["rx_frames"] == len(expect)
    frame_bytes = sum(8 + struct.calcsize(wmr_fw.MESSAGES[i][1]) for i, _, _ in expect)
    dropped = s["rx_noise"] + s["rx_bad_header"] + s["rx_bad_crc"] + s["rx_truncated"]
    assert frame_bytes + dropped == len(data)
    assert s["rx_overflow"] == 0
