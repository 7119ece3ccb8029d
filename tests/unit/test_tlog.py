"""The link recorder relays MAVLink both ways byte-exact and writes a .tlog pymavlink reads back."""
import collections
import os
import socket
import struct
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from sparo_mission.log import tlog
from sparo_mission.simulated_vehicle import free_loopback_port as free_port


def vehicle_packets(n):
    """What an ArduCopter sends: heartbeats and attitude, sysid 1 compid 1 (MAVLink 2)."""
    m = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for i in range(n):
        out.append(m.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 1 | 128, 4, 4).pack(m))
        out.append(m.attitude_encode(i, 0.01 * i, 0.0, 1.0, 0.0, 0.0, 0.1).pack(m))
    return out


def companion_packets(n):
    """What MAVSDK sends: heartbeats and 100 Hz PVA setpoints, sysid 1 compid 195."""
    m = mav.MAVLink(None, srcSystem=1, srcComponent=195)
    out = [m.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(m)]
    for i in range(n):
        out.append(m.set_position_target_local_ned_encode(i, 1, 1, 1, 2048, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0.5, 0).pack(m))
    return out


def read_tlog(path):
    conn = mavutil.mavlink_connection(str(path))
    msgs = []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        msgs.append(m)
    conn.close()
    return msgs


def recv_all(sock, expect, timeout_s=3.0):
    got, deadline = b"", time.monotonic() + timeout_s
    sock.settimeout(0.1)
    while len(got) < expect and time.monotonic() < deadline:
        try:
            data = sock.recv(65535)
        except socket.timeout:
            continue
        got += data
    return got


def wait_for(predicate, timeout_s=2.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_framer_splits_v1_v2_signed_and_skips_garbage():
    m2 = mav.MAVLink(None, srcSystem=3, srcComponent=1)
    a = m2.heartbeat_encode(2, 3, 0, 0, 0).pack(m2)
    signed = bytearray(m2.attitude_encode(1, 0, 0, 0, 0, 0, 0).pack(m2))
    signed[2] |= 0x01                                     # incompat flag: signed, 13 more bytes
    signed = bytes(signed) + bytes(range(13))
    from pymavlink.dialects.v10 import ardupilotmega as mav1
    m1 = mav1.MAVLink(None, srcSystem=3, srcComponent=1)
    v1 = m1.heartbeat_encode(2, 3, 0, 0, 0).pack(m1)
    stream = b"\x00junk" + a + signed + b"\x11" + v1
    framer = tlog.MavlinkFramer()
    packets = []
    for i in range(0, len(stream), 7):                    # arbitrary chunking, as TCP delivers it
        packets += framer.feed(stream[i:i + 7])
    assert packets == [a, signed, v1]
    assert framer.dropped_bytes == 6


def test_framer_crc_resynchronises_on_a_false_start_byte():
    packets = vehicle_packets(3)
    noise = bytes([0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0])        # looks like a v2 header
    framer = tlog.MavlinkFramer(check_crc=True)
    assert framer.feed(noise + b"".join(packets)) == packets


@pytest.mark.parametrize("vehicle_side", ["udpin", "udpout"])
def test_udp_relay_records_both_directions(tmp_path, vehicle_side):
    port = free_port()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if vehicle_side == "udpin":        # the vehicle sends to us (ArduPilot udpclient)
        url = f"udpin://127.0.0.1:{port}"
        vehicle.bind(("127.0.0.1", 0))
        vehicle_target = ("127.0.0.1", port)
    else:                              # we send to the vehicle's port
        vehicle.bind(("127.0.0.1", port))
        url = f"udpout://127.0.0.1:{port}"
        vehicle_target = None
    path = tmp_path / "flight.tlog"
    with tlog.LinkRecorder(url, path) as rec:
        assert rec.mavsdk_url.startswith("udpout://127.0.0.1:")
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.bind(("127.0.0.1", 0))
        local = ("127.0.0.1", int(rec.mavsdk_url.rsplit(":", 1)[1]))
        up = companion_packets(20)
        gcs.sendto(up[0], local)                          # MAVSDK's first heartbeat: the recorder learns it
        wait_for(lambda: rec.mavsdk_seen)
        if vehicle_target is None:
            vehicle.settimeout(2.0)
            first, vehicle_target = vehicle.recvfrom(65535)
            assert first == up[0]
        down = vehicle_packets(10)
        for p in down:
            vehicle.sendto(p, vehicle_target)
        assert recv_all(gcs, len(b"".join(down))) == b"".join(down)     # byte-exact to MAVSDK
        for p in up[1:]:
            gcs.sendto(p, local)
        got = recv_all(vehicle, len(b"".join(up[1:])))
        assert got == b"".join(up[1:])                    # byte-exact to the vehicle (udpout: up[0] read above)
    msgs = read_tlog(path)
    counts = collections.Counter(m.get_type() for m in msgs)
    assert counts == {"HEARTBEAT": 11, "ATTITUDE": 10, "SET_POSITION_TARGET_LOCAL_NED": 20}
    assert rec.stats.from_vehicle == 20 and rec.stats.to_vehicle == 21
    setpoints = [m for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert [m.time_boot_ms for m in setpoints] == list(range(20)) and setpoints[0].get_srcComponent() == 195
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps) and abs(stamps[-1] - time.time()) < 30


def test_tcpout_relay_like_sitl_serial0(tmp_path):
    port = free_port(socket.SOCK_STREAM)
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)      # SITL `--serial0 tcp:0` listens
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", port))
    server.listen(1)
    server.settimeout(3.0)
    path = tmp_path / "flight.tlog"
    with tlog.LinkRecorder(f"tcpout://127.0.0.1:{port}", path) as rec:
        conn, _ = server.accept()
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.bind(("127.0.0.1", 0))
        local = ("127.0.0.1", int(rec.mavsdk_url.rsplit(":", 1)[1]))
        wait_for(lambda: rec.vehicle_connected)   # before that, MAVSDK's packets have nowhere to go
        up = companion_packets(5)
        gcs.sendto(up[0], local)
        down = vehicle_packets(5)
        wait_for(lambda: rec.mavsdk_seen)
        blob = b"".join(down)
        conn.sendall(blob[:33])                                     # split mid-packet on purpose
        time.sleep(0.05)
        conn.sendall(blob[33:])
        assert recv_all(gcs, len(blob)) == blob
        for p in up[1:]:
            gcs.sendto(p, local)
        conn.settimeout(0.1)
        assert recv_all(conn, len(b"".join(up))) == b"".join(up)
        conn.close()
    server.close()
    counts = collections.Counter(m.get_type() for m in read_tlog(path))
    assert counts == {"HEARTBEAT": 6, "ATTITUDE": 5, "SET_POSITION_TARGET_LOCAL_NED": 5}


