"""ShapeCodec: the precompiled state check and command encoder agree with the protocol's general
decode and encode_fields, byte for byte and verdict for verdict, and defer whatever is not the
common case to them."""

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.live.codec import ShapeCodec
from coreach.live.protocol import (
    CommandStatus,
    Kind,
    ProtocolError,
    StateStatus,
    decode,
    encode_fields,
)

N_ARMS, N_JOINTS = 2, 7
SHAPE = (N_ARMS, N_JOINTS)
finite = st.floats(-1e300, 1e300, width=64)
anything = st.floats(width=64)  # NaN, infinities and huge values too


def _recrc(raw: bytearray) -> bytes:
    struct.pack_into("<I", raw, len(raw) - 4, zlib.crc32(bytes(raw[:-4])))
    return bytes(raw)


def _verdict(codec: ShapeCodec, data: bytes):
    """The codec's header (or None) and the general decoder's packet (or None)."""
    header = codec.state_header(codec.load(data))
    try:
        packet = decode(data, expect=Kind.STATE)
    except ProtocolError:
        packet = None
    return header, packet


@st.composite
def state_datagrams(draw):
    shape = draw(st.sampled_from([SHAPE, SHAPE, (1, 7), (2, 6), (3, 7)]))
    q = draw(arrays(np.float64, shape, elements=draw(st.sampled_from([finite, anything]))))
    v = draw(arrays(np.float64, shape, elements=finite))
    stamps = [draw(finite) for _ in range(3)]
    status = draw(st.integers(0, 5))
    sequence = draw(st.integers(0, 2**32 - 1))
    n = q.size
    raw = bytearray(44 + 16 * n)
    struct.pack_into("<4sBBHBBHIddd", raw, 0, b"CRCH", 1, 1, status, shape[0], shape[1], 0, sequence, *stamps)
    struct.pack_into(f"<{2 * n}d", raw, 40, *q.ravel(), *v.ravel())
    data = bytearray(_recrc(raw))
    mutation = draw(st.sampled_from(["none", "none", "flip", "flip_recrc", "truncate", "extend"]))
    if mutation in ("flip", "flip_recrc"):
        i = draw(st.integers(0, len(data) - 5))
        data[i] ^= draw(st.integers(1, 255))
        if mutation == "flip_recrc":
            data = bytearray(_recrc(data))
    elif mutation == "truncate":
        data = data[: draw(st.integers(0, len(data) - 1))]
    elif mutation == "extend":
        data += bytes(draw(st.integers(1, 30)))
    return bytes(data)


@settings(max_examples=400, deadline=None)
@given(state_datagrams())
def test_a_state_passes_the_codec_only_if_the_decoder_takes_it_and_reads_the_same(data):
    codec = ShapeCodec(*SHAPE)
    header, packet = _verdict(codec, data)
    if header is None:
        return  # deferred: the caller decodes it (refused or accepted there)
    assert packet is not None and packet.positions.shape == SHAPE
    assert header == (packet.sequence, packet.stamp, packet.source_stamp, int(packet.status))
    q, qd = codec.state_arrays(codec.state_values())
    assert q.tobytes() == packet.positions.tobytes() and qd.tobytes() == packet.velocities.tobytes()
    assert q.flags.writeable and q.shape == qd.shape == SHAPE


def test_every_valid_state_of_the_shape_takes_the_fast_path():
    codec = ShapeCodec(*SHAPE)
    q = np.arange(14.0).reshape(SHAPE)
    for status in StateStatus:
        data = encode_fields(Kind.STATE, 2**32 - 1, 1.5, q, -q, status, 2.5, 3.5)
        assert codec.state_header(codec.load(data)) == (2**32 - 1, 1.5, 2.5, int(status))
    # Values whose sum overflows are finite: the decoder takes them, the codec defers (its one
    # sum is infinite), so the port still accepts the state through the general path.
    data = encode_fields(Kind.STATE, 1, 1.5, q + 1.5e308, q, StateStatus.OK, 2.5, 3.5)
    header, packet = _verdict(codec, data)
    assert header is None and packet is not None


def test_received_states_in_the_buffer_are_copied_out():
    codec = ShapeCodec(*SHAPE)
    q = np.ones(SHAPE)
    codec.load(encode_fields(Kind.STATE, 1, 0.0, q, q, StateStatus.OK, 0.0, 0.0))
    values = codec.state_values()
    codec.load(encode_fields(Kind.STATE, 2, 0.0, 2 * q, q, StateStatus.OK, 0.0, 0.0))
    first, _ = codec.state_arrays(values)
    assert np.all(first == 1.0)  # the next datagram in the buffer does not change it


@st.composite
def command_fields(draw):
    shape = draw(st.sampled_from([SHAPE, SHAPE, SHAPE, (2, 6)]))
    elements = draw(st.sampled_from([finite, finite, anything]))
    q = draw(arrays(np.float64, shape, elements=elements))
    qd = draw(arrays(np.float64, shape, elements=finite))
    qdd = draw(st.none() | arrays(np.float64, shape, elements=finite))
    return (
        draw(st.integers(0, 2**32 - 1)),
        draw(anything),
        q,
        qd,
        draw(st.sampled_from(list(CommandStatus))).value,
        draw(finite),
        draw(finite),
        qdd,
    )


@settings(max_examples=300, deadline=None)
@given(command_fields())
def test_a_command_is_encode_fields_bytes_or_is_deferred_to_it(fields):
    codec = ShapeCodec(*SHAPE)
    sequence, stamp, q, qd, status, source, echo, qdd = fields
    fast = codec.command(sequence, stamp, q, qd, status, source, echo, qdd)
    try:
        general = encode_fields(Kind.COMMAND, sequence, stamp, q, qd, status, source, echo, qdd)
    except InvalidInputError:
        general = None
    if fast is not None:
        assert fast == general
    bounded = all(abs(x) < 1e300 for x in (stamp, source, echo)) and np.all(np.abs(q) < 1e300)
    if q.shape == SHAPE and bounded and (qdd is None or np.all(np.abs(qdd) < 1e300)):
        assert fast is not None  # the common case is never deferred


def test_commands_outside_the_common_case_are_deferred():
    codec = ShapeCodec(*SHAPE)
    q = np.zeros(SHAPE)
    assert codec.command(-1, 0.0, q, q, 0, 0.0, 0.0) is None
    assert codec.command(1, 0.0, q, q, 3, 0.0, 0.0) is None
    assert codec.command(1, np.nan, q, q, 0, 0.0, 0.0) is None
    assert codec.command(1, 0.0, q.tolist(), q, 0, 0.0, 0.0) is None
    assert codec.command(1, 0.0, q, q[:1], 0, 0.0, 0.0) is None
    assert codec.command(1, 0.0, q, q, 0, 0.0, 0.0, np.zeros(3)) is None
    assert codec.command(True, 0.0, q, q, 0, 0.0, 0.0) is None


def test_the_kept_datagram_is_not_shared_with_the_bytes_returned():
    codec = ShapeCodec(*SHAPE)
    q = np.zeros(SHAPE)
    first = codec.command(1, 0.0, q, q, 0, 0.0, 0.0)
    codec.command(2, 0.0, q + 1, q, 0, 0.0, 0.0)
    assert first == encode_fields(Kind.COMMAND, 1, 0.0, q, q, 0, 0.0, 0.0)


@pytest.mark.parametrize("shape", [(0, 7), (17, 7), (2, 33)])
def test_a_shape_the_protocol_cannot_carry_is_refused(shape):
    with pytest.raises(ConfigurationError, match="codec.shape"):
        ShapeCodec(*shape)
