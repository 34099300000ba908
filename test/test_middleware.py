"""
The cascade's DDS defaults (discovery on this machine) and the opt-in UDP user-data profile.

The ROS test runs a publisher and a subscriber as processes and reads, from the publisher's
``/proc/<pid>/maps``, which Fast DDS shared-memory ports it opened: a process that sends to a
peer's shared-memory port maps ``/dev/shm/fastrtps_port<N>``. With the UDP profile it maps
none (and the messages still arrive); with a profile that leaves Fast DDS's defaults, the
same pair does map the subscriber's port (the control: the check can fail).
"""
from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ElementTree

from conftest import DOMAIN_ID, ros_env
import pytest
from sclerp_mpc_ros.middleware import apply_dds_defaults, DISCOVERY_RANGE_VARIABLE
from sclerp_mpc_ros.middleware import PROFILES_VARIABLE, udp_user_data_profile

PAIR_DOMAIN_ID = 1 + (DOMAIN_ID + 49) % 100
"""The pair's ROS_DOMAIN_ID: not the session's, in the same safe range 1..100."""
FASTDDS_NS = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}

PUBLISHER = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('middleware_publisher')
publisher = node.create_publisher(String, 'middleware_probe', 10)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    publisher.publish(String(data='probe'))
    rclpy.spin_once(node, timeout_sec=0.01)
ports = sorted({line.split()[-1] for line in open('/proc/self/maps') if 'fastrtps_port' in line})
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

NEUTRAL_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="not_the_default"><rtps/></participant>
</profiles>
"""


def test_defaults_fill_only_what_is_unset():
    assert apply_dds_defaults({}) == {DISCOVERY_RANGE_VARIABLE: 'LOCALHOST'}
    mine = {DISCOVERY_RANGE_VARIABLE: 'SUBNET', PROFILES_VARIABLE: '/my/profile.xml'}
    assert apply_dds_defaults(dict(mine)) == mine


def test_udp_profile_gives_user_data_udp_locators_only():
    root = ElementTree.parse(udp_user_data_profile()).getroot()
    defaults = [p for p in root.findall('dds:participant', FASTDDS_NS)
                if p.get('is_default_profile') == 'true']
    assert len(defaults) == 1
    locators = defaults[0].findall('dds:rtps/dds:defaultUnicastLocatorList/dds:locator',
                                   FASTDDS_NS)
    kinds = [child.tag.split('}')[1] for locator in locators for child in locator]
    assert kinds == ['udpv4']


def _pair(ros_popen, profile: str, seconds: float = 4.0) -> tuple[list[str], int]:
    """
    Run subscriber and publisher with ``profile``; the publisher's mapped ports, received.

    In a domain of their own (:data:`PAIR_DOMAIN_ID`): a participant of the session without
    the profile (this process's, another test's) would be sent to over shared memory.
    """
    env = ros_env(**{PROFILES_VARIABLE: profile, 'ROS_DOMAIN_ID': str(PAIR_DOMAIN_ID)})
    subscriber = ros_popen([sys.executable, '-c', SUBSCRIBER, str(seconds + 1.0)], env=env,
                           stdout=subprocess.PIPE, text=True)
    publisher = ros_popen([sys.executable, '-c', PUBLISHER, str(seconds)], env=env,
                          stdout=subprocess.PIPE, text=True)
    published, _ = publisher.communicate(timeout=60)
    heard, _ = subscriber.communicate(timeout=60)
    ports = published.split('ports', 1)[1].split()[1:]
    return ports, int(heard.split()[-1])


@pytest.mark.ros
def test_with_the_udp_profile_no_shared_memory_port_is_opened(ros_popen, tmp_path):
    ports, received = _pair(ros_popen, str(udp_user_data_profile()))
    assert received > 10
    assert ports == []
    neutral = tmp_path / 'neutral.xml'
    neutral.write_text(NEUTRAL_PROFILE)
    ports, received = _pair(ros_popen, str(neutral))
    assert received > 10
    assert any('fastrtps_port' in port for port in ports)
