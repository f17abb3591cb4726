"""``natnet_server`` (the installed executable) spoken to over UDP like the NatNet SDK's sample
client does: handshake, model definitions and frames per NatNet version, unicast, and the
``source: topic`` mode that follows another node's endpoints."""
from __future__ import annotations

import random
import socket
import time

import numpy as np
import pytest

from softarm.protocols import natnet as nn


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


@pytest.fixture
def ports(ros_domain):
    return _free_port(), _free_port(), f'239.255.{ros_domain}.{random.Random(time.monotonic_ns()).randint(1, 254)}'


def _server(processes, executable, ports, *args):
    cmd, data, group = ports
    proc = processes.start([str(executable('softarm_sim', 'natnet_server')), '--ros-args',
                            '-p', f'command_port:={cmd}', '-p', f'data_port:={data}', '-p', f'multicast_group:={group}',
                            *args], name='natnet_server')
    proc.wait_for_output('streaming', timeout=20)
    return proc


class SdkClient:
    """What NatNetClient.py does, reduced: a command socket, optionally a multicast data socket."""

    def __init__(self, ports, multicast: bool = True):
        self.server = ('127.0.0.1', ports[0])
        self.cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cmd.bind(('127.0.0.1', 0))
        self.cmd.settimeout(3.0)
        self.data = None
        if multicast:
            self.data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.data.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.data.bind((ports[2], ports[1]))
            self.data.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                                 socket.inet_aton(ports[2]) + socket.inet_aton('127.0.0.1'))
            self.data.settimeout(3.0)

    def ask(self, datagram: bytes, version=None, want: int | None = None) -> nn.Message:
        self.cmd.sendto(datagram, self.server)
        while True:
            msg = nn.decode(self.cmd.recv(65536), version)
            if want is None or msg.message_id == want:
                return msg

    def frames(self, n: int, version) -> list[nn.FrameOfData]:
        sock = self.data or self.cmd
        out = []
        while len(out) < n:
            msg = nn.decode(sock.recv(65536), version)
            if msg.message_id == nn.NAT_FRAMEOFDATA:
                out.append(msg.value)
        return out

    def close(self):
        for s in (self.cmd, self.data):
            if s is not None:
                s.close()


@pytest.mark.parametrize('version', ['3.0', '3.1', '4.0', '4.1'])
def test_handshake_model_definitions_and_frames(processes, executable, ports, version):
    _server(processes, executable, ports, '-p', f'natnet_version:={version}', '-p', 'untracked:=[1]')
    c = SdkClient(ports)
    try:
        info = c.ask(nn.encode_connect(), want=nn.NAT_SERVERINFO).value
        v = tuple(info.natnet_version[:2])
        assert v == nn.parse_version(version)
        assert (info.data_port, info.is_multicast, info.multicast_group) == (ports[1], True, ports[2])
        assert info.high_res_clock_frequency == 1_000_000_000
        defs = c.ask(nn.encode_request(nn.NAT_REQUEST_MODELDEF), v, want=nn.NAT_MODELDEF).value
        assert defs.rigid_bodies == {'segment1': 1, 'segment2': 2, 'segment3': 3, 'segment4': 4}
        rb = defs.descriptions[0]
        assert rb.marker_names == (('segment1_1',) if v >= (4, 0) else ())
        frames = c.frames(5, v)
        numbers = [f.frame_number for f in frames]
        assert numbers == list(range(numbers[0], numbers[0] + 5))
        f = frames[-1]
        assert [rb.tracking_valid for rb in f.rigid_bodies] == [True, False, True, True]
        # the straight hanging arm (identity calibration): endpoints on +z at the total lengths
        z = [rb.position[2] for rb in f.rigid_bodies]
        assert z[0] > 0 and z[3] > z[2] > z[0]
        # host-clock stamps: CLOCK_REALTIME ns, transmitted just now
        assert abs(f.stamp_transmit - time.time_ns()) < 2e9
        assert c.ask(nn.encode_request(nn.NAT_REQUEST, 'Bitstream'), v, want=nn.NAT_RESPONSE).value.text == \
            f'Bitstream,{v[0]}.{v[1]}'
    finally:
        c.close()


