"""
The cascade's DDS defaults (local discovery, a quick health check) and the UDP opt-in.

The ROS tests run a publisher and a subscriber as processes and read, from the publisher's
``/proc/<pid>/maps``, which Fast DDS shared-memory ports it opened: a process that sends to a
peer's shared-memory port maps ``/dev/shm/fastrtps_port<N>``. With the UDP profile it maps
none (and the messages still arrive); with a profile that leaves Fast DDS's defaults, the
same pair does map the subscriber's port (the control: the check can fail). The port's
health-check timeout and wait (``PortNode::healthy_check_timeout_ms`` and
``port_wait_timeout_ms``, two consecutive 32-bit fields set by the port's creator) are found
in the port's bytes: 60 and 20 ms with the cascade's default profile, 1000 and 333 without.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

from conftest import DOMAIN_ID, ros_env
import pytest
from sclerp_mpc_ros.middleware import apply_dds_defaults, dds_defaults, DEFAULTED_VARIABLE
from sclerp_mpc_ros.middleware import DISCOVERY_RANGE_VARIABLE
from sclerp_mpc_ros.middleware import PROFILES_VARIABLE, quick_shm_check_profile
from sclerp_mpc_ros.middleware import udp_user_data_profile

PAIR_DOMAIN_ID = 1 + (DOMAIN_ID + 49) % 100
"""The pair's ROS_DOMAIN_ID: not the session's, in the same safe range 1..100."""
FASTDDS_NS = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}

PUBLISHER = """
import struct, sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('middleware_publisher')
publisher = node.create_publisher(String, 'middleware_probe', 10)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    publisher.publish(String(data='probe'))
    rclpy.spin_once(node, timeout_sec=0.01)
ports = sorted({line.split()[-1] for line in open('/proc/self/maps') if 'fastrtps_port' in line})
checks = {(60, 20): 'quick', (1000, 333): 'default'}   # (health check timeout, wait) [ms]
found = [port + '=' + name for pair, name in checks.items() for port in ports
         if struct.pack('<II', *pair) in open(port, 'rb').read()]
print('checks', len(found), *found)
print('ports', len(ports), *ports)
"""

SUBSCRIBER = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('middleware_subscriber')
received = []
node.create_subscription(String, 'middleware_probe', received.append, 10)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.01)
print('received', len(received))
"""

JOINER = SUBSCRIBER + """
import os
tasks = os.listdir('/proc/self/task')
print('threads', *sorted(open(f'/proc/self/task/{t}/comm').read().strip() for t in tasks))
"""

