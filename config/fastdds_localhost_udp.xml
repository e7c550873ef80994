<?xml version="1.0" encoding="UTF-8" ?>
<!-- Localhost-only discovery and data over UDPv4 only, no shared memory: the suite's
     default (vsa_arm_bringup.environment; VSA_ARM_TRANSPORT=shm keeps Fast DDS's own
     transports). Fast DDS's shared-memory transport does its port checks and port locks in
     the publishing thread, which in rclpy is the loop's: a participant starting or a process
     stopped on the machine can freeze a suite process for 0.3 s and more. Under
     ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps keeps shared memory whatever a
     profile says, so this profile goes with SYSTEM_DEFAULT and does the localhost part
     itself: the interface whitelist, the initial peer, no multicast. Discovery asks the
     first 32 participant ids of the domain on 127.0.0.1 (maxInitialPeersRange). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>vsa_arm_localhost_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="vsa_arm_localhost_udp" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>vsa_arm_localhost_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
        <discovery_config>
          <!-- Every participant announces itself every 0.5 s (Fast DDS: every 3 s, after
               5 announcements in its first 0.5 s). A first exchange that leaves two
               participants unmatched is then repaired within 0.5 s, not 3 s
               (benchmarks/discovery_study.py). -->
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
      </builtin>
    </rtps>
  </participant>
</profiles>
