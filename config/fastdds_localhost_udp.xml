<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of the graph's processes: UDPv4 on the
  loopback interface only, no shared memory, no multicast. crane-sil sets it for its children
  (FASTRTPS_DEFAULT_PROFILES_FILE, with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so that
  rmw_fastrtps keeps the profile's transports) whenever the run's discovery range is LOCALHOST.
  Why: a listener process stopped (SIGSTOP, Ctrl-Z) while it holds its shared-memory port's
  lock blocks every writer to that port, and with it the whole DDS output of the writing
  process; a UDP send to a stopped process never waits (the kernel drops what the full socket
  cannot take, and reliable writers resend from their history). Discovery: unicast to the
  domain's participant ports on 127.0.0.1 (up to 32 participants), the same peers a
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST participant uses, so ROS tools started with
  LOCALHOST see the graph. Announcements every 0.5 s (Fast DDS: 3 s): a participant that joins
  a running graph (crane-sil setpoint and status, a ROS tool) learns a graph participant only
  from that participant's next announcement; measured, `crane-sil setpoint` into `crane-sil
  up` took 0.87-2.76 s (3.0 s back to back) with 3 s and 0.74-1.39 s with 0.5 s, the
  graph's CPU unchanged within the noise (0.44-0.55 cores either way).
  CRANE_DDS_TRANSPORT=shm runs the graph with rmw_fastrtps's own
  LOCALHOST transports (shared memory + UDP) instead.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>crane_udp_localhost</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <non_blocking_send>true</non_blocking_send>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="crane_graph_udp_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>crane_udp_localhost</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <defaultUnicastLocatorList>
        <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
      </defaultUnicastLocatorList>
    </rtps>
  </participant>
</profiles>