NEUTRAL_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="not_the_default"><rtps/></participant>
</profiles>
"""


def test_defaults_fill_only_what_is_unset():
    assert apply_dds_defaults({}) == {
        DISCOVERY_RANGE_VARIABLE: 'LOCALHOST', PROFILES_VARIABLE: str(quick_shm_check_profile()),
        DEFAULTED_VARIABLE: f'{PROFILES_VARIABLE},{DISCOVERY_RANGE_VARIABLE}'}
    assert quick_shm_check_profile().is_file()
    mine = {DISCOVERY_RANGE_VARIABLE: 'SUBNET', PROFILES_VARIABLE: '/my/profile.xml'}
    assert apply_dds_defaults(dict(mine)) == mine
    assert apply_dds_defaults(dict(mine), joining=True) == mine


def test_a_joining_process_replaces_the_nodes_default_and_its_nodes_get_it_back():
    nodes = apply_dds_defaults({})
    joining = apply_dds_defaults(dict(nodes), joining=True)   # a tool started by the demo
    assert joining[PROFILES_VARIABLE] == str(udp_user_data_profile())
    assert joining[DISCOVERY_RANGE_VARIABLE] == 'LOCALHOST'
    assert apply_dds_defaults(dict(joining)) == nodes   # the bringup a soak starts
    mixed = {**apply_dds_defaults({}, joining=True), DISCOVERY_RANGE_VARIABLE: 'SUBNET',
             DEFAULTED_VARIABLE: PROFILES_VARIABLE}   # the user's SUBNET, our profile
    assert apply_dds_defaults(dict(mixed)) == {**mixed,
                                               PROFILES_VARIABLE: str(quick_shm_check_profile())}


def test_udp_profile_gives_user_data_udp_locators_only():
    root = ElementTree.parse(udp_user_data_profile()).getroot()
    defaults = [p for p in root.findall('dds:participant', FASTDDS_NS)
                if p.get('is_default_profile') == 'true']
    assert len(defaults) == 1
    locators = defaults[0].findall('dds:rtps/dds:defaultUnicastLocatorList/dds:locator',
                                   FASTDDS_NS)
    kinds = [child.tag.split('}')[1] for locator in locators for child in locator]
    assert kinds == ['udpv4']


def _remove_stale_pair_ports() -> None:
    """
    Remove the shared-memory ports of :data:`PAIR_DOMAIN_ID` that an earlier process left.

    Called when no pair runs: the domain is this module's, so a port of it still in
    /dev/shm is stale (a process killed before it could remove its port). A participant
    that finds such a port opens it with its creator's health-check timeout, not its own
    profile's, and the checks below would read the creator's.
    """
    first = 7400 + 250 * PAIR_DOMAIN_ID
    numbers = range(first, first + 250)
    for name in os.listdir('/dev/shm'):
        match = re.fullmatch(r'(?:sem\.)?fastrtps_port(\d+)(?:_el|_mutex)?', name)
        if match and int(match.group(1)) in numbers:
            Path('/dev/shm', name).unlink(missing_ok=True)


def _pair(ros_popen, profile: str, seconds: float = 4.0) -> tuple[list[str], int, list[str]]:
    """
    Run subscriber and publisher with ``profile``; the publisher's mapped ports, received, checks.

    In a domain of their own (:data:`PAIR_DOMAIN_ID`): a participant of the session without
    the profile (this process's, another test's) would be sent to over shared memory.
    """
    env = ros_env(**{PROFILES_VARIABLE: profile, 'ROS_DOMAIN_ID': str(PAIR_DOMAIN_ID)})
    _remove_stale_pair_ports()
    subscriber = ros_popen([sys.executable, '-c', SUBSCRIBER, str(seconds + 1.0)], env=env,
                           stdout=subprocess.PIPE, text=True)
    publisher = ros_popen([sys.executable, '-c', PUBLISHER, str(seconds)], env=env,
                          stdout=subprocess.PIPE, text=True)
    published, _ = publisher.communicate(timeout=60)
    heard, _ = subscriber.communicate(timeout=60)
    ports = published.split('ports', 1)[1].split()[1:]
    checks = published.split('checks', 1)[1].split('ports', 1)[0].split()[1:]
    return ports, int(heard.split()[-1]), checks


@pytest.mark.ros
def test_with_the_udp_profile_no_shared_memory_port_is_opened(ros_popen, tmp_path):
    ports, received, _ = _pair(ros_popen, str(udp_user_data_profile()))
    assert received > 10
    assert ports == []
    neutral = tmp_path / 'neutral.xml'
    neutral.write_text(NEUTRAL_PROFILE)
    ports, received, _ = _pair(ros_popen, str(neutral))
    assert received > 10
    assert any('fastrtps_port' in port for port in ports)


@pytest.mark.ros
def test_the_default_profile_keeps_shared_memory_with_a_60_ms_check(ros_popen, tmp_path):
    _, received, checks = _pair(ros_popen, dds_defaults()[PROFILES_VARIABLE])
    assert received > 10
    assert _pair_domain(checks) and set(_pair_domain(checks).values()) == {'quick'}
    neutral = tmp_path / 'neutral.xml'
    neutral.write_text(NEUTRAL_PROFILE)
    _, received, checks = _pair(ros_popen, str(neutral))
    assert received > 10
    assert _pair_domain(checks) and set(_pair_domain(checks).values()) == {'default'}


def _pair_domain(checks: list[str]) -> dict[int, str]:
    """
    Return the checks of the ports of the pair's domain, by port number.

    RTPS gives domain ``d`` the ports ``7400 + 250 d`` to ``7400 + 250 (d + 1) - 1``
    (PB 7400, DG 250): those ports were created by the pair. A port outside them (7000 and
    7001 were seen) is shared with the other participants of the machine, whose creator may
    have had another profile.
    """
    first = 7400 + 250 * PAIR_DOMAIN_ID
    ports = {}
    for check in checks:
        port, name = check.rsplit('=', 1)
        number = int(port.rsplit('fastrtps_port', 1)[1])
        if first <= number < first + 250:
            ports[number] = name
    return ports


def _listeners(ros_popen, env: dict[str, str]) -> tuple[int, list[str]]:
    """Run :data:`JOINER` with ``env`` against a publisher of the nodes' profile."""
    nodes = ros_env(ROS_DOMAIN_ID=str(PAIR_DOMAIN_ID))
    _remove_stale_pair_ports()
    subscriber = ros_popen([sys.executable, '-c', JOINER, '5'], env=env,
                           stdout=subprocess.PIPE, text=True)
    publisher = ros_popen([sys.executable, '-c', PUBLISHER, '4'], env=nodes,
                          stdout=subprocess.PIPE, text=True)
    publisher.communicate(timeout=60)
    heard, _ = subscriber.communicate(timeout=60)
    received = int(heard.split('received', 1)[1].split()[0])
    threads = heard.split('threads', 1)[1].split()
    return received, [name for name in threads if name.startswith('dds.')]


@pytest.mark.ros
def test_a_joining_process_has_no_shared_memory_port_for_the_nodes_to_open(ros_popen):
    """A node's sends to a joiner go over UDP: it has no shared-memory listener (port)."""
    nodes = ros_env(ROS_DOMAIN_ID=str(PAIR_DOMAIN_ID))
    received, threads = _listeners(ros_popen, apply_dds_defaults(dict(nodes), joining=True))
    assert received > 10
    assert not [name for name in threads if re.fullmatch(r'dds\.shm\.\d+', name)], threads
    assert [name for name in threads if re.fullmatch(r'dds\.udp\.\d+', name)], threads
    received, threads = _listeners(ros_popen, nodes)   # the control: a node has one
    assert received > 10
    assert [name for name in threads if re.fullmatch(r'dds\.shm\.\d+', name)], threads
