"""The NatNet encoder checked by a decoder someone else wrote (the natnet package): frames in 3.1
and 4.1, the server info, the versions refused."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

natnet = pytest.importorskip("natnet")
from natnet.packet_buffer import PacketBuffer  # noqa: E402

from coreach.exceptions import ConfigurationError  # noqa: E402
from coreach.live.natnet_encoder import (  # noqa: E402
    NAT_FRAMEOFDATA,
    NAT_SERVERINFO,
    MocapFrame,
    RigidBodyPose,
    encode_frame,
    encode_server_info,
)

coord = st.floats(-10.0, 10.0, allow_nan=False, width=32)


def _unit(q):
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q)


def _decode(data, version):
    buf = PacketBuffer(data)
    message_id, size = buf.read_uint16(), buf.read_uint16()
    assert size == len(data) - 4
    return message_id, natnet.DataFrame.read_from_buffer(buf, natnet.Version(*version, 0, 0))


@pytest.mark.parametrize("version", [(3, 1), (4, 1)])
@settings(max_examples=60, deadline=None)
@given(
    ids=st.lists(st.integers(0, 2**31 - 1), min_size=1, max_size=4, unique=True),
    pos=st.tuples(coord, coord, coord),
    quat=st.tuples(coord, coord, coord, coord).filter(lambda q: np.linalg.norm(q) > 0.1),
    stamp=st.floats(0.0, 1e6, allow_nan=False),
    number=st.integers(0, 2**31 - 1),
    tracked=st.booleans(),
)
def test_the_natnet_package_decodes_our_frames(version, ids, pos, quat, stamp, number, tracked):
    q = _unit(quat)
    bodies = tuple(
        RigidBodyPose(i, np.array(pos) + k, q, tracked=tracked, mean_error=0.0005)
        for k, i in enumerate(ids)
    )
    data = encode_frame(MocapFrame(number, stamp, bodies), version)
    message_id, frame = _decode(data, version)
    assert message_id == NAT_FRAMEOFDATA
    assert frame.prefix.frame_number == number
    assert frame.suffix.timestamp == stamp
    assert [b.id_num for b in frame.rigid_bodies] == ids
    for k, b in enumerate(frame.rigid_bodies):
        assert np.allclose(b.pos, np.float32(np.array(pos) + k), atol=1e-6)
        assert np.allclose(b.rot, np.float32([q[1], q[2], q[3], q[0]]))  # x y z w on the wire
        assert b.tracking_valid is tracked
        assert b.marker_error == pytest.approx(0.0005)
    assert frame.marker_sets == () and frame.skeletons == () and frame.labeled_markers == ()
    if version >= (3, 0):
        assert frame.suffix.stamp_camera_mid_exposure == round(stamp * 10_000_000)


def test_the_natnet_package_reads_our_server_info():
    data = encode_server_info((4, 1))
    buf = PacketBuffer(data)
    assert buf.read_uint16() == NAT_SERVERINFO and buf.read_uint16() == len(data) - 4
    info = natnet.ServerInfo.read_from_buffer(buf, None)
    assert info.application_name == "coreach virtual cell"
    assert info.nat_net_protocol_version.components[:2] == (4, 1)


def test_unsupported_version_is_refused():
    with pytest.raises(ConfigurationError, match="natnet.version"):
        encode_frame(MocapFrame(0, 0.0, ()), (2, 9))
