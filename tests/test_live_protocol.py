"""Robot wire protocol: round trip, documented layout, every malformed input refused with ProtocolError."""

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coreach.exceptions import CoreachError, InvalidInputError
from coreach.live.protocol import (
    HEADER_SIZE,
    MAGIC,
    VERSION,
    Kind,
    Packet,
    ProtocolError,
    CommandStatus,
    StateStatus,
    decode,
    encode,
    encode_fields,
    packet_size,
    sequence_newer,
    subscribe,
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def packets(draw):
    n_arms = draw(st.integers(1, 4))
    n_joints = draw(st.integers(1, 9))
    q = draw(arrays(np.float64, (n_arms, n_joints), elements=finite))
    v = draw(arrays(np.float64, (n_arms, n_joints), elements=finite))
    return Packet(
        kind=(kind := draw(st.sampled_from([Kind.STATE, Kind.COMMAND]))),
        sequence=draw(st.integers(0, 2**32 - 1)),
        stamp=draw(finite),
        positions=q,
        velocities=v,
        status=draw(st.sampled_from(list(StateStatus if kind == Kind.STATE else CommandStatus))),
        source_stamp=draw(finite),
        echo_stamp=draw(finite),
    )


@settings(max_examples=200, deadline=None)
@given(packets())
def test_round_trip_is_exact(p):
    data = encode(p)
    assert len(data) == packet_size(p.n_arms, p.n_joints)
    back = decode(data)
    assert back.kind == p.kind and back.sequence == p.sequence and back.status == p.status
    assert (back.stamp, back.source_stamp, back.echo_stamp) == (
        p.stamp,
        p.source_stamp,
        p.echo_stamp,
    )
    assert np.array_equal(back.positions, p.positions) and np.array_equal(
        back.velocities, p.velocities
    )


def test_layout_matches_the_documented_offsets():
    q = np.arange(14, dtype=float).reshape(2, 7)
    p = Packet(
        Kind.COMMAND, 0x01020304, 1.5, q, -q, CommandStatus.HOLD, source_stamp=2.5, echo_stamp=3.5
    )
    data = encode(p)
    assert len(data) == 268 == 44 + 16 * 14
    assert data[0:4] == MAGIC and data[4] == VERSION and data[5] == 2
    assert struct.unpack_from("<H", data, 6)[0] == 1
    assert (data[8], data[9]) == (2, 7)
    assert struct.unpack_from("<I", data, 12)[0] == 0x01020304
    assert struct.unpack_from("<ddd", data, 16) == (1.5, 2.5, 3.5)
    assert struct.unpack_from("<14d", data, 40) == tuple(range(14))
    assert struct.unpack_from("<14d", data, 40 + 112) == tuple(-float(i) for i in range(14))
    assert struct.unpack_from("<I", data, 264)[0] == zlib.crc32(data[:264])


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_raise_only_protocol_error(data):
    try:
        decode(data)
    except ProtocolError:
        pass


@settings(max_examples=300, deadline=None)
@given(packets(), st.data())
def test_corrupted_packets_raise_only_protocol_error(p, data):
    raw = bytearray(encode(p))
    i = data.draw(st.integers(0, len(raw) - 1))
    raw[i] ^= data.draw(st.integers(1, 255))
    with pytest.raises(ProtocolError):
        decode(bytes(raw))  # CRC-32 detects every single-byte error


def _valid() -> bytes:
    return encode(Packet(Kind.STATE, 7, 0.0, np.zeros((2, 7)), np.zeros((2, 7))))


def _recrc(body: bytes) -> bytes:
    return body[:-4] + struct.pack("<I", zlib.crc32(body[:-4]))


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda b: b[:-1], "packet.size"),
        (lambda b: b + b"\0", "packet.size"),
        (lambda b: b[:10], "packet.size"),
        (lambda b: b"XXXX" + b[4:], "packet.magic"),
        (lambda b: _recrc(b[:4] + bytes([VERSION + 1]) + b[5:]), "packet.version"),
        (lambda b: _recrc(b[:5] + bytes([9]) + b[6:]), "packet.kind"),
        (lambda b: _recrc(b[:8] + bytes([0]) + b[9:]), "packet.n_arms/n_joints"),
        (lambda b: _recrc(b[:8] + bytes([3]) + b[9:]), "packet.size"),
        (lambda b: b[:-4] + b"\0\0\0\0", "packet.crc32"),
        (lambda b: _recrc(b[:6] + struct.pack("<H", 4) + b[8:]), "packet.status"),
        (
            lambda b: _recrc(
                b[:HEADER_SIZE] + struct.pack("<d", float("nan")) + b[HEADER_SIZE + 8 :]
            ),
            "packet.values",
        ),
    ],
)
def test_each_malformation_names_its_field(mutate, field):
    with pytest.raises(ProtocolError) as info:
        decode(mutate(_valid()))
    assert info.value.field == field
    assert isinstance(info.value, CoreachError)


def test_a_command_on_the_state_port_is_refused():
    with pytest.raises(ProtocolError, match="packet.kind"):
        decode(_valid(), expect=Kind.COMMAND)
    assert decode(_valid(), expect=Kind.STATE).sequence == 7


