"""
The DDS environment of the cascade's processes: its defaults, and a profile a user may opt into.

:func:`apply_dds_defaults` runs before ``rclpy.init`` in the nodes, the tools, the bringup's
children, the benchmarks and the test fixtures; a value the user set always wins.

- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: discovery never leaves this machine. A user
  who runs the nodes on several machines sets ``SUBNET``.
- ``FASTRTPS_DEFAULT_PROFILES_FILE``: ``config/fastdds_quick_shm_check.xml``
  (:func:`quick_shm_check_profile`), Fast DDS's built-in transports with the shared-memory
  health check's timeout at 60 ms instead of 1000. In Fast DDS 2.14 a process opens a
  peer's shared-memory port at its first send to it, inside its participant's send mutex,
  and the port's health check can then sleep a third of the timeout on a healthy but idle
  port (eProsima/Fast-DDS issue 6535): every publisher of the process waits. That was the
  arm's and the controller's 333 ms stop when a recorder, a client or any participant
  joined; with the profile a failed check sleeps 20 ms.

**Opt in: user data over UDP** (:func:`udp_user_data_profile`, set it as
``FASTRTPS_DEFAULT_PROFILES_FILE`` in every process), the other way around the stop. The
profile gives each participant a UDPv4 default unicast locator and no
other, so no peer sends it user data over shared memory and no such port is ever opened. It
is not the default: the UDP sockets then use the kernel's default receive buffer
(``net.core.rmem_default``, 208 KiB here), and on this loaded 2-core machine the receivers
dropped datagrams by the hundred thousand (docs/nodes.md, "Middleware").
"""
from __future__ import annotations

from collections.abc import MutableMapping
import os
from pathlib import Path

from sclerp_mpc_ros.core.params import installed_config

DISCOVERY_RANGE_VARIABLE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
PROFILES_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
UDP_PROFILE_FILE = 'fastdds_udp_user_data.xml'
QUICK_SHM_CHECK_PROFILE_FILE = 'fastdds_quick_shm_check.xml'


def quick_shm_check_profile() -> Path:
    """Return the installed default profile ``config/fastdds_quick_shm_check.xml``."""
    return installed_config(QUICK_SHM_CHECK_PROFILE_FILE)


def dds_defaults() -> dict[str, str]:
    """Return the cascade's default DDS environment (variable → value)."""
    return {DISCOVERY_RANGE_VARIABLE: 'LOCALHOST',
            PROFILES_VARIABLE: str(quick_shm_check_profile())}


def apply_dds_defaults(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """
    Set every variable of :func:`dds_defaults` that ``env`` lacks; return ``env``.

    ``env`` defaults to ``os.environ`` (this process: call it before ``rclpy.init``).
    """
    target = os.environ if env is None else env
    for name, value in dds_defaults().items():
        target.setdefault(name, value)
    return target


def udp_user_data_profile() -> Path:
    """Return the installed opt-in profile ``config/fastdds_udp_user_data.xml``."""
    return installed_config(UDP_PROFILE_FILE)
