<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Opt in (not the default): user data over UDPv4, not Fast DDS's shared memory. Set
  FASTRTPS_DEFAULT_PROFILES_FILE to this file in every process of the cascade.

  The participant gets a UDPv4 default unicast locator (port from the participant id, every
  interface) and no other, so no peer sends it user data over shared memory. In Fast DDS 2.14
  a process opens a peer's shared-memory port at its first send to it, inside its
  participant's send mutex; the port's health check can then sleep 333 ms on a healthy, idle
  port, and every publisher of the process waits (eProsima/Fast-DDS issue 6535).
  The cost: the UDP sockets use the kernel's default receive buffer (net.core.rmem_default);
  raise it (sysctl) before you use this profile on a loaded machine. docs/nodes.md, "Middleware".
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="sclerp_mpc_udp_user_data" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4>
            <address>0.0.0.0</address>
          </udpv4>
        </locator>
      </defaultUnicastLocatorList>
    </rtps>
  </participant>
</profiles>
