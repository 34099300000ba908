"""
The DDS environment of every process of the cascade, where the user has not set it.

Applied before ``rclpy.init`` by the nodes, the tools, the bringup's children, the
benchmarks and the test fixtures; a value the user set always wins.

- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: discovery never leaves this machine. A user
  who runs the nodes on several machines sets ``SUBNET``.
- ``FASTRTPS_DEFAULT_PROFILES_FILE`` = the package's ``config/fastdds_profile.xml``: user
  data over UDPv4 instead of Fast DDS's shared memory. In the Fast DDS of these wheels
  (2.14) a process opens a peer's shared-memory port at its first send to that port, inside
  its participant's send mutex; the port's health check can then sleep a third of its
  timeout (333 ms) on a healthy but idle port, and every publisher of the process waits for
  it (eProsima/Fast-DDS issue 6535). That stopped the arm's 1 kHz tick and the
  controller for 333 ms when a recorder or a client joined (docs/nodes.md, "Middleware").
  rmw_fastrtps adds the shared-memory transport itself under ``LOCALHOST``, so the profile
  keeps the transport but gives the participant no shared-memory locator to be sent to.
"""
from __future__ import annotations

from collections.abc import MutableMapping
import os

from sclerp_mpc_ros.core.params import installed_config

DISCOVERY_RANGE_VARIABLE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
PROFILES_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
PROFILE_FILE = 'fastdds_profile.xml'


def dds_defaults() -> dict[str, str]:
    """Return the cascade's default DDS environment (variable → value)."""
    return {DISCOVERY_RANGE_VARIABLE: 'LOCALHOST',
            PROFILES_VARIABLE: str(installed_config(PROFILE_FILE))}


def apply_dds_defaults(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """
    Set every variable of :func:`dds_defaults` that ``env`` lacks; return ``env``.

    ``env`` defaults to ``os.environ`` (this process: call it before ``rclpy.init``).
    """
    target = os.environ if env is None else env
    for name, value in dds_defaults().items():
        target.setdefault(name, value)
    return target