def test_unicast_streams_to_connected_clients_and_survives_garbage(processes, executable, ports):
    _server(processes, executable, ports, '-p', 'multicast:=false', '-p', 'natnet_version:=3.0')
    a, b = SdkClient(ports, multicast=False), SdkClient(ports, multicast=False)
    try:
        for junk in (b'', b'\x01', b'\xff' * 40, bytes(range(256))):
            a.cmd.sendto(junk, a.server)
        info = a.ask(nn.encode_connect(), want=nn.NAT_SERVERINFO).value
        assert not info.is_multicast
        b.ask(nn.encode_connect(), want=nn.NAT_SERVERINFO)
        assert len(a.frames(3, (3, 0))) == 3 and len(b.frames(3, (3, 0))) == 3
        a.cmd.sendto(nn.encode_request(nn.NAT_KEEPALIVE), a.server)
        assert a.ask(nn._packet(55, b''), (3, 0), want=nn.NAT_UNRECOGNIZED_REQUEST).message_id == nn.NAT_UNRECOGNIZED_REQUEST
        b.cmd.sendto(nn.encode_request(nn.NAT_DISCONNECT), b.server)
        time.sleep(0.1)                       # let the server process the disconnect
        b.cmd.settimeout(0.3)
        for _ in range(20):                   # drain what was in flight; then nothing more comes
            try:
                b.cmd.recv(65536)
            except socket.timeout:
                break
        else:
            pytest.fail('frames still arrive after NAT_DISCONNECT')
        assert len(a.frames(3, (3, 0))) == 3
    finally:
        a.close()
        b.close()


def test_topic_source_follows_endpoints_through_inverse_calibration(rclpy_context, processes, executable, ports,
                                                                      tmp_path):
    import rclpy
    from geometry_msgs.msg import Point
    from rclpy.qos import qos_profile_sensor_data
    from softarm_msgs.msg import SegmentEndpoints

    from softarm.mocap_calibration import BaseCalibration

    cal = BaseCalibration([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]], [0.0, 0.0, 1.5])
    cal_path = tmp_path / 'cal.yaml'
    cal.to_yaml(cal_path)
    _server(processes, executable, ports, '-p', 'source:=topic', '-p', 'rate:=0.0', '-p', 'truth_topic:=sim/truth',
            '-p', f'base_calibration:={cal_path}')
    node = rclpy.create_node('truth', context=rclpy_context)
    pub = node.create_publisher(SegmentEndpoints, 'sim/truth', qos_profile_sensor_data)
    c = SdkClient(ports)
    try:
        deadline = time.monotonic() + 10
        while not pub.get_subscription_count():
            assert time.monotonic() < deadline, 'natnet_server did not subscribe sim/truth'
            time.sleep(0.05)
        truth = np.array([[0.01, 0.02, 0.12], [0.03, 0.04, 0.25], [0.05, 0.06, 0.37], [0.07, 0.08, 0.48]])
        msg = SegmentEndpoints()
        msg.header.frame_id = 'arm_base'
        msg.endpoints = [Point(x=p[0], y=p[1], z=p[2]) for p in truth]
        msg.valid = [True, True, False, True]
        c.ask(nn.encode_connect(), want=nn.NAT_SERVERINFO)
        c.data.settimeout(0.2)
        frame = None
        for _ in range(50):                   # rate 0: one frame per message
            pub.publish(msg)
            try:
                frame = c.frames(1, (4, 1))[0]
                break
            except socket.timeout:
                continue
        assert frame is not None
        motive = np.array([rb.position for rb in frame.rigid_bodies])
        assert [rb.tracking_valid for rb in frame.rigid_bodies] == [True, True, False, True]
        np.testing.assert_allclose(cal.apply(motive[[0, 1, 3]]), truth[[0, 1, 3]], atol=1e-6)
    finally:
        c.close()
        node.destroy_node()
