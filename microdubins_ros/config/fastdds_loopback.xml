<?xml version="1.0" encoding="UTF-8"?>
<!--
  microdubins_ros: DDS transports on loopback only (Fast DDS 2.14, ROS 2 Jazzy's rmw_fastrtps).

  The launcher and the CLI tools point FASTRTPS_DEFAULT_PROFILES_FILE at this file when
  ROS_AUTOMATIC_DISCOVERY_RANGE is LOCALHOST and no profile, static peer or builtin-transport
  choice of your own is set (microdubins_ros/core/transport.py).  The discovery range alone
  keeps discovery local, but Fast DDS still binds its UDP sockets on 0.0.0.0 and on every
  interface's address; here the builtin transports are replaced by shared memory (local by
  nature) and a UDPv4 transport allowed on 127.0.0.1 only, so every socket binds 127.0.0.1.
  No default unicast locator list: each transport announces its own, so user data between local
  processes goes over shared memory (a list of UDP 127.0.0.1 alone sent every sample over UDP,
  and best effort lost 2 of 3 640x480 camera frames at 30 Hz); the shared-memory segment holds
  a 2048x2048 frame (the default 512 kB does not: such frames went over UDP, fragmented); it is
  RAM in /dev/shm, 34 MB per process (a stack of six nodes: about 200 MB).
  Measured: bench/bench_image_transport.py, docs/rig.md "Camera frames over DDS".
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>microdubins_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>microdubins_udp_loopback</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <interfaces>
        <allowlist>
          <interface name="127.0.0.1" netmask_filter="AUTO"/>
        </allowlist>
      </interfaces>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="microdubins_loopback" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>microdubins_shm</transport_id>
        <transport_id>microdubins_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