def _command_fields(**overrides):
    """A valid two-arm, seven-joint command's fields, with ``overrides``."""
    fields = {
        "kind": Kind.COMMAND,
        "sequence": 0,
        "stamp": 0.0,
        "positions": np.zeros((2, 7)),
        "velocities": np.zeros((2, 7)),
    }
    fields.update(overrides)
    return fields


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sequence": -1},
        {"sequence": 2**32},
        {"sequence": True},
        {"stamp": float("nan")},
        {"positions": np.full((2, 7), np.inf)},
        {"velocities": np.zeros((2, 6))},
        {"positions": np.zeros(7), "velocities": np.zeros(7)},
        {"status": 3},  # FAULT is a state status, not a command one
        {"kind": 3},
    ],
)
def test_packet_construction_refuses_bad_fields(kwargs):
    with pytest.raises(InvalidInputError):
        Packet(**_command_fields(**kwargs))


def test_sequence_comparison_wraps():
    assert sequence_newer(1, 0) and not sequence_newer(0, 1) and not sequence_newer(5, 5)
    assert sequence_newer(0, 2**32 - 1)  # wrap-around: 0 follows 2**32 - 1
    assert not sequence_newer(2**32 - 1, 0)


def test_subscribe_is_a_header_only_packet():
    data = encode(subscribe(3, 1.25))
    assert len(data) == 44 and data[5] == 3 and (data[8], data[9]) == (0, 0)
    back = decode(data)
    assert back.kind == Kind.SUBSCRIBE and back.sequence == 3 and back.stamp == 1.25
    with pytest.raises(ProtocolError, match="n_arms"):
        decode(_recrc(data[:8] + bytes([2, 7]) + data[10:]))


def test_commands_may_carry_feedforward_accelerations():
    q = np.arange(14, dtype=float).reshape(2, 7)
    p = Packet(Kind.COMMAND, 1, 0.0, q, q, accelerations=2 * q)
    data = encode(p)
    assert (
        len(data) == 380 == packet_size(2, 7, True) and struct.unpack_from("<H", data, 10)[0] == 1
    )
    assert struct.unpack_from("<14d", data, 40 + 224) == tuple(2.0 * i for i in range(14))
    assert np.array_equal(decode(data).accelerations, 2 * q)
    assert decode(encode(Packet(Kind.COMMAND, 1, 0.0, q, q))).accelerations is None
    with pytest.raises(ProtocolError, match="packet.flags"):
        decode(
            _recrc(_valid()[:10] + struct.pack("<H", 1) + _valid()[12:])
        )  # a state with accelerations
    with pytest.raises(InvalidInputError, match="accelerations"):
        Packet(Kind.STATE, 1, 0.0, q, q, accelerations=q)


def _fields(p):
    return (
        p.kind, p.sequence, p.stamp, p.positions, p.velocities, p.status, p.source_stamp,
        p.echo_stamp, p.accelerations,
    )


@settings(max_examples=100, deadline=None)
@given(packets())
def test_encoding_from_fields_is_the_packets_datagram(p):
    # The ports' send path skips the Packet: the bytes must be the same, byte for byte.
    assert encode_fields(*_fields(p)) == encode(p)


@settings(max_examples=100, deadline=None)
@given(packets())
def test_a_decoded_packet_is_the_validated_one(p):
    # decode builds its Packet without re-running the checks: it must equal a checked one, with
    # read-only arrays owning their data (not a view of the datagram).
    data = bytearray(encode(p))
    back = decode(data)
    checked = Packet(*(_fields(back)[:5]), status=back.status, source_stamp=back.source_stamp,
                     echo_stamp=back.echo_stamp)
    assert type(back.kind) is Kind and type(back.status) is type(checked.status)
    assert back.status == checked.status and back.sequence == checked.sequence
    assert not back.positions.flags.writeable and not back.velocities.flags.writeable
    before = back.positions.copy()
    data[HEADER_SIZE : HEADER_SIZE + 8] = b"\xff" * 8
    assert np.array_equal(back.positions, before, equal_nan=True)
    assert back.positions.dtype == np.float64 and back.accelerations is None


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"sequence": -1}, "packet.sequence"),
        ({"sequence": 2**32}, "packet.sequence"),
        ({"sequence": True}, "packet.sequence"),
        ({"stamp": float("nan")}, "packet.stamp"),
        ({"echo_stamp": float("inf")}, "packet.echo_stamp"),
        ({"stamp": "0"}, "packet.stamp"),
        ({"positions": np.full((2, 7), np.inf)}, "packet.positions"),
        ({"velocities": np.zeros((2, 6))}, "packet.velocities"),
        ({"positions": np.zeros(7), "velocities": np.zeros(7)}, "packet.positions"),
        ({"status": 3}, "packet.status"),
        ({"kind": 4}, "packet.kind"),
        ({"accelerations": np.full((2, 7), np.nan)}, "packet.accelerations"),
        ({"accelerations": np.zeros((2, 6))}, "packet.accelerations"),
        ({"kind": Kind.STATE, "accelerations": np.zeros((2, 7))}, "packet.accelerations"),
    ],
)
def test_encoding_from_fields_refuses_what_a_packet_refuses(kwargs, field):
    with pytest.raises(InvalidInputError, match=field):
        encode_fields(**_command_fields(**kwargs))


def test_encoding_from_fields_carries_accelerations():
    acc = np.arange(14.0).reshape(2, 7)
    data = encode_fields(Kind.COMMAND, 5, 1.0, np.ones((2, 7)), np.zeros((2, 7)), accelerations=acc)
    assert len(data) == packet_size(2, 7, accelerations=True)
    assert np.array_equal(decode(data).accelerations, acc)
