"""Per-call CPU cost of the live loop's ports, in one process over loopback (issue 11).

What the control loop's ``state``, ``send`` and ``mocap`` stages spend in the ports, measured
with the calling thread's CPU clock (``time.thread_time_ns``), so a shared machine's other load
does not count, and put next to a same-process peer on the same datagrams:

- ``read_state``: ``UdpRobotPort.read_state`` with one state datagram waiting (2 arms x 7 joints,
  a ``UdpRobotServer`` in this process sent it), peer clock ``same`` as ``coreach live`` runs;
  peer: one ``recvfrom_into`` into a kept buffer and one ``struct`` unpack of the datagram;
- ``send_command``: ``UdpRobotPort.send_command`` of a reachable command (speed limits on, as
  ``coreach live`` runs); peer: one ``struct`` ``pack_into`` of the datagram and one ``sendto``;
- ``mocap_frame``: ``NatNetSource.poll`` with one NatNet 3.1 frame (one rigid body) waiting,
  decoded by the ``natnet`` package; peer: ``recvfrom_into`` and one ``struct`` unpack of it;
- ``mocap_empty``: the same poll with nothing waiting (most ticks at 500 Hz and a 240 Hz stream).

Two conditions: ``warm`` (the calls back to back) and ``cold`` (between two calls, a stand-in for
the rest of a tick evicts the caches: a pass over 8 MB and some Python), closer to what the loop
sees. The ``components`` block times the decoders alone: the general robot-protocol functions
against the precompiled codec, ``natnet.DataFrame`` against the element decoders the source uses
(``FrameReader.read``; ``natnet_frame_check``: its count check alone), on the virtual cell's
one-body frame and on a busy one as Motive streams a cell with markers (a marker set of 6, 24
unlabeled and 24 labeled markers, 3 rigid bodies, a 2-body skeleton: ``natnet_busy_*``, where
the reader decodes one body and steps over the rest), and the pose's frame change and acceptance
in one call (``mocap_world_pose``) against the two calls it fused (``mocap_to_world_accept``).

    .venv/bin/python benchmarks/bench_ports.py --json [--iterations 3000]
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)

N_ARMS, N_JOINTS = 2, 7
_EVICT = np.ones(1 << 20)  # 8 MB of float64


def _evict() -> None:
    """A stand-in for the rest of a tick: the data caches swept, some interpreter work."""
    float(_EVICT.sum())
    json.dumps({str(k): [k, k * 0.5, "x" * (k % 7)] for k in range(60)})


def _stats(ns: list[int]) -> dict[str, float]:
    us = np.asarray(ns, dtype=float) / 1e3
    return {"p50": round(float(np.percentile(us, 50)), 2), "p99": round(float(np.percentile(us, 99)), 2)}


def _clock() -> Callable[[], float]:
    t0 = time.perf_counter()
    return lambda: time.perf_counter() - t0  # a loop clock: perf_counter from its start


def robot(iterations: int, cold: bool) -> dict[str, Any]:
    """read_state and send_command against a UdpRobotServer, and their bare-socket peers."""
    from coreach.live.protocol import Kind, StateStatus, encode_fields
    from coreach.live.transport import PeerClock, UdpRobotPort, UdpRobotServer, open_udp
    from coreach.loop import CommandMode, JointCommand

    now = _clock()
    server = UdpRobotServer(("127.0.0.1", 0), N_ARMS, N_JOINTS, now=time.perf_counter)
    port = UdpRobotPort(
        server.address, N_ARMS, N_JOINTS, now=now, peer_clock=PeerClock("same", now),
        speed_limits=np.full((N_ARMS, N_JOINTS), 1.5), period=0.002,
    )
    server.poll()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, (N_ARMS, N_JOINTS))
    qd = rng.uniform(-0.5, 0.5, (N_ARMS, N_JOINTS))
    # The peers: the same state datagram received into a kept buffer and unpacked by one struct;
    # the same command datagram packed by one struct and sent.
    tx, rx = open_udp(), open_udp()
    n = N_ARMS * N_JOINTS
    layout = struct.Struct(f"<4sBBHBBHIddd{2 * n}dI")
    datagram = encode_fields(Kind.STATE, 1, 1.0, q, qd, StateStatus.OK, 1.0, 0.0)
    fields = layout.unpack(datagram)
    buf, out = bytearray(65535), bytearray(layout.size)
    reads, sends, peer_reads, peer_sends = [], [], [], []
    clock = time.thread_time_ns
    for k in range(iterations + 200):
        server.send_state(q + 1e-4 * (k % 10), qd, measured_at=time.perf_counter())
        if cold:
            _evict()
        c0 = clock()
        state = port.read_state()
        c1 = clock()
        assert state is not None
        command = JointCommand(state.q + 1e-3, state.qd, None, now(), k + 1, CommandMode.TRACK, now() - 0.004)
        if cold:
            _evict()
        c2 = clock()
        port.send_command(command)
        c3 = clock()
        server.poll()
        tx.sendto(datagram, rx.getsockname())
        if cold:
            _evict()
        c4 = clock()
        size, _ = rx.recvfrom_into(buf)
        layout.unpack_from(buf)
        c5 = clock()
        if cold:
            _evict()
        c6 = clock()
        layout.pack_into(out, 0, *fields)
        tx.sendto(out, rx.getsockname())
        c7 = clock()
        rx.recvfrom_into(buf)
        if k >= 200:  # past the warm-up (first compiles, first allocations)
            reads.append(c1 - c0)
            sends.append(c3 - c2)
            peer_reads.append(c5 - c4)
            peer_sends.append(c7 - c6)
    counters = dict(port.counters())
    for sock in (tx, rx):
        sock.close()
    port.close()
    server.close()
    assert counters["states"] == iterations + 200 and counters["malformed"] == 0
    return {
        "read_state_us": _stats(reads),
        "read_state_peer_us": _stats(peer_reads),
        "send_command_us": _stats(sends),
        "send_command_peer_us": _stats(peer_sends),
        "port_counters": counters,
    }


def mocap(iterations: int, cold: bool) -> dict[str, Any]:
    """NatNetSource.poll with one frame waiting and with none, and the bare-socket peer."""
    from coreach.live.natnet import MocapFrame, NatNetServer, NatNetSource, RigidBodyPose, encode_frame
    from coreach.live.transport import PeerClock, open_udp

    now = _clock()
    server = NatNetServer(("127.0.0.1", 0), version=(3, 1), now=time.perf_counter)
    source = NatNetSource(server.address, 1, now=now, peer_clock=PeerClock("same", now))
    stop = threading.Event()

    def serve() -> None:  # answers the handshake while connect() waits
        while not stop.is_set():
            server.serve_requests()
            stop.wait(0.002)

    helper = threading.Thread(target=serve)
    helper.start()
    source.connect(10.0)
    stop.set()
    helper.join()
    server.serve_requests()
    q = np.array([0.9, 0.1, 0.2, 0.3])
    q /= np.linalg.norm(q)
    tx, rx = open_udp(), open_udp()
    sample = encode_frame(MocapFrame(1, 1.0, (RigidBodyPose(1, np.array([1.0, 0.2, 1.1]), q),)), (3, 1))
    layout = struct.Struct(f"<HH{len(sample) - 4}s")  # header and payload: one unpack
    buf = bytearray(65535)
    frames, empties, peers = [], [], []
    clock = time.thread_time_ns
    for k in range(iterations + 200):
        body = RigidBodyPose(1, np.array([1.0 + 1e-3 * k, 0.2, 1.1]), q)
        server.send_frame(MocapFrame(k, time.perf_counter(), (body,)))
        if cold:
            _evict()
        c0 = clock()
        got = source.poll(now())
        c1 = clock()
        if cold:
            _evict()
        c2 = clock()
        source.poll(now())
        c3 = clock()
        tx.sendto(sample, rx.getsockname())
        if cold:
            _evict()
        c4 = clock()
        size, _ = rx.recvfrom_into(buf)
        layout.unpack_from(buf)
        c5 = clock()
        assert len(got) == 1
        if k % 100 == 0:
            server.serve_requests()  # keep-alives
        if k >= 200:
            frames.append(c1 - c0)
            empties.append(c3 - c2)
            peers.append(c5 - c4)
    counters = dict(source.counters())
    for sock in (tx, rx):
        sock.close()
    source.close()
    server.close()
    assert counters["frames"] == iterations + 200 and counters["malformed"] == 0
    return {
        "mocap_frame_us": _stats(frames),
        "mocap_empty_us": _stats(empties),
        "mocap_frame_peer_us": _stats(peers),
        "source_counters": counters,
    }


def _per_call(fn: Callable[[], object], n: int) -> float:
    fn()
    c0 = time.thread_time_ns()
    for _ in range(n):
        fn()
    return round((time.thread_time_ns() - c0) / n / 1e3, 2)


def components(n: int = 5000) -> dict[str, float]:
    """The decoders alone, warm [us a call]: general against precompiled (where present)."""
    import natnet

    from coreach.live.natnet import MocapFrame, RigidBodyPose, encode_frame
    from coreach.live.protocol import Kind, StateStatus, decode, encode_fields

    q = np.linspace(-1.0, 1.0, N_ARMS * N_JOINTS).reshape(N_ARMS, N_JOINTS)
    state = encode_fields(Kind.STATE, 5, 1.0, q, q, StateStatus.OK, 1.0, 0.0)
    out: dict[str, float] = {
        "protocol_decode_state_us": _per_call(lambda: decode(state, expect=Kind.STATE), n),
        "protocol_encode_fields_command_us": _per_call(
            lambda: encode_fields(Kind.COMMAND, 5, 1.0, q, q, 0, 1.0, 1.0), n
        ),
    }
    try:
        from coreach.live.codec import ShapeCodec
    except ImportError:  # a tree before the codec
        pass
    else:
        codec = ShapeCodec(N_ARMS, N_JOINTS)
        size = codec.load(state)
        out["codec_state_header_us"] = _per_call(lambda: codec.state_header(size), n)
        out["codec_command_us"] = _per_call(lambda: codec.command(5, 1.0, q, q, 0, 1.0, 1.0), n)
    body = RigidBodyPose(1, np.array([1.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    for version in ((3, 1), (4, 1)):
        data = encode_frame(MocapFrame(5, 1.5, (body,)), version)
        v = natnet.Version(*version, 0, 0)

        def full(data: bytes = data, v: Any = v) -> object:
            buffer = natnet.PacketBuffer(data)
            buffer.pointer = 4
            return natnet.DataFrame.read_from_buffer(buffer, v)

        tag = f"{version[0]}{version[1]}"
        out[f"natnet_dataframe_{tag}_us"] = _per_call(full, n)
        try:
            from coreach.live.natnet_frame import FrameReader
        except ImportError:
            continue
        reader = FrameReader(natnet, v)
        out[f"natnet_frame_reader_{tag}_us"] = _per_call(lambda: reader.read(data, 1), n)
        out[f"natnet_frame_check_{tag}_us"] = _per_call(lambda: reader.check(data), n)
        busy = _busy_frame(version)

        def busy_full(busy: bytes = busy, v: Any = v) -> object:
            buffer = natnet.PacketBuffer(busy)
            buffer.pointer = 4
            return natnet.DataFrame.read_from_buffer(buffer, v)

        assert reader.read(busy, 2)[1] == busy_full().rigid_bodies[1]  # type: ignore[attr-defined]
        out[f"natnet_busy_dataframe_{tag}_us"] = _per_call(busy_full, n)
        out[f"natnet_busy_frame_reader_{tag}_us"] = _per_call(lambda: reader.read(busy, 2), n)
    try:
        from coreach.live.mocap_axes import MocapAxes, accept_pose
    except ImportError:  # a tree before the split of natnet.py
        return out
    axes, xyz, xyzw = MocapAxes(), (1.0, 0.2, 1.1), (0.1, 0.2, 0.3, 0.927)
    if hasattr(axes, "world_pose"):
        out["mocap_world_pose_us"] = _per_call(lambda: axes.world_pose(xyz, xyzw), n)
    out["mocap_to_world_accept_us"] = _per_call(lambda: accept_pose(*axes.to_world(xyz, xyzw)), n)
    return out


def _busy_frame(version: tuple[int, int]) -> bytes:
    """A NAT_FRAMEOFDATA as Motive streams a cell with markers on (NatNet bitstream layout):
    a marker set of 6, 24 unlabeled and 24 labeled markers, 3 rigid bodies (ids 1-3), a skeleton
    of 2 bodies, no asset, plate or device."""

    def rigid(i: int) -> bytes:
        return struct.pack("<i3f4ffh", i, 0.1 * i, 0.2, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0005, 1)

    def listed(count: int, body: bytes) -> bytes:
        if version >= (4, 1):
            return struct.pack("<ii", count, len(body)) + body
        return struct.pack("<i", count) + body

    labeled = b"".join(struct.pack("<i3ffhf", k, 0.01 * k, 0.2, 1.0, 0.014, 0, 0.0002) for k in range(24))
    payload = struct.pack("<i", 7)
    payload += listed(1, b"object\0" + struct.pack("<i", 6) + struct.pack("<18f", *range(18)))
    payload += listed(24, struct.pack("<72f", *range(72)))
    payload += listed(3, rigid(1) + rigid(2) + rigid(3))
    payload += listed(1, struct.pack("<ii", 40, 2) + rigid(41) + rigid(42))
    if version >= (4, 1):
        payload += listed(0, b"")  # assets
    payload += listed(24, labeled) + listed(0, b"") + listed(0, b"")  # labeled, plates, devices
    payload += struct.pack("<IIdQQQ", 0, 0, 12.25, 1, 2, 3)
    if version >= (4, 0):
        payload += struct.pack("<II", 12, 1 << 30)
    payload += struct.pack("<hi", 0, 0)
    return struct.pack("<HH", 7, len(payload)) + payload


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--iterations", type=int, default=3000, help="calls per measurement")
    args = parser.parse_args()
    load_before = os.getloadavg()
    result: dict[str, Any] = {
        "cpu_model": cpu_model(),
        "python": sys.version.split()[0],
        "iterations": args.iterations,
        "hostname_cpus": os.cpu_count(),
    }
    for cond in ("warm", "cold"):
        cold = cond == "cold"
        r = {**robot(args.iterations, cold), **mocap(args.iterations, cold)}
        for name, peer in (
            ("read_state", "read_state_peer"), ("send_command", "send_command_peer"),
            ("mocap_frame", "mocap_frame_peer"), ("mocap_empty", "mocap_frame_peer"),
        ):
            r[f"{name}_over_peer_p50"] = round(r[f"{name}_us"]["p50"] / r[f"{peer}_us"]["p50"], 2)
        result[cond] = r
    result["components"] = components()
    result["load_average"] = {"before": [round(x, 2) for x in load_before], "after": [round(x, 2) for x in os.getloadavg()]}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for cond in ("warm", "cold"):
            r = result[cond]
            print(f"{cond}:")
            for name in ("read_state", "send_command", "mocap_frame", "mocap_empty"):
                s = r[f"{name}_us"]
                print(f"  {name:14s} p50 {s['p50']:7.1f} us  p99 {s['p99']:7.1f} us  x{r[f'{name}_over_peer_p50']} the peer")
        print("components [us]:", result["components"])
        print("cpu:", result["cpu_model"], " load:", result["load_average"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