def test_serial_relay_over_a_pty(tmp_path):
    master, slave = os.openpty()
    device = os.ttyname(slave)
    path = tmp_path / "flight.tlog"
    try:
        with tlog.LinkRecorder(f"serial://{device}:921600", path) as rec:
            gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            gcs.bind(("127.0.0.1", 0))
            local = ("127.0.0.1", int(rec.mavsdk_url.rsplit(":", 1)[1]))
            up = companion_packets(3)
            gcs.sendto(up[0], local)
            wait_for(lambda: rec.mavsdk_seen)
            down = vehicle_packets(4)
            os.write(master, b"\xfd\x05noise" + b"".join(down))         # line noise before the packets
            assert recv_all(gcs, len(b"".join(down))) == b"".join(down)
            for p in up[1:]:
                gcs.sendto(p, local)
            deadline, got = time.monotonic() + 2.0, b""
            while len(got) < len(b"".join(up)) and time.monotonic() < deadline:
                time.sleep(0.02)
                try:
                    got += os.read(master, 4096)
                except BlockingIOError:
                    pass
            assert got == b"".join(up)
    finally:
        os.close(master)
        os.close(slave)
    counts = collections.Counter(m.get_type() for m in read_tlog(path))
    assert counts == {"HEARTBEAT": 5, "ATTITUDE": 4, "SET_POSITION_TARGET_LOCAL_NED": 3}


def test_url_forms():
    assert tlog.parse_url("udpin://0.0.0.0:14550").kind == "udpin"
    assert tlog.parse_url("udp://:14540") == tlog.VehicleEndpoint("udpin", "0.0.0.0", 14540)
    assert tlog.parse_url("tcp://127.0.0.1:5760").kind == "tcpout"
    s = tlog.parse_url("serial_flowcontrol:///dev/ttyACM0:921600")
    assert (s.kind, s.device, s.baud, s.flow_control) == ("serial", "/dev/ttyACM0", 921600, True)
    for bad in ("udpin://:14550", "serial://ttyS0:57600", "http://x:1", "udpin://h:0"):
        assert not tlog.supports(bad)
    url, rec = tlog.open_recorded_link("bogus://x", "/nonexistent/x.tlog")
    assert url == "bogus://x" and rec is None


def test_writer_record_format(tmp_path):
    w = tlog.TlogWriter(tmp_path / "x.tlog", clock=lambda: 1_700_000_000.25)
    p = vehicle_packets(1)[0]
    w.write_packet(p)
    w.close()
    raw = (tmp_path / "x.tlog").read_bytes()
    assert struct.unpack(">Q", raw[:8])[0] == 1_700_000_000_250_000 and raw[8:] == p


def test_mavsdk_discovers_the_autopilot_through_the_recorder(tmp_path):
    """The real client: MAVSDK 4 sees a (fake) ArduCopter through the relay; its own heartbeats
    are in the capture."""
    asyncio = pytest.importorskip("asyncio")
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.asyncio import Mavsdk

    port = free_port()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    path = tmp_path / "flight.tlog"

    async def fly():
        cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.COMPANION_COMPUTER)
        with tlog.LinkRecorder(f"udpin://127.0.0.1:{port}", path) as rec:
            async with Mavsdk(cfg) as m:
                await m.add_any_connection(rec.mavsdk_url)
                wait = asyncio.create_task(m.first_autopilot(timeout_s=5.0))
                hb = vehicle_packets(12)[::2]
                for p in hb:
                    vehicle.sendto(p, ("127.0.0.1", port))
                    await asyncio.sleep(0.2)
                    if wait.done():
                        break
                system = await wait
                assert system is not None
                await asyncio.sleep(0.3)

    asyncio.run(fly())
    msgs = read_tlog(path)
    comps = {(m.get_srcSystem(), m.get_srcComponent()) for m in msgs if m.get_type() == "HEARTBEAT"}
    assert (1, 1) in comps and (1, 195) in comps
