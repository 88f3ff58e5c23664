<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of every annvs process (annvs_msgs_py sets FASTRTPS_DEFAULT_PROFILES_FILE).

  With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, rmw_fastrtps (Jazzy) disables Fast DDS's builtin
  transports (FASTDDS_BUILTIN_TRANSPORTS has no effect) and appends a default shared-memory
  transport and a UDPv4 transport to the ones listed here. Its shared-memory segment is 512 KiB
  per participant: one 1 MB /camera/image_raw sample fills it, the camera's small reliable
  samples that follow find no room and reach their readers only after a heartbeat and a resend,
  up to 1-2 s late. The first SHM transport below, with room for 8 images, carries all local
  traffic instead. The UDPv4 transport keeps discovery working when the range is SUBNET.

  Discovery on LOCALHOST is unicast to the initial peers: a participant already running learns
  of a new one only at its next announcement, every 3 s by default, so a node started beside
  running ones (the controller, after the sim) waited up to 3 s for /clock and held with "no
  clock". Every annvs participant announces itself every 0.2 s (measured: the wait 0.0-3.0 s,
  median 2.5 s, before; 0.0-0.4 s after), a few hundred bytes each time.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>annvs_shm</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>annvs_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="annvs_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>annvs_shm</transport_id>
        <transport_id>annvs_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>200000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
