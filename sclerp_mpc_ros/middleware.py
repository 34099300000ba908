"""
The DDS environment of the cascade's processes: its defaults, and a profile a user may opt into.

:func:`apply_dds_defaults` runs before ``rclpy.init`` in the nodes, the tools, the bringup's
children, the benchmarks and the test fixtures; a value the user set always wins.

- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: discovery never leaves this machine. A user
  who runs the nodes on several machines sets ``SUBNET``.
- ``FASTRTPS_DEFAULT_PROFILES_FILE`` of a node: ``config/fastdds_quick_shm_check.xml``
  (:func:`quick_shm_check_profile`), Fast DDS's built-in transports with the shared-memory
  health check's timeout at 60 ms instead of 1000. In Fast DDS 2.14 a process opens a
  peer's shared-memory port at its first send to it, inside its participant's send mutex,
  and the port's health check can then sleep a third of the timeout on a healthy but idle
  port (eProsima/Fast-DDS issue 6535): every publisher of the process waits. That was the
  arm's and the controller's 333 ms stop when a recorder, a client or any participant
  joined; with the profile a failed check sleeps 20 ms.
- ``FASTRTPS_DEFAULT_PROFILES_FILE`` of a process that joins a running cascade (``joining``:
  the recorder, send-keypoints (topic or action), the soak's client, the benchmarks' probe):
  ``config/fastdds_udp_user_data.xml`` (:func:`udp_user_data_profile`). Such a process has
  no shared-memory port, so the nodes reach it over UDP and never open a port of it: its
  join costs them no health check, not even the 20 ms one (the arm's UDP reception thread
  was caught sleeping 22.5 ms in one as a recorder joined, with the arm's sends held
  meanwhile, docs/nodes.md, "Middleware").

The value set here is marked in ``SCLERP_MPC_DDS_DEFAULTED`` (:data:`DEFAULTED_VARIABLE`), so
that a child process that joins replaces the node profile its parent put in its environment
by its own, and the nodes started from a joining process get theirs back; a value without the
mark is the user's and stays.

**Opt in: user data over UDP everywhere** (set ``FASTRTPS_DEFAULT_PROFILES_FILE`` to
:func:`udp_user_data_profile` in every process), the other way around the stop. The profile
gives each participant a UDPv4 default unicast locator and no other, so no peer sends it user
data over shared memory and no such port is ever opened. It is not the nodes' default: the
UDP sockets then use the kernel's default receive buffer (``net.core.rmem_default``, 208 KiB
here), and on this loaded 2-core machine the receivers dropped datagrams by the hundred
thousand (docs/nodes.md, "Middleware").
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
DEFAULTED_VARIABLE = 'SCLERP_MPC_DDS_DEFAULTED'
"""The variables that :func:`apply_dds_defaults` set (comma-separated): not the user's."""


def quick_shm_check_profile() -> Path:
    """Return the installed default profile ``config/fastdds_quick_shm_check.xml``."""
    return installed_config(QUICK_SHM_CHECK_PROFILE_FILE)


def dds_defaults(joining: bool = False) -> dict[str, str]:
    """
    Return the cascade's default DDS environment (variable → value).

    ``joining``: of a process that joins a running cascade (a tool, a probe), whose
    participant has no shared-memory port; else of a node.
    """
    profile = udp_user_data_profile() if joining else quick_shm_check_profile()
    return {DISCOVERY_RANGE_VARIABLE: 'LOCALHOST', PROFILES_VARIABLE: str(profile)}


def apply_dds_defaults(env: MutableMapping[str, str] | None = None,
                       joining: bool = False) -> MutableMapping[str, str]:
    """
    Set every variable of :func:`dds_defaults` that the user did not set; return ``env``.

    A variable ``env`` lacks, or one a default set (named in :data:`DEFAULTED_VARIABLE`),
    takes the default of ``joining``; the others are the user's and stay. ``env`` defaults
    to ``os.environ`` (this process: call it before ``rclpy.init``).
    """
    target = os.environ if env is None else env
    ours = {name for name in target.get(DEFAULTED_VARIABLE, '').split(',') if name}
    for name, value in dds_defaults(joining).items():
        if name not in target or name in ours:
            target[name] = value
            ours.add(name)
    if ours:
        target[DEFAULTED_VARIABLE] = ','.join(sorted(ours))
    return target


def udp_user_data_profile() -> Path:
    """Return the installed opt-in profile ``config/fastdds_udp_user_data.xml``."""
    return installed_config(UDP_PROFILE_FILE)
