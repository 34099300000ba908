<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The cascade's default Fast DDS profile (sclerp_mpc_ros.middleware.dds_defaults sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file in every process where it is unset; a profile
  of yours wins). It is Fast DDS's built-in transports, shared memory and UDPv4, with one
  change: the shared-memory health check's timeout is 60 ms instead of 1000 ms.

  In Fast DDS 2.14 a process opens a peer's shared-memory port at its first send to it (a
  participant that joins is sent the transient-local graph history at once), inside its
  participant's send mutex, and checks the port's listeners first: a listener that has not
  woken since the port's watchdog last verified it fails the check, and the sender sleeps a
  third of the port's timeout (333 ms by default) with every publisher of the process
  waiting. With 60 ms the listeners wake every 20 ms and a failed check sleeps 20 ms. The
  timeout is the port's, set by the process that creates it: a process without this profile
  (a ros2 CLI, RViz) still gets 1000 ms ports unless it is given the profile too. The cost: a
  peer whose listener cannot run for 60 ms while its port is opened has the port replaced
  (a 1000-ms timeout allows 1 s). docs/nodes.md, "Middleware".
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>sclerp_mpc_shm</transport_id>
      <type>SHM</type>
      <healthy_check_timeout_ms>60</healthy_check_timeout_ms>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>sclerp_mpc_udpv4</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="sclerp_mpc_quick_shm_check" is_default_profile="true">
    <rtps>
      <useBuiltinTransports>false</useBuiltinTransports>
      <userTransports>
        <transport_id>sclerp_mpc_shm</transport_id>
        <transport_id>sclerp_mpc_udpv4</transport_id>
      </userTransports>
    </rtps>
  </participant>
</profiles>
