"""The free-port choosers: ports a child can still bind, outside the kernel's ephemeral range.

A port the kernel picks by itself (``bind(0)``) lies in the ephemeral range, where every
outgoing connection takes its local port; on a busy machine with many Zenoh links one of them
took such a port before mavsdk_server could bind it (the server exited, MAVSDK waited for it).
"""

from __future__ import annotations

import socket

from sim_backend.launch import ephemeral_low, free_tcp_port, free_udp_ports


def test_tcp_ports_are_free_and_below_the_ephemeral_range():
    low = ephemeral_low()
    assert low > 10000
    for _ in range(50):
        port = free_tcp_port()
        assert 10000 <= port < low
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("0.0.0.0", port))  # still free, on every address


def test_udp_ranges_are_free_and_below_the_ephemeral_range():
    low = ephemeral_low()
    for n in (1, 8, 226):
        base = free_udp_ports(n, broadcast=True)
        assert 10000 <= base - 1 and base + n <= low
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n + 1)]
        try:
            for s, port in zip(socks, range(base - 1, base + n)):
                s.bind(("127.0.0.1", port))
        finally:
            for s in socks:
                s.close()
