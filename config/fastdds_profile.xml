<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile of sclerp_mpc_ros's processes (sclerp_mpc_ros/middleware.py sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file where the user has not set it).

  User data over UDPv4 (port from the participant id, every interface the transport has),
  not over Fast DDS's shared memory. In Fast DDS 2.14 a process opens a peer's shared-memory
  port at its first send to it, inside its participant's send mutex; the port's health check
  can then sleep 333 ms on a healthy, idle port, and every publisher of the process waits
  (eProsima/Fast-DDS issue 6535). Discovery is over UDPv4 already (rmw_fastrtps, automatic
  discovery range LOCALHOST or SUBNET). docs/nodes.md, "Middleware".
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="sclerp_mpc_ros" is_default_profile="true">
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
